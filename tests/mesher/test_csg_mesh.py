"""Meshed volumes: the whole C++ pipeline (_core.generate) run on the indicators of this part;
the sum of the tet volumes matches the exact volume of every CSG primitive and operation within
1 %, and a level set sampled on voxels meshes to its sphere."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mesher import _core
from mesher.domain import CsgDomain, InsideRule, VoxelDomain

from test_csg import VOLUME_CASES, disjoint_pack, dom

CASES = {name: (shape, exact) for name, shape, exact in VOLUME_CASES}
MESHED = ["cylinder", "cone_frustum", "torus", "ellipsoid", "rotated_scaled_ellipsoid",
          "complement_in_box"]


def generate(domain, h_max, h_min, **opts):
    lo, hi = domain.box
    opts = {"h_max": h_max, "h_min": h_min, "smooth_iterations": 0, **opts}
    return _core.generate(domain.indicator(), list(lo), list(hi), opts)


def tet_volumes(m):
    p, t = m["points"], m["tets"]
    a, b, c, d = (p[t[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0


@pytest.mark.parametrize("name", MESHED)
def test_meshed_volume_within_1_percent(name):
    shape, exact = CASES[name]
    lim = 1.5 if name in ("torus", "rotated_scaled_ellipsoid") else 1.0
    d = dom(shape, lo=(-lim,) * 3, hi=(lim,) * 3)
    m = generate(d, 0.25 * lim, 0.25 * lim / 8)
    v = tet_volumes(m)
    assert np.all(v > 0)
    assert v.sum() == pytest.approx(exact, rel=0.01)
    lo, hi = np.array(d.box[0]), np.array(d.box[1])
    assert np.all(m["points"] >= lo - 1e-12) and np.all(m["points"] <= hi + 1e-12)


def test_meshed_sphere_pack_volume_within_1_percent():
    # 10 000 spheres need ~10^8 tets at 1 %: the pack's values are checked by sampling in
    # test_csg.py; here the pipeline on a small pack, with tets of r / 8 at the surface
    n, r = 8, 0.35 / 2
    c = disjoint_pack(n, r)
    d = CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                   "shape": {"spheres": {"centers": c, "radii": r}}})
    m = generate(d, r, r / 8)
    assert tet_volumes(m).sum() == pytest.approx(n * 4 / 3 * math.pi * r ** 3, rel=0.01)


def test_meshed_level_set_of_a_sphere_within_1_percent():
    n = 40
    h = 1.0 / n
    ax = (np.arange(n) + 0.5) * h
    z, y, x = np.meshgrid(ax, ax, ax, indexing="ij")
    sdf = (np.sqrt((x - 0.5) ** 2 + (y - 0.5) ** 2 + (z - 0.5) ** 2) - 0.3).astype(np.float32)
    d = VoxelDomain(sdf, (h, h, h), (0, 0, 0), InsideRule("level_set"))
    h_max, h_min = d.default_sizes()
    m = generate(d, h_max, h_min)
    assert tet_volumes(m).sum() == pytest.approx(4 / 3 * math.pi * 0.3 ** 3, rel=0.01)
