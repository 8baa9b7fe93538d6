"""Abaqus input file: C3D4 elements in the mesh's order, an element set per region (*ELSET) and a
node set per boundary patch (*NSET, for boundary conditions), named as in the other formats.
ASCII written in slices (meshio's writer builds a Python string per id of every set, several
times the mesh's memory for big meshes); meshio reads the result back."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...atomic import atomic_path
from . import register_writer

SLICE = 1 << 16  # rows per formatted slice
PER_LINE = 16    # Abaqus: at most 16 entries on a data line of a set


def _rows(f, block: np.ndarray, row: str) -> None:
    """Writes a 2-D block with one %-format per row, formatted in one go (np.savetxt formats
    row by row in Python, several times slower)."""
    if len(block):
        f.write((row * len(block)) % tuple(block.ravel().tolist()))


def _ids(f, ids: np.ndarray) -> None:
    """1-based ids, PER_LINE to a line, continuation commas as Abaqus wants them."""
    full = len(ids) // PER_LINE * PER_LINE
    for s in range(0, full, SLICE * PER_LINE):
        block = ids[s:min(full, s + SLICE * PER_LINE)].reshape(-1, PER_LINE)
        _rows(f, block, ", ".join(["%d"] * PER_LINE) + "\n")
    if full < len(ids):
        rest = ids[full:].reshape(1, -1)
        _rows(f, rest, ", ".join(["%d"] * rest.shape[1]) + "\n")


def write(mesh, path: Path, options=None) -> list[Path]:
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write("*HEADING\nbccmesh tetrahedral mesh\n*NODE\n")
        n = len(mesh.points)
        for s in range(0, n, SLICE):
            block = np.empty((min(SLICE, n - s), 4))
            block[:, 0] = np.arange(s + 1, s + 1 + len(block))
            block[:, 1:] = mesh.points[s:s + len(block)]
            _rows(f, block, "%d, %.16e, %.16e, %.16e\n")
        f.write("*ELEMENT, TYPE=C3D4\n")
        m = len(mesh.tets)
        for s in range(0, m, SLICE):
            block = np.empty((min(SLICE, m - s), 5), dtype=np.int64)
            block[:, 0] = np.arange(s + 1, s + 1 + len(block))
            block[:, 1:] = mesh.tets[s:s + len(block)] + 1
            _rows(f, block, "%d, %d, %d, %d, %d\n")
        for rid, name in sorted(mesh.region_names.items()):
            ids = np.flatnonzero(mesh.region == rid) + 1
            if len(ids):
                f.write(f"*ELSET, ELSET={name}\n")
                _ids(f, ids)
        for pid, name in sorted(mesh.patch_names.items()):
            nodes = np.unique(mesh.faces[mesh.face_patch == pid]) + 1
            if len(nodes):
                f.write(f"*NSET, NSET={name}\n")
                _ids(f, nodes)
    return [path]


register_writer("inp", (".inp",), write, "Abaqus input: C3D4, ELSET per region, NSET per patch",
                solver="Abaqus, CalculiX", command="abaqus job=FILE (CalculiX: ccx FILE)")
