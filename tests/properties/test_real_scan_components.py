"""Each phase of a real scan's mesh at the default options has the voxel image's components
(``components.py``: face connectivity, components of at least MIN_VOXELS voxels, each held by
exactly one piece of the mesh and no piece holding two). The CT scans of tests/data/ct are meshed
as 64³ centre crops (soil: 64 x 64 x 64 of its 100 x 128 x 128), the whole scans take minutes.
KNOWN_BROKEN lists, with the figures measured, the cases that do not hold yet: strict expected
failures, so one that starts to hold fails until it is taken off the list."""
from __future__ import annotations

import pytest

import mesher
from mesher.io import load_domain

from .components import compare, image_phase
from .scans import ct_scans

CROP = 64
SCANS = ct_scans(CROP)

KNOWN_BROKEN = {
    # a throat of the pore space is cut after the refinement (the same split at h_min 0.5 voxel;
    # the interpolated inside set, sampled every quarter voxel, is one component there)
    "soil-below": "split: a component of 146264 voxels in 2 pieces",
    # the grains' interpolated inside set joins components the faces do not (sampled every half
    # voxel: one component; diagonal voxels whose shared edge is inside): its mesh joins them
    "soil-above": "merged: components of 71, 246 and 114889 voxels in one piece",
}


@pytest.mark.parametrize("phase", ["below", "above"])
@pytest.mark.parametrize("name", list(SCANS))
def test_each_phase_has_the_image_components(name, phase, request):
    from tests.conftest import DATA_DIR

    case = f"{name}-{phase}"
    if case in KNOWN_BROKEN:
        request.applymarker(pytest.mark.xfail(reason=KNOWN_BROKEN[case], strict=True))
    path, opts = SCANS[name]
    opts = {**opts, "phase": phase, "threads": 2}
    domain = load_domain(DATA_DIR / path, opts)
    domain.world = None
    mesh = mesher.generate(domain, opts)
    r = compare(mesh, domain, 0, image_phase(domain))
    assert (r["lost"], r["split"], r["merged"]) == ([], [], []), f"{case}: {r}"
    assert r["pieces"] == r["image"] > 0
