"""VTK XML unstructured grid, binary, zlib-compressed (appended raw data): the tets with cell
data ``region`` and ``quality`` (q = 9 (r/R)^2), and the boundary patches as a second file
``<name>_patches.vtu`` with cell data ``patch`` and ``region`` (the region each triangle
bounds). The names are in each file's FieldData (name -> id), which ParaView and meshio read.

Written here rather than by meshio, whose VTU writer drops field data and holds the whole
uncompressed and base64 text in memory: arrays are compressed block by block straight from the
mesh's own memory (connectivity stays int32), and only the compressed blocks are kept until the
XML header with their offsets is written.
"""
from __future__ import annotations

import zlib
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ...atomic import atomic_path
from . import WriteProgress, register_writer

BLOCK = 1 << 16  # bytes per compressed block (VTK's header lists every block's size)
LEVEL = 1        # zlib level: most of the size gain of level 6 at a fraction of the time
VTK_TETRA, VTK_TRIANGLE = 10, 5
TYPES = {np.dtype("float64"): "Float64", np.dtype("int32"): "Int32", np.dtype("int64"): "Int64",
         np.dtype("int8"): "Int8", np.dtype("uint8"): "UInt8"}


def patches_path(path: Path) -> Path:
    name = path.name
    stem = name[: -len(".vtu")] if name.lower().endswith(".vtu") else path.stem
    return path.with_name(f"{stem}_patches.vtu")


class _Array:
    """One compressed DataArray: a VTK header (UInt64: #blocks, block size, last block size,
    compressed sizes) followed by the zlib blocks."""

    def __init__(self, name: str, dtype, ncomp: int, chunks, progress: WriteProgress | None = None):
        self.name, self.dtype, self.ncomp = name, np.dtype(dtype), ncomp
        self.blocks: list[bytes] = []
        nbytes = 0
        pending = b""
        for chunk in chunks:  # contiguous numpy arrays of self.dtype, in order
            chunk = np.ascontiguousarray(chunk, dtype=self.dtype)
            if chunk.size == 0:
                continue
            mv = memoryview(chunk.reshape(-1)).cast("B")
            nbytes += len(mv)
            start = 0
            if pending:
                take = min(BLOCK - len(pending), len(mv))
                pending += bytes(mv[:take])
                start = take
                if len(pending) == BLOCK:
                    self.blocks.append(zlib.compress(pending, LEVEL))
                    pending = b""
            while len(mv) - start >= BLOCK:
                self.blocks.append(zlib.compress(mv[start:start + BLOCK], LEVEL))
                start += BLOCK
                if progress is not None:
                    progress.add(BLOCK)
            if start < len(mv):
                pending += bytes(mv[start:])
        if pending or not self.blocks:
            self.blocks.append(zlib.compress(pending, LEVEL))
        last = nbytes - (len(self.blocks) - 1) * BLOCK
        self.header = np.array([len(self.blocks), BLOCK, last] + [len(b) for b in self.blocks],
                               dtype="<u8").tobytes()
        self.size = len(self.header) + sum(len(b) for b in self.blocks)

    def xml(self, offset: int) -> str:
        comp = f' NumberOfComponents="{self.ncomp}"' if self.ncomp > 1 else ""
        return (f'<DataArray type="{TYPES[self.dtype]}" Name={quoteattr(self.name)}{comp} '
                f'format="appended" offset="{offset}"/>')


def _ranges(n: int, step: int, fn):
    for s in range(0, n, step):
        yield fn(s, min(n, s + step))


def grid_bytes(n_points: int, cells, cell_data: dict) -> int:
    """Bytes a grid's arrays hold before compression (the work of :func:`_write_grid`)."""
    n, k = cells.shape
    return 24 * n_points + n * (4 * k + 8 + 1) + sum(a.nbytes for a in cell_data.values())


def _write_grid(path: Path, points, cells, vtk_type, cell_data: dict, field: dict,
                progress: WriteProgress | None = None) -> None:
    n_cells, k = cells.shape
    step = BLOCK  # elements per generated chunk
    pts = _Array("Points", "float64", 3, [points], progress)
    conn = _Array("connectivity", "int32", 1, [cells], progress)
    offs = _Array("offsets", "int64", 1, _ranges(n_cells, step, lambda a, b: np.arange(a + 1, b + 1) * k),
                  progress)
    types = _Array("types", "uint8", 1, _ranges(n_cells, step, lambda a, b: np.full(b - a, vtk_type)),
                   progress)
    data = [_Array(name, arr.dtype, 1, [arr], progress) for name, arr in cell_data.items()]

    off = 0
    parts = ['<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" '
             'byte_order="LittleEndian" header_type="UInt64" compressor="vtkZLibDataCompressor">\n'
             '<UnstructuredGrid>\n']
    if field:
        parts.append("<FieldData>\n")
        for name, value in field.items():
            parts.append(f'<DataArray type="Int32" Name={quoteattr(name)} NumberOfTuples="1" '
                         f'format="ascii">{int(value)}</DataArray>\n')
        parts.append("</FieldData>\n")
    parts.append(f'<Piece NumberOfPoints="{len(points)}" NumberOfCells="{n_cells}">\n<Points>\n')
    order = [pts, conn, offs, types] + data

    def add(a):
        nonlocal off
        parts.append(a.xml(off) + "\n")
        off += a.size

    add(pts)
    parts.append("</Points>\n<Cells>\n")
    for a in (conn, offs, types):
        add(a)
    parts.append("</Cells>\n<CellData>\n")
    for a in data:
        add(a)
    parts.append('</CellData>\n</Piece>\n</UnstructuredGrid>\n<AppendedData encoding="raw">\n_')
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write("".join(parts).encode())
        for a in order:
            f.write(a.header)
            for b in a.blocks:
                f.write(b)
        f.write(b"\n</AppendedData>\n</VTKFile>\n")


def _quality(mesh) -> np.ndarray:
    from ... import _core

    return _core.tet_qualities(mesh.points, mesh.tets)


def write(mesh, path: Path, options=None) -> list[Path]:
    path = Path(path)
    points = np.ascontiguousarray(mesh.points, dtype="<f8")
    tet_data = {"region": mesh.region, "quality": _quality(mesh)}
    face_data = {"patch": mesh.face_patch, "region": mesh.face_region}
    # compressing is most of the time: count its bytes
    progress = WriteProgress(grid_bytes(len(points), mesh.tets, tet_data)
                             + grid_bytes(len(points), mesh.faces, face_data))
    _write_grid(path, points, mesh.tets, VTK_TETRA, tet_data,
                {name: rid for rid, name in mesh.region_names.items()}, progress)
    ppath = patches_path(path)
    _write_grid(ppath, points, mesh.faces, VTK_TRIANGLE, face_data,
                {name: pid for pid, name in mesh.patch_names.items()}, progress)
    return [path, ppath]


register_writer("vtu", (".vtu",), write, "VTK XML (binary, zlib); patches in <name>_patches.vtu",
                solver="ParaView, VisIt, meshio", command="paraview FILE.vtu")
