"""Real scans that no tuning used (tests/data/ct and tests/data/mri, READMEs there): each phase,
at the default options and at h_min = 2 voxels, keeps each guarantee of ``guarantees.py``.
The CT scans are meshed as 32³ centre crops (whole scans take minutes with these checks); the
two MRI volumes whole (a flipped, and an oblique affine with anisotropic voxels). Each mesh is
made and measured once; every guarantee is its own test. KNOWN_BROKEN lists, with the figures
measured, the (scan, guarantee) pairs that do not hold yet: they are strict expected failures,
so one that starts to hold fails until it is taken off the list."""
from __future__ import annotations

import functools

import pytest

import mesher
from mesher.io import load_domain

from .guarantees import DIHEDRAL_FLOOR_VOXEL, GROUPS, broken, measure
from .scans import ct_scans

CROP = 32
SCANS = {
    **ct_scans(CROP),
    "anatomical": ("mri/anatomical.nii", {"threshold": "otsu"}),
    "aniso_vox": ("mri/aniso_vox.nii.gz", {"threshold": "otsu"}),
}
CASES = [(name, phase, h) for name in SCANS for phase in ("below", "above") for h in (None, 2.0)]

KNOWN_BROKEN: dict[tuple, str] = {
    ("berea-below-default", "mean_q"): "mean_q 0.733",
    ("berea-above-default", "mean_q"): "mean_q 0.731",
    ("ketton-below-default", "mean_q"): "mean_q 0.731",
    ("ketton-above-default", "manifold"): "nonmanifold_vertices 1",
    ("ketton-above-default", "mean_q"): "mean_q 0.731",
    ("fiberform-below-h_min_2", "mean_q"): "mean_q 0.742",
    ("soil-below-h_min_2", "mean_q"): "mean_q 0.729",
    ("soil-above-h_min_2", "mean_q"): "mean_q 0.741",
    ("anatomical-below-default", "manifold"): "nonmanifold_vertices 2",
    ("anatomical-below-default", "min_dihedral"): "min_dihedral 1.751",
    ("anatomical-below-default", "mean_q"): "mean_q 0.743",
    ("anatomical-below-h_min_2", "mean_q"): "mean_q 0.641",
    ("anatomical-above-default", "manifold"): "nonmanifold_vertices 1",
    ("anatomical-above-default", "min_dihedral"): "min_dihedral 1.485",
    ("anatomical-above-h_min_2", "min_dihedral"): "min_dihedral 2.930",
    ("anatomical-above-h_min_2", "mean_q"): "mean_q 0.724",
    ("aniso_vox-below-h_min_2", "mean_q"): "mean_q 0.737",
    ("aniso_vox-above-default", "manifold"): "nonmanifold_vertices 1",
    ("aniso_vox-above-default", "min_dihedral"): "min_dihedral 2.703",
    ("aniso_vox-above-h_min_2", "min_dihedral"): "min_dihedral 3.129",
}


@functools.lru_cache(maxsize=None)
def scan_broken(name, phase, h_min_voxels):
    from tests.conftest import DATA_DIR

    path, opts = SCANS[name]
    opts = {**opts, "phase": phase, "threads": 1}
    domain = load_domain(DATA_DIR / path, opts)
    # measured where the core meshes, in the box of voxel space: the map into the file's world
    # space (a rotation, a flip) keeps qualities and angles and is tested on its own
    domain.world = None
    voxel = domain.voxel_size
    if h_min_voxels:
        opts["h_min"] = h_min_voxels * voxel
    mesh = mesher.generate(domain, opts)
    h_surface = opts.get("h_min", voxel)
    r = measure(mesh, domain.box, domain.indicator(), h_surface, "inside")
    voxel_volume = 1.0
    for s in domain.spacing:
        voxel_volume *= s
    return broken(r, DIHEDRAL_FLOOR_VOXEL, min_piece_volume=voxel_volume / 8)


def _id(case):
    name, phase, h = case
    return f"{name}-{phase}-{'h_min_2' if h else 'default'}"


@pytest.mark.parametrize("group", list(GROUPS))
@pytest.mark.parametrize("case", CASES, ids=_id)
def test_real_scan_mesh_keeps_the_guarantee(case, group, request):
    reason = KNOWN_BROKEN.get((_id(case), group))
    if reason:
        request.applymarker(pytest.mark.xfail(reason=reason, strict=True))
    bad = {k: v for k, v in scan_broken(*case).items() if k in GROUPS[group]}
    assert not bad, f"{_id(case)}: {bad}"
