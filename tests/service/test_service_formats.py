"""Every format of the writers' registry downloads from a succeeded job (real uvicorn, redis and
worker): a file of its own name, a zip for the formats of several files (foam: the case folder;
xdmf: the XML and its HDF5 file); the ``ascii`` option reaches the files written by the worker;
no temporary file is left in the job's folder."""
from __future__ import annotations

import io
import re
import zipfile

from mesher.io.writers import writers
from service.defaults import MESH_FILES
from tests.service.common import SMALL, SPHERE
from tests.service.test_service_jobs import wait_final


def test_every_format_downloads_under_its_own_name(stack, tmp_path):
    with stack.client("alice") as c:
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": {**SMALL, "ascii": True}})
        assert r.status_code == 202, r.text
        job = wait_final(c, r.json()["id"])
        assert job["status"] == "succeeded", job
        assert set(job["links"]["mesh"]) == set(MESH_FILES) == set(writers()) | {"vtu_patches"}
        names = {}
        for fmt in MESH_FILES:
            r = c.get(f"/v1/jobs/{job['id']}/mesh", params={"format": fmt})
            assert r.status_code == 200, (fmt, r.text)
            names[fmt] = re.search(r'filename="?([^";]+)', r.headers["content-disposition"]).group(1)
            if fmt in writers():
                assert names[fmt] == writers()[fmt].download_name(job["id"])
            if fmt in ("foam", "xdmf"):
                assert r.headers["content-type"] == "application/zip"
                z = zipfile.ZipFile(io.BytesIO(r.content))
                listed = set(z.namelist())
                if fmt == "foam":
                    assert {"mesh/constant/polyMesh/faces", "mesh/constant/polyMesh/boundary",
                            "mesh/system/controlDict"} <= listed
                    assert b"format      ascii;" in z.read("mesh/constant/polyMesh/faces")
                else:
                    assert listed == {"mesh.xdmf", "mesh.h5"}
            elif fmt in ("msh", "msh22"):
                assert r.content.startswith(b"$MeshFormat\n" + (b"4.1" if fmt == "msh" else b"2.2")
                                            + b" 0 8\n")  # ASCII, as asked
        assert len(set(names.values())) == len(names)
        assert names["msh22"].endswith(".msh") and names["msh22"] != names["msh"]
        assert names["vtu_patches"] == f"{job['id']}_patches.vtu"
        assert c.get(f"/v1/jobs/{job['id']}/mesh", params={"format": "obj"}).status_code == 422
    from service.storage import Storage

    folder = Storage(stack.storage).job_dir(job["id"])
    assert folder.is_dir()
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]
