"""XDMF 3 through meshio: the XML file and its HDF5 heavy data ``<name>.h5`` (gzip) beside it;
tets with cell data ``region``."""
from __future__ import annotations

from pathlib import Path

import meshio

from . import atomic_dir, register_writer


def write(mesh, path: Path) -> list[Path]:
    path = Path(path)
    m = meshio.Mesh(mesh.points, [("tetra", mesh.tets)], cell_data={"region": [mesh.region]})
    with atomic_dir(path.parent) as tmp:
        meshio.xdmf.write(str(tmp / path.name), m, data_format="HDF", compression="gzip")
    return [path, path.with_suffix(".h5")]


register_writer("xdmf", (".xdmf", ".xmf"), write, "XDMF 3 + HDF5 heavy data (<name>.h5); region cell data")
