"""Abaqus input file through meshio: C3D4 elements, an element set per region and a node set per
boundary patch (for boundary conditions), named as in the other formats."""
from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from . import atomic_path, register_writer


def write(mesh, path: Path) -> list[Path]:
    cell_sets = {name: [np.flatnonzero(mesh.region == rid)] for rid, name in mesh.region_names.items()}
    point_sets = {name: np.unique(mesh.faces[mesh.face_patch == pid])
                  for pid, name in mesh.patch_names.items()}
    m = meshio.Mesh(mesh.points, [("tetra", mesh.tets)], cell_sets=cell_sets, point_sets=point_sets)
    with atomic_path(path) as tmp:
        meshio.abaqus.write(str(tmp), m)
    return [path]


register_writer("inp", (".inp",), write, "Abaqus input: C3D4, ELSET per region, NSET per patch")
