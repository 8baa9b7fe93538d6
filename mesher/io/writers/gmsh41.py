"""Gmsh MSH 4.1, binary (the default format), or ASCII with the ``ascii`` option: a physical
volume per region, a physical surface per patch, names in $PhysicalNames. Written by hand rather than through meshio, whose 4.1 writer
drops physical groups unless every node carries an entity tag, and copies the connectivity
several times; here connectivity is streamed in chunks."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...atomic import atomic_path
from . import register_writer, writer_options
from ._gmsh_common import (TETRAHEDRON, TRIANGLE, ascii_rows, check_names, connectivity_chunks,
                           groups, physical_names_block)

SIZE_T = np.dtype("<u8")
INT = np.dtype("<i4")


def _ints(*values) -> bytes:
    return np.array(values, dtype=INT).tobytes()


def _sizes(*values) -> bytes:
    return np.array(values, dtype=SIZE_T).tobytes()


def write(mesh, path: Path, options=None) -> list[Path]:
    check_names(mesh)
    if writer_options(mesh, options)["ascii"]:
        return _write_ascii(mesh, path)
    gs = groups(mesh)
    surfaces = [g for g in gs if g.dim == 2]
    volumes = [g for g in gs if g.dim == 3]
    pts = mesh.points
    n = len(pts)
    bb = (np.concatenate([pts.min(axis=0), pts.max(axis=0)]) if n else np.zeros(6)).astype("<f8")

    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(b"$MeshFormat\n4.1 1 8\n")
        f.write(_ints(1) + b"\n$EndMeshFormat\n")
        f.write(physical_names_block(gs))

        # Entities: one discrete surface per patch, one discrete volume per region, each with
        # its physical tag (= its entity tag); no bounding entities (a discrete model).
        f.write(b"$Entities\n")
        f.write(_sizes(0, 0, len(surfaces), len(volumes)))
        for g in surfaces + volumes:
            f.write(_ints(g.tag) + bb.tobytes() + _sizes(1) + _ints(g.tag) + _sizes(0))
        f.write(b"\n$EndEntities\n")

        # Nodes: one block, classified on the first volume (Gmsh accepts any entity).
        home = volumes[0] if volumes else (surfaces[0] if surfaces else None)
        f.write(b"$Nodes\n")
        if home is None or n == 0:
            f.write(_sizes(0, 0, 0, 0))
        else:
            f.write(_sizes(1, n, 1, n))
            f.write(_ints(home.dim, home.tag, 0) + _sizes(n))
            for s in range(0, n, 1 << 16):
                np.arange(s + 1, min(n, s + (1 << 16)) + 1, dtype=SIZE_T).tofile(f)
            np.ascontiguousarray(pts, dtype="<f8").tofile(f)
        f.write(b"\n$EndNodes\n")

        # Elements: one block per entity, tags numbered continuously (patches first).
        n_el = sum(g.count for g in gs)
        f.write(b"$Elements\n")
        f.write(_sizes(len(gs), n_el, 1 if n_el else 0, n_el))
        next_tag = 1
        for g in surfaces + volumes:
            etype = TRIANGLE if g.dim == 2 else TETRAHEDRON
            f.write(_ints(g.dim, g.tag, etype) + _sizes(g.count))
            for s, conn in connectivity_chunks(g):
                block = np.empty((len(conn), conn.shape[1] + 1), dtype=SIZE_T)
                block[:, 0] = np.arange(next_tag + s, next_tag + s + len(conn))
                block[:, 1:] = conn
                block.tofile(f)
            next_tag += g.count
        f.write(b"\n$EndElements\n")
    return [path]


def _write_ascii(mesh, path: Path) -> list[Path]:
    """The same sections and tags as the binary file, as text."""
    gs = groups(mesh)
    surfaces = [g for g in gs if g.dim == 2]
    volumes = [g for g in gs if g.dim == 3]
    pts = mesh.points
    n = len(pts)
    bb = np.concatenate([pts.min(axis=0), pts.max(axis=0)]) if n else np.zeros(6)
    box = " ".join(repr(float(v)) for v in bb)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(b"$MeshFormat\n4.1 0 8\n$EndMeshFormat\n")
        f.write(physical_names_block(gs))
        f.write(f"$Entities\n0 0 {len(surfaces)} {len(volumes)}\n".encode())
        for g in surfaces + volumes:
            f.write(f"{g.tag} {box} 1 {g.tag} 0\n".encode())
        f.write(b"$EndEntities\n$Nodes\n")
        home = volumes[0] if volumes else (surfaces[0] if surfaces else None)
        if home is None or n == 0:
            f.write(b"0 0 0 0\n")
        else:
            f.write(f"1 {n} 1 {n}\n{home.dim} {home.tag} 0 {n}\n".encode())
            for s in range(0, n, 1 << 16):
                ascii_rows(f, np.arange(s + 1, min(n, s + (1 << 16)) + 1).reshape(-1, 1), "%d\n")
            for s in range(0, n, 1 << 16):
                ascii_rows(f, pts[s:s + (1 << 16)], "%.17g %.17g %.17g\n")
        f.write(b"$EndNodes\n")
        n_el = sum(g.count for g in gs)
        f.write(f"$Elements\n{len(gs)} {n_el} {1 if n_el else 0} {n_el}\n".encode())
        next_tag = 1
        for g in surfaces + volumes:
            etype = TRIANGLE if g.dim == 2 else TETRAHEDRON
            f.write(f"{g.dim} {g.tag} {etype} {g.count}\n".encode())
            for s, conn in connectivity_chunks(g):
                block = np.empty((len(conn), conn.shape[1] + 1), dtype=np.int64)
                block[:, 0] = np.arange(next_tag + s, next_tag + s + len(conn))
                block[:, 1:] = conn
                ascii_rows(f, block, " ".join(["%d"] * block.shape[1]) + "\n")
            next_tag += g.count
        f.write(b"$EndElements\n")
    return [path]


register_writer("msh", (".msh",), write, "Gmsh MSH 4.1 binary (or ASCII), physical groups with names",
                solver="Gmsh, meshio, FEniCSx (gmshio)", command="gmsh FILE.msh")
