"""The whole C++ pipeline, _core.generate: build_template (refinement) -> conform -> smooth, with
timings, counters, progress and cancellation."""
from __future__ import annotations

import os

import numpy as np
import pytest
import tifffile

from mesher import _core
from mesher.domain import CsgDomain, InsideRule, VoxelDomain

from meshcheck_helpers import check_mesh, mesh_volume, patch_area, quality_summary

UNIT = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])


def csg(shape, box=UNIT):
    return CsgDomain({"box": {"min": list(box[0]), "max": list(box[1])}, "shape": shape})


def generate(dom, progress=None, **opts):
    lo, hi = dom.box
    return _core.generate(dom.indicator(), list(lo), list(hi), opts, progress)


@pytest.fixture(scope="module")
def sphere_mesh():
    r = 0.3
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": r}})
    return dom, r, generate(dom, h_max=0.2, h_min=r / 12)


def test_sphere_is_valid_and_accurate(sphere_mesh):
    dom, r, m = sphere_mesh
    check_mesh(m, dom.indicator(), dom.box)
    assert mesh_volume(m) == pytest.approx(4 / 3 * np.pi * r ** 3, rel=5e-3)
    assert patch_area(m, 0) == pytest.approx(4 * np.pi * r ** 2, rel=1e-2)
    s = quality_summary(m)
    assert s["mean_q"] >= 0.72
    assert s["min_dihedral"] >= 5.0


def test_result_arrays_timings_and_counters(sphere_mesh):
    _, _, m = sphere_mesh
    assert m["points"].dtype == np.float64 and m["points"].shape[1] == 3
    assert m["tets"].dtype == np.int32 and m["tets"].shape[1] == 4
    assert m["region"].dtype == np.int8 and m["face_patch"].dtype == np.int8
    assert m["face_region"].dtype == np.int8 and m["faces"].dtype == np.int32
    assert m["points"].flags["C_CONTIGUOUS"] and m["tets"].flags["C_CONTIGUOUS"]
    for stage in ("refine", "conform", "smooth", "total"):
        assert m["timings_s"][stage] >= 0
    info = m["info"]
    assert info["n_tets"] == len(m["tets"]) and info["n_nodes"] == len(m["points"])
    for key in ("nodes_shifted", "tets_split", "steiner_points", "crossing_edges", "smooth_moves"):
        assert key in info
    assert info["nodes_shifted"] > 0 and info["tets_split"] > 0


@pytest.mark.parametrize("orientation", ["aligned", "rotated"])
def test_unit_box_inside_the_object_has_volume_one(orientation):
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 3.0}})
    m = generate(dom, h_max=0.25, h_min=0.125, orientation=orientation)
    check_mesh(m, dom.indicator(), dom.box)
    assert mesh_volume(m) == pytest.approx(1.0, abs=1e-6)
    for patch in range(1, 7):
        assert patch_area(m, patch) == pytest.approx(1.0, abs=1e-9)


def test_material_both_box_minus_spheres():
    shape = {"difference": [{"box": {"min": [-1, -1, -1], "max": [2, 2, 2]}},
                            {"spheres": {"centers": [[0.3, 0.3, 0.3], [0.7, 0.6, 0.6], [0, 1, 0.5]],
                                         "radii": [0.2, 0.25, 0.3]}}]}
    dom = csg(shape)
    m = generate(dom, h_max=0.25, h_min=0.05, material="both", orientation="rotated")
    check_mesh(m, dom.indicator(), dom.box)
    assert mesh_volume(m, 0) + mesh_volume(m, 1) == pytest.approx(1.0, abs=1e-6)
    assert set(np.unique(m["region"])) == {0, 1}


def test_berea_crop_volume_fraction(ct_dir):
    vol = tifffile.imread(ct_dir / "berea_128.tif")
    crop = np.ascontiguousarray(vol[:64, :64, :64])
    dom = VoxelDomain(crop, rule=InsideRule("threshold", threshold=127.5, phase="below"))
    m = generate(dom, h_max=8.0, h_min=1.0, smooth_iterations=0)
    check_mesh(m, dom.indicator(), dom.box, surface_tol=1e-4)
    frac = mesh_volume(m) / 64 ** 3
    assert abs(frac - dom.voxel_fraction()) < 0.02


@pytest.mark.parametrize("touch", [False, True])
def test_a_voxel_pore_clear_of_the_box_is_not_clipped_by_its_planes(touch):
    # A spherical pore (radius 9 voxels) in a 32³ solid: the tets that reach the box are all in
    # the solid (the voxel field's classify_box), so no plane clips (box_clear) and no box faces.
    # With touch, a pore slab along the face x = 0 too: the kept pore reaches the box, the planes
    # clip as usual and the slab has box faces.
    n = 32
    z, y, x = np.mgrid[:n, :n, :n] + 0.5
    vol = np.where((x - 16) ** 2 + (y - 16) ** 2 + (z - 16) ** 2 < 81, 0, 255).astype(np.uint8)
    if touch:
        vol[:, :, :3] = 0
    dom = VoxelDomain(vol, rule=InsideRule("threshold", threshold=127.5, phase="below"))
    m = generate(dom, h_max=8.0, h_min=1.0, smooth_iterations=2)
    check_mesh(m, dom.indicator(), dom.box, surface_tol=1e-4)
    assert m["info"]["box_clear"] == (0.0 if touch else 1.0)
    assert bool(np.any(m["face_patch"] > 0)) == touch
    assert mesh_volume(m) / n ** 3 == pytest.approx(dom.voxel_fraction(), rel=0.03)


def test_progress_reports_every_stage():
    calls = []
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}})
    generate(dom, progress=lambda stage, f: calls.append((stage, f)), h_max=0.25, h_min=0.06)
    stages = [s for s, _ in calls]
    for stage in ("refine", "conform", "smooth"):
        assert stage in stages
    assert stages.index("refine") < stages.index("conform") < stages.index("smooth")
    assert all(0.0 <= f <= 1.0 for _, f in calls)
    assert ("smooth", 1.0) in calls


def test_progress_false_cancels():
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}})
    seen = []

    def stop_in_conform(stage, f):
        seen.append(stage)
        return stage != "conform"

    with pytest.raises(_core.CoreCancelled):
        generate(dom, progress=stop_in_conform, h_max=0.25, h_min=0.06)
    assert "smooth" not in seen


def test_exception_in_progress_is_reraised():
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}})

    class Boom(Exception):
        pass

    def boom(stage, f):
        if stage == "smooth":
            raise Boom("from the callback")

    with pytest.raises(Boom, match="from the callback"):
        generate(dom, progress=boom, h_max=0.25, h_min=0.06)


def test_bad_options_and_box_are_refused():
    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}})
    with pytest.raises(ValueError, match="no_such_option"):
        generate(dom, no_such_option=1)
    with pytest.raises(ValueError, match="material"):
        generate(dom, h_max=0.25, h_min=0.06, material="liquid")
    with pytest.raises(ValueError, match="box"):
        _core.generate(dom.indicator(), [0, 0, 0], [1, 0, 1], {"h_max": 0.25})


def _digest(m):
    return [np.asarray(m[k]).tobytes() for k in ("points", "tets", "region", "faces")]


def test_two_meshes_at_once_from_two_python_threads():
    """The core's thread pool serves one call at a time; a second call made while it is busy
    runs on threads of its own, and both give the mesh a call alone gives."""
    import threading

    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}})
    alone = _digest(generate(dom, h_max=0.2, h_min=0.02, threads=2))
    results = [None] * 4

    def run(i):
        results[i] = _digest(generate(dom, h_max=0.2, h_min=0.02, threads=2))

    workers = [threading.Thread(target=run, args=(i,)) for i in range(4)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=120)
    assert not any(w.is_alive() for w in workers)
    assert all(r == alone for r in results)


def test_meshing_in_a_forked_child():
    """A child forked from a process whose pool is started (the worker forks its job processes)
    has none of the pool's threads: it meshes all the same, the same mesh."""
    import multiprocessing as mp

    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}})
    parent = _digest(generate(dom, h_max=0.2, h_min=0.03, threads=2))
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    child = ctx.Process(target=lambda: q.put(_digest(generate(dom, h_max=0.2, h_min=0.03, threads=2))))
    child.start()
    got = q.get(timeout=120)
    child.join(timeout=30)
    assert child.exitcode == 0
    assert got == parent


def test_an_idle_pool_uses_no_cpu():
    """The pool's threads spin only briefly (up to 0.3 ms) for the next parallel loop, then sleep:
    after a mesh, a process that waits (a worker between jobs) takes no CPU time."""
    import resource
    import time

    def cpu_seconds():
        ru = resource.getrusage(resource.RUSAGE_SELF)  # every thread of the process
        return ru.ru_utime + ru.ru_stime

    dom = csg({"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}})
    generate(dom, h_max=0.2, h_min=0.03, threads=3)  # two pool threads
    before = cpu_seconds()
    time.sleep(1.0)
    assert cpu_seconds() - before < 0.2  # a thread left spinning would take about 1 s per thread


THREADS_SCRIPT = """
import json, os, sys
import numpy as np, tifffile
from mesher import MeshOptions, api
from mesher.io import load_domain
threads, folder = int(sys.argv[1]), sys.argv[2]
torus = os.path.join(folder, "torus.json")
with open(torus, "w") as f:
    json.dump({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
               "shape": {"torus": {"center": [0.5, 0.5, 0.5], "axis": [0, 1, 2], "major": 0.3, "minor": 0.1}}}, f)
pack = os.path.join(folder, "pack.json")
g = (np.arange(4) + 0.5) / 4
centres = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
with open(pack, "w") as f:
    json.dump({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
               "shape": {"spheres": {"centers": centres.tolist(), "radii": [0.1] * len(centres)}}}, f)
z, y, x = np.mgrid[0:24, 0:24, 0:24]
scan = os.path.join(folder, "scan.tif")
tifffile.imwrite(scan, (np.sin(x / 3.0) + np.sin(y / 4.0) + np.sin(z / 5.0) > 0.3).astype(np.uint8) * 255)
n = 0
# roughness on: its samples and the template's node values are the indicators' work inside the
# refinement's parallel loops
for path, opts in [(torus, dict(h_min=0.01, h_surface=0.04, h_max=0.2, roughness=0.05)),
                   (pack, dict(h_min=0.03, h_max=0.2)),
                   (scan, dict(threshold=127.5, phase="above", h_min=0.5, h_surface=2.0, h_max=8.0, roughness=0.1))]:
    o = MeshOptions(**opts, threads=threads)
    n += len(api.generate(load_domain(path, o), o).tets)
print(n, len(os.listdir("/proc/self/task")))
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs /proc")
@pytest.mark.parametrize("threads", [1, 2])
def test_a_mesh_runs_on_as_many_threads_as_asked(threads, tmp_path):
    """From the files to the mesh as the CLI and the worker run it, threads = 1 meshes on the
    calling thread alone (the indicators' set-up, roughness and node values included), and
    threads = 2 leaves one pool thread beside it. Counted in a fresh process (no pool yet,
    OpenBLAS on one thread) after the meshes."""
    import subprocess
    import sys

    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", THREADS_SCRIPT, str(threads), str(tmp_path)],
                       capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    tets, live = (int(w) for w in r.stdout.split())
    assert tets > 10_000
    assert live == threads


MEMORY_SCRIPT = """
import resource, sys
lim = int(float(sys.argv[1]) * 2**30)
resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
from mesher import api
from mesher.domain import CsgDomain
from mesher.errors import LimitError
dom = CsgDomain({"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
                 "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}})
try:
    api.generate(dom, dict(h_max=0.1, h_min=0.0015, threads=2))
    print("meshed")
except LimitError as e:
    print("limit", e.limit)
print("then", len(api.generate(dom, dict(h_max=0.2, h_min=0.03, threads=2)).tets))
"""


@pytest.mark.parametrize("gib", [1.0, 1.5, 2.0])
def test_running_out_of_memory_fails_the_call_not_the_process(gib):
    """Under an address-space limit a mesh too large for it (tens of millions of template tets)
    fails with LimitError('memory') wherever the allocation fails, on the calling thread or in a
    task of the thread pool, and the same process then meshes a small sphere: no crash, no hang."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", MEMORY_SCRIPT, str(gib)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    words = r.stdout.split()
    assert words[:3] == ["limit", "memory", "then"], r.stdout
    assert int(words[3]) > 10_000


def test_same_mesh_on_one_or_two_threads(ct_dir):
    """Refinement, conformity and smoothing give the same mesh, bit for bit, on 1 and 2 threads."""
    vol = tifffile.imread(ct_dir / "berea_128.tif")[:40, :40, :40]
    dom = VoxelDomain(vol, rule=InsideRule("threshold", threshold=127, phase="below"))
    m1, m2 = (generate(dom, h_max=8, h_min=1, threads=t) for t in (1, 2))
    assert len(m1["tets"]) > 100_000
    for key in ("points", "tets", "region", "faces", "face_patch", "face_region"):
        np.testing.assert_array_equal(m1[key], m2[key], err_msg=key)


def test_same_conforming_mesh_when_the_node_ranges_split(ct_dir):
    """Conformity sorts crossing edges, boundary faces and pinch candidates by node on all threads,
    one range of node ids per thread once a mesh has 2^16 nodes per range: with 1, 2 and 3 ranges
    the mesh is the same, bit for bit (material both keeps the interface and both regions)."""
    vol = tifffile.imread(ct_dir / "berea_128.tif")[:64, :64, :64]
    dom = VoxelDomain(vol, rule=InsideRule("threshold", threshold=127.5, phase="below"))
    runs = [generate(dom, h_max=8, h_min=1, material="both", smooth_iterations=0, threads=t)
            for t in (1, 2, 3)]
    assert len(runs[0]["points"]) > 3 * 2**16
    assert len(runs[0]["faces"]) > 100_000
    for m in runs[1:]:
        for key in ("points", "tets", "region", "faces", "face_patch", "face_region"):
            np.testing.assert_array_equal(runs[0][key], m[key], err_msg=key)
