"""The reference meshes of the core: SHA-1 (first 16 digits) of points, tets, region, faces,
face_patch and face_region of each case on 1 and 2 threads, against the values below. A change
meant to keep the meshes must keep these; one that changes them says so and records the new ones.

    .venv/bin/python bench/hashes.py [CASE ...]     (from the checkout's root; exit 1 on a change)

The cases cover the box planes (boxcut_rot, rotated lattice), both materials, the outside material
(torus_out), roughness refinement (rough), a voxel volume (berea48_both, a crop of
tests/data/ct/berea_128.tif) and the pinch repair (blob16)."""
import hashlib
import sys
import time

import numpy as np
import tifffile

sys.path.insert(0, "tests/mesher")
from mesher import _core  # noqa: E402
from mesher.domain import CsgDomain, InsideRule, VoxelDomain  # noqa: E402
from test_conform import PINCH_BLOB_16  # noqa: E402
from test_csg import disjoint_pack  # noqa: E402


def gen(d, **o):  # (the cases' frames are the identity: spacing 1, origin 0)
    f = d.core_frame()
    return _core.generate(d.core_indicator(), list(f.lo), list(f.hi), o, None)
def csg(shape):
    return CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]}, "shape": shape})
arr = tifffile.imread("tests/data/ct/berea_128.tif")[:48, :48, :48]
def berea(**o):
    return gen(VoxelDomain(np.ascontiguousarray(arr), rule=InsideRule("threshold", threshold=127.5, phase="below")), **o)
def blob16(**o):
    a = np.unpackbits(np.frombuffer(bytes.fromhex(PINCH_BLOB_16), np.uint8)).reshape(16, 16, 16)
    d = VoxelDomain(np.ascontiguousarray(a), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0),
                    InsideRule("threshold", threshold=0.5, phase="above"))
    return gen(d, h_min=2.0, h_surface=2.0, h_max=8.0, **o)
r = 0.09
CASES = {
    "pack125": lambda **o: gen(csg({"spheres": {"centers": disjoint_pack(125, r).tolist(), "radii": r}}),
                               h_max=0.125, h_min=r / 2.5, smooth_iterations=0, **o),
    "sphere_both": lambda **o: gen(csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.37}}),
                              h_max=0.24, h_min=0.03, h_surface=0.03, material="both", **o),
    "torus_out": lambda **o: gen(csg({"torus": {"center": [0.5, 0.5, 0.5], "axis": [0, 0, 1], "major": 0.3,
                                            "minor": 0.1}}), h_max=0.2, h_min=0.025, material="outside", **o),
    "boxcut_rot": lambda **o: gen(csg({"sphere": {"center": [0.5, 0.5, 0.45], "radius": 0.6}}),
                              h_max=0.2, h_min=0.03, material="both", orientation="rotated", **o),
    "rough": lambda **o: gen(csg({"torus": {"center": [0.5, 0.5, 0.5], "axis": [1, 0, 1], "major": 0.3,
                                            "minor": 0.12}}), h_max=0.25, h_min=0.02, h_surface=0.08, roughness=0.02,
                                       roughness_voxel=0.02 / 4, **o),  # CSG: h_min/4 (mesher/sizing.py)
    "berea48_both": lambda **o: berea(h_min=1.0, h_surface=1.0, h_max=8.0, material="both", **o),
    "blob16": blob16,
}
REFERENCE = {  # case: (tets, hash), the same on 1 and 2 threads
    # the pinch repair moves the nodes where the surface pinches off it (716 on the pack, where
    # spheres come within a tet of each other; 4 on Berea): these two meshes changed with it.
    # Meshed in the frame of the coarse cell with ties decided relative to their scale
    # (docs/design.md §6): the nodes of every case but pack125 moved by rounding, and the three
    # cases whose h_max is not a power of two (sphere_both, torus_out, boxcut_rot) by a few tets
    "pack125": (165184, "7a1c1b2c9fdebc6b"),
    # Then the box-plane shifts down to q 0.001 where the split is twice as bad, sixteen rescue
    # sweeps and the plane clips' shifts held off the lattice's outer boundary: the three
    # meshes whose box faces are clipped and smoothed changed with them
    "sphere_both": (124631, "9365276e63d69d28"),
    "torus_out": (82344, "dcdeb6d77fd65e3f"),
    "boxcut_rot": (238258, "97a5e9b41dff9244"),
    "rough": (7720, "85c39f5b1881b0f3"),
    "berea48_both": (650847, "60af5bceae9df193"),
    "blob16": (4472, "1b3aa56e697d446e"),
}

names = sys.argv[1:] or list(CASES)
changed = []
for name in names:
    h = []
    t0 = time.time()
    for threads in (1, 2):
        m = CASES[name](threads=threads)
        s = hashlib.sha1()
        for k in ("points", "tets", "region", "faces", "face_patch", "face_region"):
            s.update(np.ascontiguousarray(m[k]).tobytes())
        h.append(s.hexdigest()[:16])
    ok = (len(m["tets"]), h[0]) == REFERENCE[name] and h[0] == h[1]
    print(name, len(m["tets"]), h[0], "same" if h[0] == h[1] else h[1], "ok" if ok else "CHANGED",
          f"{time.time() - t0:.1f}s", flush=True)
    if not ok:
        changed.append(name)
sys.exit(1 if changed else 0)
