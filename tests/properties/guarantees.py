"""The guarantees every mesh keeps, whatever its input, as one measurement (``measure``) and one
list of broken guarantees (``broken``), shared by the generated-input and the real-scan tests.

Floors: min dihedral 10° on CSG meshes, 5° on voxel meshes; mean q 0.75. Volume: each region's
volume within VOLUME_TOL_H · h_surface · A of the input's (A: the interface area of the mesh), i.e.
the interface sits on average within a tenth of a surface tet of the input's surface; the input's
volume is the indicator sampled at SAMPLES_PER_H points per h_surface along each axis.
"""
from __future__ import annotations

import numpy as np
from hypothesis import Phase, settings

from tests.mesher.meshcheck_helpers import (FACES, check_mesh, guarantee_report, patch_area,
                                            tet_volumes)

#: no shrinking: a failure is reported with the generated case as it came (shrinking would mesh
#: hundreds of variants); the cases found failing are kept in the tests as explicit examples
PROPERTY_SETTINGS = settings(max_examples=20, phases=[Phase.explicit, Phase.generate])

DIHEDRAL_FLOOR_CSG = 10.0
DIHEDRAL_FLOOR_VOXEL = 5.0
MEAN_Q_FLOOR = 0.75
VOLUME_TOL_H = 0.1
SAMPLES_PER_H = 3


def as_dict(mesh) -> dict:
    return {k: getattr(mesh, k) for k in ("points", "tets", "region", "faces", "face_patch",
                                          "face_region")}


def sampled_inside_volume(indicator, box, step) -> float:
    """Volume of {indicator < 0} ∩ box by the midpoint rule on a grid of about `step`."""
    lo, hi = (np.asarray(c, float) for c in box)
    n = np.maximum(np.ceil((hi - lo) / step).astype(int), 1)
    d = (hi - lo) / n
    axes = [lo[a] + (np.arange(n[a]) + 0.5) * d[a] for a in range(3)]
    inside = 0
    # slab by slab along z: bounded memory
    X, Y = np.meshgrid(axes[0], axes[1], indexing="ij")
    xy = np.stack([X.ravel(), Y.ravel()], axis=1)
    for z in axes[2]:
        p = np.ascontiguousarray(np.column_stack([xy, np.full(len(xy), z)]))
        inside += int(np.count_nonzero(np.asarray(indicator.values(p)) < 0))
    return float(inside * np.prod(d))


def measure(mesh, box, indicator, h_surface, material) -> dict:
    """Every guarantee's figure for one mesh."""
    m = as_dict(mesh)
    r = guarantee_report(m, box)
    lo, hi = (np.asarray(c, float) for c in box)
    v_in = sampled_inside_volume(indicator, box, h_surface / SAMPLES_PER_H)
    v_box = float(np.prod(hi - lo))
    expect = {"inside": {0: v_in}, "outside": {1: v_box - v_in},
              "both": {0: v_in, 1: v_box - v_in}}[material]
    vol = tet_volumes(m["points"], m["tets"])
    area = patch_area(m, 0)
    tol = VOLUME_TOL_H * h_surface * area
    r["volume_tol"] = tol
    r["volume_error"] = {reg: float(vol[m["region"] == reg].sum() - v) for reg, v in expect.items()}
    try:
        check_mesh(m)
        r["valid"] = "ok"
    except AssertionError as e:
        r["valid"] = str(e)
    info = getattr(mesh, "info", {}).get("core", {})
    r["pinches_left"] = info.get("pinches_left")
    return r


#: the guarantees, grouped as the tests assert them (``broken`` names each failure by its key)
GROUPS = {
    "valid": ("valid",),
    "box": ("outside", "off_plane", "off_edge"),
    "manifold": ("nonmanifold_vertices", "nonmanifold_edges"),
    "one_piece": ("pieces",),
    "small_pieces": ("small_piece",),
    "volume": ("volume",),
    "min_dihedral": ("min_dihedral",),
    "mean_q": ("mean_q",),
}


def broken(r: dict, dihedral_floor: float, *, one_piece: bool = False,
           min_piece_volume: float = 0.0, group: str | None = None) -> dict:
    """The guarantees a measurement breaks: {name: figure}. one_piece: every region must be one
    face-connected piece (keep_largest); min_piece_volume: the smallest piece any region may
    keep; group: only the guarantees of that GROUPS entry."""
    bad = _broken(r, dihedral_floor, one_piece, min_piece_volume)
    if group is not None:
        bad = {k: v for k, v in bad.items() if k in GROUPS[group]}
    return bad


def _broken(r, dihedral_floor, one_piece, min_piece_volume):
    bad = {}
    if r["valid"] != "ok":
        bad["valid"] = r["valid"]
    for k in ("outside", "off_plane", "off_edge", "nonmanifold_vertices", "nonmanifold_edges"):
        if r[k]:
            bad[k] = r[k] if k != "outside" else (r[k], r["max_out"])
    if one_piece and any(n != 1 for n in r["pieces"].values()):
        bad["pieces"] = r["pieces"]
    if r["smallest_piece"][1] < min_piece_volume:
        bad["small_piece"] = (r["smallest_piece"], min_piece_volume)
    worst = max(r["volume_error"].values(), key=abs, default=0.0)
    if abs(worst) > r["volume_tol"]:
        bad["volume"] = (worst, r["volume_tol"])
    if r["min_dihedral"] < dihedral_floor:
        bad["min_dihedral"] = r["min_dihedral"]
    if r["mean_q"] < MEAN_Q_FLOOR:
        bad["mean_q"] = r["mean_q"]
    return bad
