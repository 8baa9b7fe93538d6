"""Every format of the writers' registry downloads from a succeeded job that asked for it (real
uvicorn, redis and worker): a file of its own name, a zip for the formats of several files (foam:
the case folder; xdmf: the mesh's and the facets' XML and HDF5
files); the ``ascii`` option reaches the files written
by the worker; no temporary file is left in the job's folder. A job writes only the formats it
asked for: another one is a 404 problem saying how to ask; an unknown one is refused at submit."""
from __future__ import annotations

import io
import json
import re
import zipfile

import pytest

from mesher.io.writers import writers
from jobs.defaults import MESH_FILES
from tests.service.common import SMALL, SPHERE
from tests.service.test_service_jobs import wait_final


def test_every_format_downloads_under_its_own_name(stack, tmp_path):
    with stack.client("alice") as c:
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": {**SMALL, "ascii": True},
                                     "formats": list(writers())})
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
                    assert listed == {"mesh.xdmf", "mesh.h5", "mesh_facets.xdmf",
                                      "mesh_facets.h5"}
            elif fmt in ("msh", "msh22"):
                assert r.content.startswith(b"$MeshFormat\n" + (b"4.1" if fmt == "msh" else b"2.2")
                                            + b" 0 8\n")  # ASCII, as asked
        assert len(set(names.values())) == len(names)
        assert names["msh22"].endswith(".msh") and names["msh22"] != names["msh"]
        assert names["vtu_patches"] == f"{job['id']}_patches.vtu"
        assert c.get(f"/v1/jobs/{job['id']}/mesh", params={"format": "obj"}).status_code == 422
    from jobs.storage import Storage

    folder = Storage(stack.storage).job_dir(job["id"])
    assert folder.is_dir()
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]


def test_a_job_writes_only_the_formats_it_asks_for(stack):
    """A job asking for foam alone gets foam alone: its links, its folder (no msh, no vtu), the
    zip of the case; the default msh download is a 404 problem naming the format and how to ask."""
    with stack.client("alice") as c:
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL, "formats": ["foam"]})
        assert r.status_code == 202, r.text
        assert r.json()["formats"] == ["foam"]
        job = wait_final(c, r.json()["id"])
        assert job["status"] == "succeeded", job
        assert list(job["links"]["mesh"]) == job["formats"] == ["foam"]
        folder = stack.storage / "jobs" / job["id"]
        assert sorted(p.name for p in folder.iterdir()) == sorted(
            ["input.json", "stats.json", "preview.bin", MESH_FILES["foam"][0]])
        r = c.get(job["links"]["mesh"]["foam"])
        assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
        assert "mesh/constant/polyMesh/owner" in zipfile.ZipFile(io.BytesIO(r.content)).namelist()
        for params in ({"format": "msh"}, {}):  # msh is also the download's default
            r = c.get(f"/v1/jobs/{job['id']}/mesh", params=params)
            assert r.status_code == 404, r.text
            assert r.headers["content-type"].startswith("application/problem+json")
            p = r.json()
            assert p["field"] == "format" and p["type"].endswith("format-not-requested")
            assert "did not ask for format msh" in p["detail"]
            assert '"formats": ["msh"]' in p["detail"] and "foam" in p["detail"]


def test_vtu_patches_brings_its_writer_file_and_a_volume_upload_names_formats(stack):
    """A format brings the other downloads of its writer (vtu_patches: vtu), in the JSON body
    and in an upload's `formats` part (a JSON list)."""
    with stack.client("alice") as c:
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL, "formats": ["vtu_patches"]})
        assert r.status_code == 202 and r.json()["formats"] == ["vtu", "vtu_patches"], r.text
        r = c.post("/v1/jobs", files={"volume": ("cube.npy", _cube_npy()),
                                      "options": (None, '{"h_max": 4}'),
                                      "formats": (None, '["inp", "msh22"]')})
        assert r.status_code == 202, r.text
        job = wait_final(c, r.json()["id"])
        assert job["status"] == "succeeded", job
        assert list(job["links"]["mesh"]) == ["msh22", "inp"]
        assert c.get(job["links"]["mesh"]["inp"]).content.startswith(b"*")
        assert c.get(f"/v1/jobs/{job['id']}/mesh", params={"format": "vtu"}).status_code == 404


@pytest.mark.parametrize("formats", [["msh", "obj"], [], "msh", ["msh", 3]])
def test_an_unknown_format_is_refused_at_submit_and_nothing_is_recorded(stack, formats):
    jobs_dir = stack.storage / "jobs"
    before = set(jobs_dir.iterdir()) if jobs_dir.is_dir() else set()
    with stack.client("carol") as c:
        listed = c.get("/v1/jobs").json()["total"]
        for r in (c.post("/v1/jobs", json={"csg": SPHERE, "options": SMALL, "formats": formats}),
                  c.post("/v1/jobs", files={"volume": ("v.npy", _cube_npy()),
                                            "formats": (None, json.dumps(formats))})):
            assert r.status_code == 422, r.text
            assert r.headers["content-type"].startswith("application/problem+json")
            p = r.json()
            assert p["field"] == "formats" and "msh, msh22, vtu" in p["detail"], p
            if formats == ["msh", "obj"]:
                assert "'obj'" in p["detail"]
        # the part holds a JSON list, not a comma-separated one: the answer says so
        r = c.post("/v1/jobs", files={"volume": ("v.npy", _cube_npy()),
                                      "formats": (None, "msh,foam")})
        assert r.status_code == 422 and r.json()["field"] == "formats", r.text
        assert '["msh", "foam"]' in r.json()["detail"]
        assert c.get("/v1/jobs").json()["total"] == listed
    after = set(jobs_dir.iterdir()) if jobs_dir.is_dir() else set()
    assert after == before


def _cube_npy() -> bytes:
    import numpy as np

    buf = io.BytesIO()
    np.save(buf, np.pad(np.ones((6, 6, 6), bool), 3))
    return buf.getvalue()
