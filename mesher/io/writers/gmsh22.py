"""Gmsh MSH 2.2 for older readers, binary, or ASCII with the ``ascii`` option (OpenFOAM's
gmshToFoam and FEniCS' dolfin-convert read ASCII only): each element carries its physical tag and
its elementary (geometrical) tag, names in $PhysicalNames. Chunked like the 4.1 writer. The file
is a ``.msh`` (what meshio and Gmsh expect); ``.msh22`` is accepted as a target name too."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...atomic import atomic_path
from . import register_writer, writer_options
from ._gmsh_common import (TETRAHEDRON, TRIANGLE, ascii_rows, check_names, connectivity_chunks,
                           groups, physical_names_block)

INT = np.dtype("<i4")
NODE = np.dtype([("tag", "<i4"), ("xyz", "<f8", (3,))])  # packed, 28 bytes


def write(mesh, path: Path, options=None) -> list[Path]:
    check_names(mesh)
    gs = groups(mesh)
    n = len(mesh.points)
    n_el = sum(g.count for g in gs)
    if max(n, n_el) >= 2**31:
        raise ValueError("MSH 2.2 holds at most 2^31 - 1 nodes and elements; use msh (4.1)")
    ordered = [g for g in gs if g.dim == 2] + [g for g in gs if g.dim == 3]
    if writer_options(mesh, options)["ascii"]:
        return _write_ascii(mesh, path, gs, ordered)

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(b"$MeshFormat\n2.2 1 8\n")
        f.write(np.array([1], dtype=INT).tobytes() + b"\n$EndMeshFormat\n")
        f.write(physical_names_block(gs))

        f.write(f"$Nodes\n{n}\n".encode())
        step = 1 << 16
        for s in range(0, n, step):
            rec = np.empty(min(step, n - s), dtype=NODE)
            rec["tag"] = np.arange(s + 1, s + 1 + len(rec))
            rec["xyz"] = mesh.points[s:s + len(rec)]
            rec.tofile(f)
        f.write(b"\n$EndNodes\n")

        f.write(f"$Elements\n{n_el}\n".encode())
        next_tag = 1
        for g in ordered:
            etype = TRIANGLE if g.dim == 2 else TETRAHEDRON
            # header: element type, number of elements that follow, number of tags (2)
            f.write(np.array([etype, g.count, 2], dtype=INT).tobytes())
            for s, conn in connectivity_chunks(g):
                block = np.empty((len(conn), conn.shape[1] + 3), dtype=INT)
                block[:, 0] = np.arange(next_tag + s, next_tag + s + len(conn))
                block[:, 1] = g.tag   # physical
                block[:, 2] = g.tag   # elementary
                block[:, 3:] = conn
                block.tofile(f)
            next_tag += g.count
        f.write(b"\n$EndElements\n")
    return [path]


def _write_ascii(mesh, path: Path, gs, ordered) -> list[Path]:
    n = len(mesh.points)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(b"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n")
        f.write(physical_names_block(gs))
        f.write(f"$Nodes\n{n}\n".encode())
        step = 1 << 16
        for s in range(0, n, step):
            block = np.empty((min(step, n - s), 4))
            block[:, 0] = np.arange(s + 1, s + 1 + len(block))
            block[:, 1:] = mesh.points[s:s + len(block)]
            ascii_rows(f, block, "%d %.17g %.17g %.17g\n")
        f.write(f"$EndNodes\n$Elements\n{sum(g.count for g in gs)}\n".encode())
        next_tag = 1
        for g in ordered:
            etype = TRIANGLE if g.dim == 2 else TETRAHEDRON
            for s, conn in connectivity_chunks(g):
                # number, type, number of tags (2), physical, elementary, nodes
                block = np.empty((len(conn), conn.shape[1] + 5), dtype=np.int64)
                block[:, 0] = np.arange(next_tag + s, next_tag + s + len(conn))
                block[:, 1] = etype
                block[:, 2] = 2
                block[:, 3] = g.tag
                block[:, 4] = g.tag
                block[:, 5:] = conn
                ascii_rows(f, block, " ".join(["%d"] * block.shape[1]) + "\n")
            next_tag += g.count
        f.write(b"$EndElements\n")
    return [path]


register_writer("msh22", (".msh", ".msh22"), write,
                "Gmsh MSH 2.2 binary (or ASCII), physical and elementary tags, names",
                solver="OpenFOAM (gmshToFoam, ASCII), dolfin-convert (ASCII), Gmsh",
                command="gmshToFoam FILE.msh -case CASE")
