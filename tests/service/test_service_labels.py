"""A labelled volume through the service (real uvicorn, redis and worker): upload, mesh with every
label a region (docs/labels.md), download, and statistics that list every region; material
options that do not fit the input are refused at submit as problems."""
from __future__ import annotations

import io
import json

import numpy as np
import pytest

from tests.service.common import SMALL, SPHERE
from tests.service.test_service_jobs import wait_final


def _labels_npy() -> bytes:
    lab = np.zeros((12, 12, 12), np.uint8)
    lab[:, :, 6:] = 1
    lab[3:9, 3:9, 1:4] = 7  # two voxels of label 0 between it and label 1
    buf = io.BytesIO()
    np.save(buf, lab)
    return buf.getvalue()


def test_a_labelled_volume_job_lists_every_region(stack):
    with stack.client("alice") as c:
        opts = {"material": "all", "h_max": 4, "region_names": {"0": "pore", "7": "grain"}}
        r = c.post("/v1/jobs", files={"volume": ("lab.npy", _labels_npy()),
                                      "options": (None, json.dumps(opts)),
                                      "formats": (None, '["msh", "vtu"]')})
        assert r.status_code == 202, r.text
        job = wait_final(c, r.json()["id"])
        assert job["status"] == "succeeded", job
        msh = c.get(job["links"]["mesh"]["msh"]).content
        for name in (b'"pore"', b'"label_1"', b'"grain"', b'"pore|label_1"', b'"pore|grain"'):
            assert name in msh
        assert b'"label_1|grain"' not in msh  # they do not touch
        stats = c.get(job["links"]["stats"]).json()
        assert sorted(stats["regions"]) == ["grain", "label_1", "pore"]
        assert all(r["n_tets"] > 0 for r in stats["regions"].values())
        # the large labels within 2 % of their voxel volume; the 6x6x3 grain (108 voxels) loses
        # its rounded corners (docs/labels.md)
        assert abs(stats["regions"]["pore"]["volume_error"]) < 0.02
        assert abs(stats["regions"]["label_1"]["volume_error"]) < 0.02
        # the plane x = 6 between the voxel centres of labels 0 and 1: 12 x 12
        assert stats["patches"]["pore|label_1"]["interface"]
        assert stats["patches"]["pore|label_1"]["area"] == pytest.approx(144.0, rel=1e-9)


def test_a_csg_spec_of_materials_job_lists_every_material(stack):
    spec = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]}, "background": "matrix", "materials": [
        {"name": "ball", "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}]}
    with stack.client("alice") as c:
        r = c.post("/v1/jobs", json={"csg": spec, "options": {"material": "all", "h_max": 0.25}})
        assert r.status_code == 202, r.text
        job = wait_final(c, r.json()["id"])
        assert job["status"] == "succeeded", job
        stats = c.get(job["links"]["stats"]).json()
        assert sorted(stats["regions"]) == ["ball", "matrix"]
        assert stats["patches"]["ball|matrix"]["area"] == pytest.approx(4 * 3.141592653589793 * 0.09, rel=0.02)


def test_label_materials_that_do_not_fit_are_refused_at_submit(stack):
    with stack.client("alice") as c:
        r = c.post("/v1/jobs", json={"csg": SPHERE, "options": {**SMALL, "material": "all"}})
        assert r.status_code == 422 and r.headers["content-type"].startswith("application/problem+json")
        assert "labelled volume" in r.json()["detail"], r.text
        spec = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]}, "materials": [
            {"name": "ball", "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}]}
        r = c.post("/v1/jobs", json={"csg": spec, "options": {**SMALL}})
        assert r.status_code == 422 and "spec of materials" in r.json()["detail"], r.text
        r = c.post("/v1/jobs", json={"csg": {**spec, "materials": [{"name": "ball"}]},
                                     "options": {**SMALL, "material": "all"}})
        assert r.status_code == 422 and r.json()["field"].startswith("csg"), r.text
        for bad in ({"material": "all", "threshold": 3, "phase": "above"},
                    {"material": "inside", "region_names": {"0": "pore"}},
                    {"material": "1,x"}):
            r = c.post("/v1/jobs", files={"volume": ("lab.npy", _labels_npy()),
                                          "options": (None, json.dumps(bad))})
            assert r.status_code == 422, (bad, r.text)
            assert r.headers["content-type"].startswith("application/problem+json")
