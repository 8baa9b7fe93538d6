"""Generated porous volumes: Gaussian-filtered white noise (correlation length 1–8 voxels)
thresholded at a porosity of 0.1–0.9, boxes of 12–26 voxels that are not multiples of the BCC
cell, isotropic and anisotropic spacing, both lattice orientations, every ``material``, grey
(threshold) and boolean inputs, with and without ``keep_largest``, at the default h_min and at
h_min = 2 voxels. Each guarantee of ``guarantees.py`` is one test over the same generated
meshes (each mesh is made and measured once, then read from a cache)."""
from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from scipy import ndimage

import mesher
from mesher.io import volume_domain
from mesher.io.volume import Volume

from .guarantees import DIHEDRAL_FLOOR_VOXEL, GROUPS, PROPERTY_SETTINGS, broken, measure

SIZES = [n for n in range(12, 27) if n % 8]
SPACINGS = [(1.0, 1.0, 1.0), (1.0, 0.8, 1.3), (0.5, 0.5, 1.25), (2.0, 1.0, 1.0)]


@st.composite
def porous_cases(draw):
    return dict(
        shape=tuple(draw(st.sampled_from(SIZES)) for _ in range(3)),
        corr=draw(st.floats(1.0, 8.0)),
        porosity=draw(st.floats(0.1, 0.9)),
        seed=draw(st.integers(0, 2 ** 31 - 1)),
        spacing=draw(st.sampled_from(SPACINGS)),
        origin=draw(st.sampled_from([(0.0, 0.0, 0.0), (-3.25, 10.5, 0.125)])),
        grey=draw(st.booleans()),
        keep_largest=draw(st.booleans()),
        orientation=draw(st.sampled_from(["aligned", "rotated"])),
        material=draw(st.sampled_from(["inside", "outside", "both"])),
        h_min_voxels=draw(st.sampled_from([None, 2.0])),
    )


def porous_volume(shape, corr, porosity, seed):
    """A float32 field whose `porosity` fraction of voxels lies at or below 0."""
    rng = np.random.default_rng(seed)
    f = ndimage.gaussian_filter(rng.standard_normal(shape), sigma=corr, mode="wrap")
    return (f - np.quantile(f, porosity)).astype(np.float32)


def mesh_case(case):
    field = porous_volume(case["shape"], case["corr"], case["porosity"], case["seed"])
    opts = {"spacing": case["spacing"], "origin": case["origin"], "threads": 1,
            "orientation": case["orientation"], "material": case["material"],
            "keep_largest": case["keep_largest"]}
    if case["grey"]:
        opts.update(threshold=0.0, phase="below")
        array = field
    else:
        array = field <= 0
    voxel = min(case["spacing"])
    if case["h_min_voxels"]:
        opts["h_min"] = case["h_min_voxels"] * voxel
    domain = volume_domain(Volume(array, case["spacing"], case["origin"]), opts)
    mesh = mesher.generate(domain, opts)
    h_surface = opts.get("h_min", voxel)
    return mesh, domain, h_surface


@functools.lru_cache(maxsize=None)
def _broken_of(case_json):
    case = json.loads(case_json)
    for k in ("shape", "spacing", "origin"):
        case[k] = tuple(case[k])
    mesh, domain, h_surface = mesh_case(case)
    r = measure(mesh, domain.box, domain.indicator(), h_surface, case["material"])
    one_piece = case["keep_largest"]
    return broken(r, DIHEDRAL_FLOOR_VOXEL, one_piece=one_piece,
                  min_piece_volume=float(np.prod(case["spacing"])) / 8)


def check(case, group):
    bad = broken_in_group(case, group)
    assert not bad, f"{case}: {bad}"


def broken_in_group(case, group):
    return {k: v for k, v in _broken_of(json.dumps(case, sort_keys=True)).items()
            if k in GROUPS[group]}


# Cases generated here that broke a guarantee on the mesher as first tested (what broke, by how
# much, in the comment); they are tried first on every run.
REGRESSIONS = [
    # keep_largest, material both: region 1 in 19 pieces (18 of a few tets); 28 non-manifold
    # vertices; mean q 0.706
    dict(shape=(26, 25, 26), corr=1.0, porosity=0.7378506651757999, seed=149,
         spacing=(1.0, 1.0, 1.0), origin=(-3.25, 10.5, 0.125), grey=False, keep_largest=True,
         orientation="aligned", material="both", h_min_voxels=None),
    # smoothing moved 3 interface nodes out of the box (y faces of the rotated lattice), the
    # farthest by 0.756 voxel; 35 non-manifold vertices; min dihedral 0.32°; mean q 0.637
    dict(shape=(30, 30, 19), corr=1.0, porosity=0.437001017395374, seed=298,
         spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0), grey=False, keep_largest=False,
         orientation="rotated", material="outside", h_min_voxels=2.0),
    # 4 non-manifold vertices; a piece of 1 tet (0.027 voxel³); min dihedral 2.03°; mean q 0.736
    dict(shape=(26, 23, 20), corr=1.0915570723655803, porosity=0.8648354133548332, seed=152400,
         spacing=(1.0, 0.8, 1.3), origin=(-3.25, 10.5, 0.125), grey=True, keep_largest=False,
         orientation="rotated", material="outside", h_min_voxels=None),
    # h_min = 2 voxels on voxel-scale pores: volume off by 435 (tolerance 266); 5 non-manifold
    # vertices; mean q 0.620
    dict(shape=(19, 26, 15), corr=1.0, porosity=0.1, seed=212164922, spacing=(2.0, 1.0, 1.0),
         origin=(0.0, 0.0, 0.0), grey=False, keep_largest=False, orientation="rotated",
         material="inside", h_min_voxels=2.0),
]


def with_regressions(f):
    for case in REGRESSIONS:
        f = example(case)(f)
    return f


HOLDING = ["valid", "box", "one_piece", "small_pieces"]
NOT_YET = {
    "volume": "at h_min = 2 voxels, pores of about one voxel are not resolved: the volume is "
              "off by up to 1.6 times the tolerance",
    "manifold": "non-manifold vertices remain where two pieces of a phase touch at a node",
    "min_dihedral": "the 5° floor is not met at every box face and edge",
    "mean_q": "mean q is below 0.75 on surface-dominated volumes (correlation length ~1 voxel)",
}


@pytest.mark.parametrize("group", HOLDING + list(NOT_YET))
def test_porous_volume_meshes_keep_the_guarantee(group, request):
    if group in NOT_YET:
        request.applymarker(pytest.mark.xfail(reason=NOT_YET[group], strict=True))

    @PROPERTY_SETTINGS
    @with_regressions
    @given(porous_cases())
    def run(case):
        check(case, group)

    run()


def test_pinched_vertices_are_repaired_and_the_statistic_says_what_is_left():
    """The first regression case had 35 non-manifold vertices with pinches_left 0: the pinch
    repair saw only edges. Now the nodes where the surface pinches are moved off it, and what
    the statistic says is left is what the mesh has."""
    from tests.mesher.meshcheck_helpers import nonmanifold_vertices

    mesh, _, _ = mesh_case(REGRESSIONS[1])
    core = mesh.info["core"]
    assert core["vertices_unpinned"] > 0
    left = len(nonmanifold_vertices({k: getattr(mesh, k) for k in
                                     ("points", "tets", "region", "faces", "face_patch")}))
    assert core["pinched_vertices_left"] == left == 0
