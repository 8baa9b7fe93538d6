"""Gmsh MSH 2.2, binary, for older readers (e.g. Fluent, FEniCS' dolfin-convert, gmshToFoam):
each element carries its physical tag and its elementary (geometrical) tag, names in
$PhysicalNames. Chunked like the 4.1 writer."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import atomic_path, register_writer
from ._gmsh_common import TETRAHEDRON, TRIANGLE, check_names, connectivity_chunks, groups, physical_names_block

INT = np.dtype("<i4")
NODE = np.dtype([("tag", "<i4"), ("xyz", "<f8", (3,))])  # packed, 28 bytes


def write(mesh, path: Path) -> list[Path]:
    check_names(mesh)
    gs = groups(mesh)
    n = len(mesh.points)
    n_el = sum(g.count for g in gs)
    if max(n, n_el) >= 2**31:
        raise ValueError("MSH 2.2 holds at most 2^31 - 1 nodes and elements; use msh (4.1)")
    ordered = [g for g in gs if g.dim == 2] + [g for g in gs if g.dim == 3]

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


register_writer("msh22", (".msh22",), write, "Gmsh MSH 2.2 binary, physical and elementary tags, names")
