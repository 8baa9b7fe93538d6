"""The meshers under test, each as one function ``run(case, threads) -> Result``.

Each function does the whole job from the input file on disk to the tetrahedra in memory:
bccmesh reads the volume or CSG spec, meshes it and computes its statistics (the pipeline the
issue's speed target is about); a peer reads the same volume, extracts its surface by marching
cubes (scikit-image) and tetrahedralises the inside of that surface. Writing the mesh file is
not part of the measured time (the worker does it afterwards).

Sizes: every mesher is asked for the case's target edge ``h`` at the surface and at most
``h_max`` inside (TetGen and Gmsh get ``h`` everywhere: they have no cheap grading from a
voxel surface; CGAL Mesh_3 gets the circumradius of the regular tet of edge h, h·√6/4, as its
cell bound and the circumradius of the equilateral triangle of edge h, h/√3, as its surface
Delaunay ball bound, with its usual facet angle 25°, radius-edge ratio 3 and a facet distance
of a quarter voxel; perturbation and exudation are on, pygalmesh's default).
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .cases import Case, fine_name

PEERS = ("tetgen", "gmsh", "cgal", "ftetwild")
MESHERS = ("bccmesh",) + PEERS


@dataclasses.dataclass
class Result:
    points: np.ndarray
    tets: np.ndarray
    stages: dict          # seconds per stage
    info: dict


MODULES = {"bccmesh": "mesher._core", "tetgen": "tetgen", "gmsh": "gmsh", "cgal": "pygalmesh",
           "ftetwild": "wildmeshing"}
# how to get each peer (what `make bench` tries; a failed install leaves a "not installed" row)
INSTALL = {"bccmesh": "make venv", "tetgen": "pip install tetgen", "gmsh": "pip install gmsh",
           "cgal": "apt-get install libcgal-dev libeigen3-dev; pip install pygalmesh",
           "ftetwild": "pip install wildmeshing"}


def installed(name: str) -> tuple[bool, str]:
    """Whether the mesher's module is installed, without importing it (the parent process of the
    benchmark stays small); why not, as the status of its row."""
    import importlib.util

    mod = MODULES[name]
    try:
        found = importlib.util.find_spec(mod) is not None
    except (ImportError, ValueError):
        found = False
    if found:
        return True, ""
    return False, f"not installed: {mod.split('.')[0]} ({INSTALL[name]})"


def available(name: str) -> tuple[bool, str]:
    """Whether a mesher can run here, and why not."""
    mod = MODULES[name]
    try:
        __import__(mod)
    except Exception as exc:  # an absent or broken package: reported in the table, not fatal
        return False, f"{mod} not importable ({type(exc).__name__}: {exc})"[:200]
    if name == "bccmesh":
        import mesher

        if not hasattr(mesher, "generate"):
            return False, "mesher.generate is not there yet"
    return True, ""


WARM = {
    "bccmesh": ("mesher", "mesher.api", "mesher.io", "mesher.stats", "mesher.domain", "mesher.csg",
                "mesher.preprocess", "scipy.ndimage", "tifffile"),
    "tetgen": ("tetgen", "skimage.measure", "tifffile"),
    "gmsh": ("gmsh", "skimage.measure", "tifffile"),
    "cgal": ("pygalmesh", "tifffile"),
    "ftetwild": ("wildmeshing", "skimage.measure", "tifffile"),
}


def warm_up(name: str) -> None:
    """Import what the mesher needs before its clock and its memory baseline start (every
    mesher alike): library loading is not meshing."""
    import importlib

    for mod in WARM[name]:
        try:
            importlib.import_module(mod)
        except ImportError:
            pass
    try:  # readers register lazily; load them all
        if name == "bccmesh":
            import mesher.io.readers  # noqa: F401
    except ImportError:
        pass


def applies(name: str, case: Case) -> tuple[bool, str]:
    """Whether a mesher is run on a case (the slow peers only on small cases)."""
    if name != "bccmesh" and fine_name(case.name):
        # the cost model's surface-rich cases; every peer times out on berea128 already
        return False, "the surface-rich cases are for bccmesh's cost model"
    if name == "ftetwild" and not case.small:
        return False, "fTetWild only on small cases"
    if name == "cgal" and case.name == "pack10k":
        # pygalmesh has no implicit union of 10 000 balls but a Python callback per point
        return False, "CGAL: no 10 000-ball domain in pygalmesh without a Python call per point"
    if name == "cgal" and case.name == "berea400":
        return False, "CGAL times out on berea128 already, 30 times smaller"
    return True, ""


# ------------------------------------------------------------------------------------------
# bccmesh


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (str, bool, int, float)) or x is None:
        return x
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)


def _patch_id(mesh, name: str) -> int:
    return next((int(i) for i, n in mesh.patch_names.items() if n == name), -1)


def run_bccmesh(case: Case, threads: int = 0) -> Result:
    import mesher
    from mesher import MeshOptions

    stages = {}
    t = time.perf_counter()
    opts = MeshOptions(**case.options, threads=threads)
    from mesher.io import load_domain

    domain = load_domain(case.path, opts)
    stages["read"] = time.perf_counter() - t
    t = time.perf_counter()
    mesh = mesher.generate(domain, opts)
    stages["generate"] = time.perf_counter() - t
    t = time.perf_counter()
    stats = mesher.compute_stats(mesh, opts)
    stages["stats"] = time.perf_counter() - t
    info = {"core_timings_s": {k: float(v) for k, v in dict(mesh.timings_s).items()},
            "core_info": _jsonable(dict(mesh.info)),
            "stats_q_mean": stats.get("quality", {}).get("mean"),
            "stats_n_tets": stats.get("n_tets"),
            # the cost model's counts (bench/cost_model.py): the core's output
            "core_n_tets": int(len(mesh.tets)),
            "core_n_interface_triangles": int(np.count_nonzero(
                np.asarray(mesh.face_patch) == _patch_id(mesh, "interface"))),
            "core_n_boundary_triangles": int(len(mesh.faces))}
    tets = np.asarray(mesh.tets)
    region = np.asarray(mesh.region)
    if len(region) == len(tets) and np.any(region != 0):
        tets = tets[region == 0]
    return Result(np.asarray(mesh.points), tets, stages, info)


# ------------------------------------------------------------------------------------------
# the peers' common front end: the same surface for all


def read_inside(case: Case):
    """The inside phase as a float32 array in [z, y, x] with its voxel spacing and origin, ready
    for marching cubes at level 0.5 (volumes: binary mask; CSG: from the signed distance)."""
    if case.kind == "volume":
        if case.path.endswith(".npy"):
            arr = np.load(case.path)
        else:
            import tifffile

            arr = tifffile.imread(case.path)
        if case.inside_below:
            mask = arr <= case.threshold
        else:
            mask = arr == case.inside_value
        return mask.astype(np.float32), 1.0, np.zeros(3)
    sdf = np.load(case.surface_path)
    # a smooth inside indicator whose 0.5 level is the zero level of the signed distance
    s = case.surface_spacing
    field = np.clip(0.5 - sdf / s, 0.0, 1.0).astype(np.float32)
    return field, s, np.asarray(case.box_lo, float)


def surface(case: Case):
    """Marching-cubes surface (scikit-image) of the inside: vertices (x, y, z) in physical units
    and triangles. The array is padded by one outside voxel so that the surface closes on the
    box faces (for a binary mask exactly on them: the 0.5 level lies midway between the last
    voxel centre and the pad)."""
    from skimage import measure

    field, s, origin = read_inside(case)
    field = np.pad(field, 1, constant_values=0.0)
    verts, faces, _, _ = measure.marching_cubes(field, level=0.5, allow_degenerate=False)
    xyz = (verts[:, ::-1] - 0.5) * s + origin
    return np.ascontiguousarray(xyz, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int32)


def regular_volume(h: float) -> float:
    return h ** 3 / (6 * math.sqrt(2))


# ------------------------------------------------------------------------------------------
# TetGen (PyPI tetgen)


def run_tetgen(case: Case, threads: int = 0) -> Result:
    import tetgen

    stages = {}
    t = time.perf_counter()
    v, f = surface(case)
    stages["surface"] = time.perf_counter() - t
    t = time.perf_counter()
    tg = tetgen.TetGen(v, f)
    # -p PLC, -q radius-edge bound 2 (TetGen's default quality refinement), -a max volume of a regular
    # tet of the target edge; -Y would keep the surface as is: not needed, Steiner points allowed
    # (as a switch string: the keyword form loses small maximum volumes, e.g. of the unit-box
    # CSG cases, and then skips the quality refinement)
    switches = f"pqa{regular_volume(case.h):.6e}Q"  # TetGen defaults: radius-edge 2.0
    nodes, elems = tg.tetrahedralize(switches=switches)[:2]
    stages["tetrahedralize"] = time.perf_counter() - t
    return Result(np.asarray(nodes), np.asarray(elems), stages,
                  {"surface_triangles": int(len(f)), "switches": switches})


# ------------------------------------------------------------------------------------------
# Gmsh (PyPI gmsh)


# 1 = Delaunay (Gmsh's default); HXT (10) fails on the multi-shell marching-cubes surfaces
ALGO3D = 1


def run_gmsh(case: Case, threads: int = 0) -> Result:
    import gmsh

    stages = {}
    t = time.perf_counter()
    v, f = surface(case)
    stages["surface"] = time.perf_counter() - t
    t = time.perf_counter()
    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", threads or 2)
        gmsh.option.setNumber("Mesh.Algorithm3D", ALGO3D)
        gmsh.option.setNumber("Mesh.MeshSizeMax", case.h)
        gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        gmsh.model.add("bench")
        s = gmsh.model.addDiscreteEntity(2)
        gmsh.model.mesh.addNodes(2, s, np.arange(1, len(v) + 1), v.ravel())
        gmsh.model.mesh.addElementsByType(s, 2, [], (f + 1).ravel())
        loop = gmsh.model.geo.addSurfaceLoop([s])
        gmsh.model.geo.addVolume([loop])
        gmsh.model.geo.synchronize()
        gmsh.model.mesh.generate(3)
        stages["generate"] = time.perf_counter() - t
        tags, coords, _ = gmsh.model.mesh.getNodes()
        etypes, _, enodes = gmsh.model.mesh.getElements(3)
        tets = np.concatenate([n for ty, n in zip(etypes, enodes) if ty == 4]).reshape(-1, 4)
        lookup = np.zeros(int(tags.max()) + 1, np.int64)
        lookup[tags.astype(np.int64)] = np.arange(len(tags))
        pts = coords.reshape(-1, 3)
        tets = lookup[tets.astype(np.int64)]
    finally:
        gmsh.finalize()
    return Result(pts, tets, stages, {"surface_triangles": int(len(f)), "algorithm3d": ALGO3D})


# ------------------------------------------------------------------------------------------
# CGAL Mesh_3 (pygalmesh)


def run_cgal(case: Case, threads: int = 0) -> Result:
    import pygalmesh

    stages = {}
    t = time.perf_counter()
    radius = case.h * math.sqrt(6) / 4  # circumradius of the regular tet of edge h
    facet = case.h / math.sqrt(3)       # circumradius of the equilateral triangle of edge h
    if case.kind == "volume":
        field, s, _ = read_inside(case)
        stages["read"] = time.perf_counter() - t
        t = time.perf_counter()
        vol = np.asfortranarray(field.astype(np.uint8).transpose(2, 1, 0))  # [x, y, z]
        m = pygalmesh.generate_from_array(vol, voxel_size=(s, s, s), max_cell_circumradius=radius,
                                          max_radius_surface_delaunay_ball=facet, min_facet_angle=25.0,
                                          max_facet_distance=0.25 * s, max_circumradius_edge_ratio=3.0,
                                          verbose=False)
    else:
        ball = case.path.endswith("sphere.json")
        if not ball:
            raise RuntimeError("CGAL runs on the sphere only among the CSG cases")
        import json

        sph = json.loads(open(case.path).read())["shape"]["sphere"]
        dom = pygalmesh.Ball(sph["center"], sph["radius"])
        m = pygalmesh.generate_mesh(dom, max_cell_circumradius=radius, max_radius_surface_delaunay_ball=facet,
                                    min_facet_angle=25.0, max_facet_distance=0.125 * case.h,
                                    max_circumradius_edge_ratio=3.0, verbose=False)
    stages["generate"] = time.perf_counter() - t
    tets = np.concatenate([c.data for c in m.cells if c.type == "tetra"])
    return Result(np.asarray(m.points, float), tets, stages, {})


# ------------------------------------------------------------------------------------------
# fTetWild (PyPI wildmeshing)


def run_ftetwild(case: Case, threads: int = 0) -> Result:
    import wildmeshing as wm

    stages = {}
    t = time.perf_counter()
    v, f = surface(case)
    stages["surface"] = time.perf_counter() - t
    t = time.perf_counter()
    diag = float(np.linalg.norm(v.max(0) - v.min(0)))
    tw = wm.Tetrahedralizer(stop_quality=10, edge_length_r=case.h / diag, max_its=40)
    tw.set_mesh(v, f)
    tw.tetrahedralize()
    pts, tets = tw.get_tet_mesh()[:2]
    stages["tetrahedralize"] = time.perf_counter() - t
    return Result(np.asarray(pts, float), np.asarray(tets), stages, {"surface_triangles": int(len(f))})


RUNNERS = {"bccmesh": run_bccmesh, "tetgen": run_tetgen, "gmsh": run_gmsh, "cgal": run_cgal,
           "ftetwild": run_ftetwild}
