"""Fluent 3-D mesh file (ASCII ``.msh``, the format of Fluent's own mesher and of OpenFOAM's
``foamMeshToFluent``/``fluent3DMeshToFoam``): a node section, a cell section per region (zone
type ``fluid``, or ``solid`` for the object when both phases are meshed), a face section per
zone (``interior``, then one per patch, and ``interface`` as a second interior zone when it
lies between two regions), and the zone names in (45 ...) sections.

Boundary zone types: ``inlet`` ``velocity-inlet``, ``outlet`` ``pressure-outlet``, ``wall`` and
``interface`` ``wall``; other patches (box faces) as their ``patch_types`` say, ``patch`` being
written as ``pressure-outlet`` as foamMeshToFluent does (change it in Fluent as needed). Faces
follow Fluent's convention: the right-hand normal points to the first cell c0 (c1 = 0 on the
boundary), so a boundary face's normal points into the domain. Indices are hexadecimal.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...atomic import atomic_path
from . import register_writer, writer_options
from ._cellfaces import cell_faces

SLICE = 1 << 16
#: Fluent boundary-condition type codes of face zones and their names
INTERIOR, WALL, PRESSURE_OUTLET, SYMMETRY, VELOCITY_INLET = 2, 3, 5, 7, 10
BC_NAMES = {INTERIOR: "interior", WALL: "wall", PRESSURE_OUTLET: "pressure-outlet",
            SYMMETRY: "symmetry", VELOCITY_INLET: "velocity-inlet"}
FLUID, SOLID = 1, 17  # cell zone types
TRIANGULAR, TETRAHEDRAL = 3, 2


def _bc(name: str, kind: str) -> int:
    if name == "inlet" and kind == "patch":
        return VELOCITY_INLET
    return {"wall": WALL, "symmetry": SYMMETRY}.get(kind, PRESSURE_OUTLET)


def _rows(f, block: np.ndarray, row: str) -> None:
    if len(block):
        f.write(((row * len(block)) % tuple(block.ravel().tolist())).encode())


def _faces(f, zone: int, first: int, faces: np.ndarray, c0: np.ndarray, c1: np.ndarray,
           bc: int) -> None:
    """One face section: 1-based hex node numbers n0 n1 n2, then c0 c1 (1-based, 0 = none)."""
    n = len(faces)
    f.write(f"(13 ({zone:x} {first:x} {first + n - 1:x} {bc:x} {TRIANGULAR:x})(\n".encode())
    for s in range(0, n, SLICE):
        block = np.empty((min(SLICE, n - s), 5), dtype=np.int64)
        block[:, :3] = faces[s:s + len(block)] + 1
        block[:, 3] = c0[s:s + len(block)]
        block[:, 4] = c1[s:s + len(block)]
        _rows(f, block, "%x %x %x %x %x\n")
    f.write(b"))\n")


def write(mesh, path: Path, options=None) -> list[Path]:
    o = writer_options(mesh, options, check_patches=True)
    cf = cell_faces(mesh, o["patch_types"])
    n_pts, n_cells, n_faces = len(cf.points), cf.n_cells, len(cf.faces)
    ni = cf.n_internal
    several = len(cf.cell_zones) > 1
    # Cells are numbered zone by zone in Fluent: renumber ours so each region is contiguous.
    new = np.empty(n_cells, np.int64)
    zones_cells = []
    nxt = 0
    for name, ids in cf.cell_zones:
        new[ids] = np.arange(nxt + 1, nxt + 1 + len(ids))
        zones_cells.append((name, nxt + 1, len(ids)))
        nxt += len(ids)
    region_of = {name: rid for rid, name in mesh.region_names.items()}

    # Internal faces: OpenFOAM's orientation (out of the owner toward the neighbour), so c0 is
    # the neighbour and c1 the owner; faces of an internal face zone (interface) on their own.
    zoned = np.zeros(ni, bool)
    for z in cf.face_zones:
        zoned[z.faces] = True
    names = []  # (zone id, bc name, zone name)
    zone = 3 + len(cf.cell_zones)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(b'(0 "bccmesh tetrahedral mesh")\n(2 3)\n')
        f.write(f"(10 (0 1 {n_pts:x} 0 3))\n(12 (0 1 {n_cells:x} 0 0))\n"
                f"(13 (0 1 {n_faces:x} 0 0))\n".encode())
        f.write(f"(10 (1 1 {n_pts:x} 1 3)(\n".encode())
        for s in range(0, n_pts, SLICE):
            _rows(f, cf.points[s:s + SLICE], "%.17g %.17g %.17g\n")
        f.write(b"))\n")
        for i, (name, first, count) in enumerate(zones_cells):
            solid = several and region_of.get(name) == 0
            f.write(f"(12 ({2 + i:x} {first:x} {first + count - 1:x} "
                    f"{SOLID if solid else FLUID:x} {TETRAHEDRAL:x}))\n".encode())
        first = 1
        sections = [("interior", np.flatnonzero(~zoned), INTERIOR)]
        sections += [(z.name, z.faces, INTERIOR) for z in cf.face_zones]
        for name, idx, bc in sections:
            if len(idx) == 0:
                continue
            own, nei = new[cf.owner[idx]], new[cf.neighbour[idx]]
            _faces(f, zone, first, cf.faces[idx], nei, own, bc)
            names.append((zone, BC_NAMES[bc], name if name != "interior" else "interior"))
            first += len(idx)
            zone += 1
        for p in cf.patches:
            sl = slice(p.start, p.start + p.count)
            bc = _bc(p.name, p.type)
            # reversed node order: the normal points into the domain, toward c0
            _faces(f, zone, first, cf.faces[sl][:, ::-1], new[cf.owner[sl]],
                   np.zeros(p.count, np.int64), bc)
            names.append((zone, BC_NAMES[bc], p.name))
            first += p.count
            zone += 1
        for i, (name, _first, _count) in enumerate(zones_cells):
            solid = several and region_of.get(name) == 0
            f.write(f"(45 ({2 + i} {'solid' if solid else 'fluid'} {name})())\n".encode())
        for z, kind, name in names:
            f.write(f"(45 ({z} {kind} {name})())\n".encode())
    return [path]


register_writer("fluent", (".msh",), write,
                "Fluent 3-D mesh (ASCII): node, cell and face sections, named zones",
                solver="Ansys Fluent, OpenFOAM (fluent3DMeshToFoam)",
                command="fluent3DMeshToFoam FILE.msh -case CASE")
