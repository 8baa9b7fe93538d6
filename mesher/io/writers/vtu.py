"""VTK XML unstructured grid (binary, zlib-compressed) through meshio: the tets with cell data
``region`` and ``quality`` (q = 9 (r/R)^2), and the boundary patches as a second file
``<name>_patches.vtu`` with cell data ``patch`` (and ``region``, the region each triangle bounds).
The patch names are in the field data of the patch file and in DESIGN §2 (0 interface, ...)."""
from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np

from . import atomic_path, register_writer


def patches_path(path: Path) -> Path:
    name = path.name
    stem = name[: -len(".vtu")] if name.lower().endswith(".vtu") else path.stem
    return path.with_name(f"{stem}_patches.vtu")


def _quality(mesh) -> np.ndarray:
    from ... import _core

    return _core.tet_metrics(mesh.points, mesh.tets)["q"]


def _write(m: meshio.Mesh, path: Path) -> None:
    with atomic_path(path) as tmp:
        meshio.vtu.write(str(tmp), m, binary=True, compression="zlib")


def write(mesh, path: Path) -> list[Path]:
    path = Path(path)
    vol = meshio.Mesh(mesh.points, [("tetra", mesh.tets)],
                      cell_data={"region": [mesh.region], "quality": [_quality(mesh)]})
    _write(vol, path)
    ppath = patches_path(path)
    field = {name: np.array([pid, 2]) for pid, name in mesh.patch_names.items()}
    surf = meshio.Mesh(mesh.points, [("triangle", mesh.faces)],
                       cell_data={"patch": [mesh.face_patch], "region": [mesh.face_region]},
                       field_data=field)
    _write(surf, ppath)
    return [path, ppath]


register_writer("vtu", (".vtu",), write, "VTK XML (binary, zlib); patches in <name>_patches.vtu")
