"""XDMF 3: two XML files, each of one grid, each with its HDF5 heavy data (gzip) beside it:

- ``<name>.xdmf`` + ``<name>.h5``: the grid ``mesh`` (tets, points, cell data ``region``);
- ``<name>_facets.xdmf`` + ``<name>_facets.h5``: the grid ``facet_tags`` (the boundary
  triangles, cell data ``patch``), on the points of ``<name>.h5``.

One grid per file is what meshio's XDMF reader takes (``meshio.read`` of either file gives its
cells and cell data), and dolfinx reads them as it reads its own meshes and tags:
``read_mesh(name="mesh")`` and ``read_meshtags(mesh, name="mesh")`` (the regions) from the first
file, ``read_meshtags(mesh, name="facet_tags")`` (the patches) from the second, whose triangles
index the same points. dolfinx reads the heavy data of ``X.xdmf`` from ``X.h5`` whatever the
file's DataItems name, hence an HDF5 file per XML file; the facets' Geometry names the mesh's
points in ``<name>.h5``, which meshio follows and dolfinx does not need for tags. The names of
the ids are in each grid's ``Information`` in meshio's field-data form (``<map key="name"
dim="3|2">id</map>``), so meshio returns them as ``field_data`` {name: [id, dim]} like Gmsh
physical names, and ``bccmesh stats`` reads them back."""
from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from ...atomic import atomic_dir
from . import register_writer

#: the HDF5 datasets of the two grids
DATASETS = {"points": "mesh/geometry", "tets": "mesh/topology", "region": "mesh/region",
            "faces": "facets/topology", "patch": "facets/patch"}


def facets_path(path: Path) -> Path:
    """The file of the facet tags beside ``<name>.xdmf``."""
    path = Path(path)
    return path.with_name(f"{path.stem}_facets{path.suffix}")


def _item(h5name: str, dataset: str, shape, number: str, precision: int) -> str:
    dims = " ".join(str(int(s)) for s in shape)
    return (f'<DataItem Dimensions="{dims}" NumberType="{number}" Precision="{precision}" '
            f'Format="HDF">{escape(h5name)}:/{dataset}</DataItem>')


def _names(names: dict, dim: int) -> str:
    """meshio's field data (its XDMF reader parses the Information's text as this XML)."""
    maps = "".join(f'<map key={quoteattr(str(v))} dim="{dim}">{int(i)}</map>'
                   for i, v in sorted(names.items()))
    return f'<Information Name="names"><![CDATA[<main>{maps}</main>]]></Information>'


def _grid(name: str, h5name: str, points_h5: str, n_points: int, cell: str, n_cells: int,
          per_cell: int, cells: str, attribute: str, values: str, names: str) -> str:
    return (f'<Grid Name="{name}" GridType="Uniform">\n'
            f'<Topology TopologyType="{cell}" NumberOfElements="{n_cells}" '
            f'NodesPerElement="{per_cell}">{_item(h5name, cells, (n_cells, per_cell), "Int", 4)}'
            f'</Topology>\n'
            f'<Geometry GeometryType="XYZ">'
            f'{_item(points_h5, DATASETS["points"], (n_points, 3), "Float", 8)}</Geometry>\n'
            f'<Attribute Name="{attribute}" AttributeType="Scalar" Center="Cell">'
            f'{_item(h5name, values, (n_cells,), "Int", 4)}</Attribute>\n'
            f'{names}\n</Grid>')


def _document(grid: str) -> str:
    return f'<?xml version="1.0"?>\n<Xdmf Version="3.0">\n<Domain>\n{grid}\n</Domain>\n</Xdmf>\n'


def xdmf_texts(h5name: str, facets_h5name: str, n_points: int, n_tets: int, n_faces: int,
               region_names: dict, patch_names: dict) -> tuple[str, str]:
    """The two XML documents: the mesh's and the facet tags'."""
    mesh = _grid("mesh", h5name, h5name, n_points, "Tetrahedron", n_tets, 4, DATASETS["tets"],
                 "region", DATASETS["region"], _names(region_names, 3))
    facets = _grid("facet_tags", facets_h5name, h5name, n_points, "Triangle", n_faces, 3,
                   DATASETS["faces"], "patch", DATASETS["patch"], _names(patch_names, 2))
    return _document(mesh), _document(facets)


def write(mesh, path: Path, options=None) -> list[Path]:
    import h5py  # on first use: keeps the CLI's start-up short

    path = Path(path)
    side = facets_path(path)
    h5, side_h5 = path.with_suffix(".h5"), side.with_suffix(".h5")
    faces = np.ascontiguousarray(mesh.faces, "<i4").reshape(-1, 3)
    data = {"points": np.ascontiguousarray(mesh.points, "<f8"),
            "tets": np.ascontiguousarray(mesh.tets, "<i4"), "region": mesh.region.astype("<i4"),
            "faces": faces, "patch": mesh.face_patch.astype("<i4")}
    with atomic_dir(path.parent) as tmp:
        for target, keys in ((h5, ("points", "tets", "region")), (side_h5, ("faces", "patch"))):
            with h5py.File(tmp / target.name, "w") as f:
                for key in keys:
                    f.create_dataset(DATASETS[key], data=data[key], compression="gzip",
                                     compression_opts=1)
        main, facets = xdmf_texts(h5.name, side_h5.name, len(mesh.points), len(mesh.tets),
                                  len(faces), mesh.region_names, mesh.patch_names)
        (tmp / side.name).write_text(facets)
        (tmp / path.name).write_text(main)
    return [path, side, h5, side_h5]


register_writer("xdmf", (".xdmf", ".xmf"), write,
                "XDMF 3 + HDF5: <name>.xdmf (+ .h5) the mesh and its regions, "
                "<name>_facets.xdmf (+ .h5) the patches; one grid each, as meshio and dolfinx "
                "read them",
                solver="FEniCSx (dolfinx), meshio, ParaView",
                command='XDMFFile(comm, "FILE.xdmf", "r").read_mesh(name="mesh"); '
                        'XDMFFile(comm, "FILE_facets.xdmf", "r").read_meshtags(mesh, name="facet_tags")')
