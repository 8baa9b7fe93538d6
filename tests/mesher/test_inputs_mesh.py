"""Inputs through the whole pipeline (mesher.generate): every format gives the same mesh as
.npy; crops of the real scans mesh to their voxel fraction within 2 % (absolute); level set,
interval volume and labels mesh to their analytic volumes within 1 %."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mesher.io import Volume, load_domain, volume_domain

from test_inputs_rules import radius_field
from test_readers import ORIGIN, SPACING
from test_readers_helpers import WRITERS

generate = pytest.importorskip("mesher.api").generate


def mesh_volume(mesh, region: int = 0) -> float:
    p = mesh.points
    t = mesh.tets[mesh.region == region]
    a, b, c, d = (p[t[:, i]] for i in range(4))
    v = np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0
    assert v.min() > 0  # positively oriented, none degenerate
    return float(v.sum())


def box_volume(dom) -> float:
    lo, hi = dom.box
    return float(np.prod(np.subtract(hi, lo)))


def blob() -> np.ndarray:
    """Two overlapping balls of grey 200 in a ramp background (shape 14, 12, 10)."""
    z, y, x = np.indices((14, 12, 10)) + 0.5
    a = ((z * 3 + y * 2 + x) % 50).astype(np.uint8)
    a[(z - 7) ** 2 + (y - 5) ** 2 + (x - 4) ** 2 < 12] = 200
    a[(z - 4) ** 2 + (y - 7) ** 2 + (x - 6) ** 2 < 6] = 200
    return a


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    path, opts = WRITERS["npy"](d, blob(), SPACING, ORIGIN)
    mesh = generate(load_domain(path, {**opts, "threshold": 100, "phase": "above"}))
    return mesh.n_tets, mesh_volume(mesh)


@pytest.mark.parametrize("fmt", sorted(set(WRITERS) - {"npy"}))
def test_every_format_gives_the_npy_mesh(tmp_path, fmt, reference):
    path, opts = WRITERS[fmt](tmp_path, blob(), SPACING, ORIGIN)
    mesh = generate(load_domain(path, {**opts, "threshold": 100, "phase": "above"}))
    assert mesh.n_tets == reference[0]
    assert mesh_volume(mesh) == pytest.approx(reference[1], rel=1e-9)


CT = [
    ("berea_128.tif", {"threshold": 127, "phase": "below"}),
    ("ketton_128x128x128_uint8.raw", {"threshold": 127, "phase": "below",
                                      "shape": (128, 128, 128), "dtype": "uint8"}),
    ("fiberform_100.tif", {"threshold": "otsu", "phase": "below", "spacing": (1.3, 1.3, 1.3)}),
    ("soil_100x128x128.npy", {"threshold": "otsu", "phase": "below"}),
]


@pytest.mark.parametrize("name,opts", CT, ids=[c[0].split("_")[0] for c in CT])
def test_real_scan_crop_meshes_to_its_voxel_fraction(ct_dir, name, opts):
    """48^3 crops; h_min = 2 voxels keeps the run short (the fraction barely depends on it:
    at h_min = 1 voxel the differences are the same to 0.3 %)."""
    n = 48
    dom = load_domain(ct_dir / name, {**opts, "crop": (30, 30 + n, 40, 40 + n, 20, 20 + n)})
    frac = dom.info["voxel_fraction"]
    lo, hi = dom.box
    s = dom.spacing
    assert np.allclose(np.subtract(hi, lo), np.array([n, n, n]) * s)  # extents = shape x spacing
    mesh = generate(dom, {"h_min": 2 * dom.voxel_size})
    meshed = mesh_volume(mesh) / box_volume(dom)
    assert abs(meshed - frac) < 0.02, (meshed, frac)


def test_level_set_sphere_volume():
    r, n, s = 7.3, 24, (0.75, 0.75, 0.75)
    phi = (radius_field(n, s) - r).astype(np.float32)
    mesh = generate(volume_domain(Volume(phi, s, (0, 0, 0)), {"level_set": True}))
    assert mesh_volume(mesh) == pytest.approx(4 / 3 * math.pi * r ** 3, rel=0.01)


def test_interval_shell_volume():
    lo, hi, n, s = 3.5, 8.0, 24, (0.75, 0.75, 0.75)
    mesh = generate(volume_domain(Volume(radius_field(n, s), s, (0, 0, 0)),
                                  {"interval": (lo, hi)}))
    assert mesh_volume(mesh) == pytest.approx(4 / 3 * math.pi * (hi ** 3 - lo ** 3), rel=0.01)


def test_labels_volume():
    """Nearest-voxel labels: the exact volume is the selected voxels' boxes (the mesh cuts their
    sharp edges at about h_min, hence boxes much larger than a voxel)."""
    a = np.zeros((32, 28, 24), np.int16)
    a[2:18, 3:17, 1:13] = 1      # 16 x 14 x 12 = 2688 voxels
    a[20:30, 16:26, 12:22] = 3   # 1000 voxels
    a[20:26, 2:8, 2:8] = 2       # not selected
    s = (0.2, 0.3, 0.4)
    mesh = generate(volume_domain(Volume(a, s, (0, 0, 0)), {"labels": [1, 3]}))
    assert mesh_volume(mesh) == pytest.approx(3688 * 0.2 * 0.3 * 0.4, rel=0.01)
