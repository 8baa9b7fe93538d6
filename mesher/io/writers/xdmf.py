"""XDMF 3: the XML file and its HDF5 heavy data ``<name>.h5`` (gzip) beside it, laid out as
FEniCSx (dolfinx) reads and writes meshes: a grid ``mesh`` (tets, points, cell data
``region``), a grid ``cell_tags`` (the region id of every tet) and a grid ``facet_tags`` (the
boundary triangles with their patch id), both pointing at the mesh's geometry. So
``XDMFFile.read_mesh(name="mesh")``, ``read_meshtags(mesh, name="cell_tags")`` and
``read_meshtags(mesh, name="facet_tags")`` give the regions and the patches. The names of the
ids are in ``Information`` elements (``region_names``, ``patch_names``: JSON, id -> name),
which ``bccmesh stats`` reads back (meshio's XDMF reader takes files of one grid only)."""
from __future__ import annotations

import json
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from ...atomic import atomic_dir
from . import register_writer

#: the tag grids share the mesh's geometry; each names its own topology (dolfinx reads a tag
#: grid's Topology element itself, not through an XInclude), the same HDF5 data for cell_tags
GEOMETRY = "xpointer(/Xdmf/Domain/Grid[@Name='mesh']/Geometry)"


def _item(h5name: str, dataset: str, shape, number: str, precision: int) -> str:
    dims = " ".join(str(int(s)) for s in shape)
    return (f'<DataItem Dimensions="{dims}" NumberType="{number}" Precision="{precision}" '
            f'Format="HDF">{escape(h5name)}:/{dataset}</DataItem>')


def _attribute(name: str, h5name: str, dataset: str, n: int) -> str:
    return (f'<Attribute Name={quoteattr(name)} AttributeType="Scalar" Center="Cell">'
            f'{_item(h5name, dataset, (n,), "Int", 4)}</Attribute>')


def xdmf_text(h5name: str, n_points: int, n_tets: int, n_faces: int, region_names: dict,
              patch_names: dict) -> str:
    geo = _item(h5name, "mesh/geometry", (n_points, 3), "Float", 8)
    tet = _item(h5name, "mesh/topology", (n_tets, 4), "Int", 4)
    tri = _item(h5name, "facet_tags/topology", (n_faces, 3), "Int", 4)
    names = {k: {str(int(i)): str(v) for i, v in sorted(d.items())}
             for k, d in (("region_names", region_names), ("patch_names", patch_names))}
    info = "".join(f'<Information Name="{k}" Value={quoteattr(json.dumps(v))}/>\n'
                   for k, v in names.items())
    return f"""<?xml version="1.0"?>
<Xdmf Version="3.0" xmlns:xi="http://www.w3.org/2001/XInclude">
<Domain>
<Grid Name="mesh" GridType="Uniform">
<Topology TopologyType="Tetrahedron" NumberOfElements="{n_tets}" NodesPerElement="4">{tet}</Topology>
<Geometry GeometryType="XYZ">{geo}</Geometry>
{_attribute("region", h5name, "cell_tags/values", n_tets)}
</Grid>
<Grid Name="cell_tags" GridType="Uniform">
<xi:include xpointer="{GEOMETRY}"/>
<Topology TopologyType="Tetrahedron" NumberOfElements="{n_tets}" NodesPerElement="4">{tet}</Topology>
{_attribute("cell_tags", h5name, "cell_tags/values", n_tets)}
</Grid>
<Grid Name="facet_tags" GridType="Uniform">
<xi:include xpointer="{GEOMETRY}"/>
<Topology TopologyType="Triangle" NumberOfElements="{n_faces}" NodesPerElement="3">{tri}</Topology>
{_attribute("facet_tags", h5name, "facet_tags/values", n_faces)}
</Grid>
{info}</Domain>
</Xdmf>
"""


def write(mesh, path: Path, options=None) -> list[Path]:
    import h5py  # on first use: keeps the CLI's start-up short

    path = Path(path)
    h5 = path.with_suffix(".h5")
    with atomic_dir(path.parent) as tmp:
        with h5py.File(tmp / h5.name, "w") as f:
            kw = {"compression": "gzip", "compression_opts": 1}
            f.create_dataset("mesh/geometry", data=np.ascontiguousarray(mesh.points, "<f8"), **kw)
            f.create_dataset("mesh/topology", data=np.ascontiguousarray(mesh.tets, "<i4"), **kw)
            f.create_dataset("cell_tags/values", data=mesh.region.astype("<i4"), **kw)
            faces = np.ascontiguousarray(mesh.faces, "<i4").reshape(-1, 3)
            f.create_dataset("facet_tags/topology", data=faces, **kw)
            f.create_dataset("facet_tags/values", data=mesh.face_patch.astype("<i4"), **kw)
        (tmp / path.name).write_text(xdmf_text(h5.name, len(mesh.points), len(mesh.tets),
                                               len(mesh.faces), mesh.region_names,
                                               mesh.patch_names))
    return [path, h5]


register_writer("xdmf", (".xdmf", ".xmf"), write,
                "XDMF 3 + HDF5 (<name>.h5): mesh, cell_tags (regions), facet_tags (patches)",
                solver="FEniCSx (dolfinx), ParaView",
                command='XDMFFile(comm, "FILE.xdmf", "r").read_mesh(name="mesh")')
