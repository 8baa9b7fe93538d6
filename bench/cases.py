"""Benchmark inputs: real CT scans, generated porous media and CSG shapes.

Every case is materialised once into the cache folder (``bench/.cache`` by default) as the file
that every mesher reads: a volume (``.npy`` or ``.tif``) or a CSG spec (``.json``), plus a
``case.json`` with what the meshers need to treat it alike (inside rule, target sizes, the
reference volume the meshes are compared with).

Conventions (docs/design.md §3): arrays are [z, y, x]; voxel (i, j, k) is the unit cube at (k, j, i);
the box of a volume is the whole array extent. Reference volume of a volume case = the voxel
fraction of the inside phase times the box volume; of a CSG case = its exact volume.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import zipfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
CT_DIR = ROOT / "tests" / "data" / "ct"
#: a folder holding berea_400.zip, too large to keep in the repository (source: CT_DIR/README.md)
LARGE_DATA_ENV = "BCCMESH_LARGE_DATA"
DEFAULT_CACHE = HERE / ".cache"


@dataclasses.dataclass
class Case:
    """One input, as every mesher gets it."""

    name: str
    kind: str                 # "volume" | "csg"
    path: str                 # the file bccmesh reads (volume or CSG JSON)
    box_lo: tuple
    box_hi: tuple
    ref_volume: float         # voxel fraction x box volume, or the exact CSG volume
    h: float                  # target edge length near the surface (physical units)
    h_max: float              # coarsest element (bccmesh h_max; peers: interior size)
    options: dict             # bccmesh MeshOptions (inside rule, sizes)
    inside_value: float = 1.0  # volumes: peers mesh {array == inside_value} (binary) ...
    inside_below: bool = False  # ... or {array <= threshold} when True (grey data, 0 = pore)
    threshold: float = 0.5
    surface_path: str = ""    # CSG cases: sampled signed distance (.npy) for the peers' surface
    surface_spacing: float = 0.0
    surface_origin: tuple = (0.0, 0.0, 0.0)
    note: str = ""
    small: bool = True        # fTetWild only runs on small cases
    # a case too big for a run bounded by --max-tets: its size is estimated from a smaller case of
    # the same run, ``estimate_from``'s bccmesh tets times ``estimate_factor``
    estimate_from: str = ""
    estimate_factor: float = 0.0

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> "Case":
        return cls(**d)


# ------------------------------------------------------------------------------------------
# generated porous media


def blob_volume(n: int, porosity: float = 0.7, sigma: float | None = None, seed: int = 0) -> np.ndarray:
    """A periodic "blob" volume: white noise smoothed by a periodic Gaussian filter, thresholded
    so that the pore phase (value 1) fills ``porosity`` of the voxels. The correlation length is
    fixed in voxels (sigma = 3 voxels by default, as for the 64^3 reference volume), so larger
    volumes hold more blobs of the same size and the mesh size grows like n^3."""
    from scipy import ndimage

    sigma = 3.0 if sigma is None else sigma
    rng = np.random.default_rng(seed)
    field = rng.standard_normal((n, n, n), dtype=np.float32)
    field = ndimage.gaussian_filter(field, sigma=sigma, mode="wrap", output=np.float32)
    t = np.quantile(field[:: max(1, n // 64)], 1.0 - porosity) if n > 128 else np.quantile(field, 1.0 - porosity)
    return (field >= t).astype(np.uint8)


# ------------------------------------------------------------------------------------------
# CSG shapes


def sphere_spec(radius: float = 0.4) -> dict:
    return {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
            "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": radius}}}


def sphere_pack(n_spheres: int = 10_000, fill: float = 0.25, seed: int = 0):
    """n non-overlapping spheres of one radius strictly inside the unit box (jittered cubic
    lattice), so that the exact volume of the union is n * 4/3 pi r^3."""
    m = math.ceil(n_spheres ** (1 / 3))
    cell = 1.0 / m
    r = (fill * 3 / (4 * math.pi * n_spheres)) ** (1 / 3)
    r = min(r, 0.4 * cell)
    jitter = 0.5 * cell - r - 0.02 * cell
    rng = np.random.default_rng(seed)
    idx = np.stack(np.meshgrid(np.arange(m), np.arange(m), np.arange(m), indexing="ij"), -1).reshape(-1, 3)
    idx = idx[rng.permutation(len(idx))[:n_spheres]]
    centres = (idx + 0.5) * cell + rng.uniform(-jitter, jitter, size=(n_spheres, 3))
    spec = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
            "shape": {"spheres": {"centers": centres.round(9).tolist(), "radii": [round(r, 9)] * n_spheres}}}
    return spec, centres, r


def sphere_sdf(centres: np.ndarray, radii: np.ndarray, n: int, lo=0.0, hi=1.0) -> np.ndarray:
    """Signed distance to a union of disjoint spheres sampled at the centres of an n^3 grid over
    [lo, hi]^3 (negative inside), [z, y, x] order, for the peers' marching-cubes surface."""
    from scipy.spatial import cKDTree

    s = (hi - lo) / n
    g = lo + (np.arange(n) + 0.5) * s
    tree = cKDTree(centres)
    out = np.empty((n, n, n), np.float32)
    yy, xx = np.meshgrid(g, g, indexing="ij")
    xy = np.stack([xx.ravel(), yy.ravel()], 1)
    k = min(len(centres), 4)
    for iz, z in enumerate(g):
        pts = np.column_stack([xy, np.full(len(xy), z)])
        d, j = tree.query(pts, k=k)
        d = d.reshape(len(pts), -1)
        j = j.reshape(len(pts), -1)
        out[iz] = (d - radii[j]).min(axis=1).reshape(n, n)
    return out


# ------------------------------------------------------------------------------------------
# the catalogue


def _voxel_case(name, path, arr_or_shape, pore_fraction, h, h_max, options, **kw) -> Case:
    shape = arr_or_shape
    box_hi = (float(shape[2]), float(shape[1]), float(shape[0]))
    vol = float(np.prod(shape)) * pore_fraction
    return Case(name=name, kind="volume", path=str(path), box_lo=(0.0, 0.0, 0.0), box_hi=box_hi,
                ref_volume=vol, h=h, h_max=h_max, options=options, **kw)


def make_case(name: str, cache: Path = DEFAULT_CACHE) -> Case:
    """Materialise the case ``name`` (see CASES) in ``cache`` and return it."""
    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    meta = cache / f"{name}.case.json"
    if meta.exists():
        c = Case.from_json(json.loads(meta.read_text()))
        if Path(c.path).exists():
            return c
    case = _build(name, cache)
    meta.write_text(json.dumps(case.to_json(), indent=1))
    return case


def _blob_case(name: str, n: int, cache: Path, h: float = 2.0, small: bool | None = None) -> Case:
    path = cache / f"blob_{n}.npy"
    if not path.exists():
        np.save(path, blob_volume(n))
    arr = np.load(path, mmap_mode="r")
    frac = float(np.count_nonzero(np.asarray(arr)) / arr.size)
    opts = dict(threshold=0.5, phase="above", h_min=h, h_surface=h, h_max=4 * h)
    return _voxel_case(name, path, arr.shape, frac, h, 4 * h, opts,
                       inside_value=1, threshold=0.5, inside_below=False,
                       small=(n <= 64) if small is None else small,
                       note=f"periodic blob {n}^3, porosity 0.7 (pore = 1), target edge {h:g} voxels")


#: the surface-rich generated volumes: ``fine<N>s<S>`` is an N^3 volume of Gaussian-filtered
#: noise with sigma = S/10 voxels (the correlation length, 1-2 voxels: finer than blob64's 3,
#: like real CT), thresholded at this porosity, from this seed
FINE_POROSITY = 0.5
FINE_SEED = 1


def fine_name(name: str) -> tuple[int, float] | None:
    """(N, sigma) of a case named ``fine<N>s<S>`` (sigma = S / 10 voxels), else None."""
    m = re.fullmatch(r"fine(\d+)s(\d+)", name)
    return (int(m.group(1)), int(m.group(2)) / 10) if m else None


def _fine_case(name: str, n: int, sigma: float, cache: Path) -> Case:
    path = cache / f"{name}_p{FINE_POROSITY:g}_seed{FINE_SEED}.npy"
    if not path.exists():
        np.save(path, blob_volume(n, porosity=FINE_POROSITY, sigma=sigma, seed=FINE_SEED))
    arr = np.load(path)
    frac = float(np.count_nonzero(arr) / arr.size)
    # voxel resolution at the surface, as for berea128: the features are 1-2 voxels wide
    opts = dict(threshold=0.5, phase="above", h_min=1.0, h_surface=1.0, h_max=8.0)
    return _voxel_case(name, path, arr.shape, frac, 1.0, 8.0, opts, inside_value=1,
                       threshold=0.5, inside_below=False, small=n <= 64,
                       note=f"surface-rich periodic volume {n}^3: Gaussian-filtered noise, "
                            f"sigma {sigma:g} voxels, porosity {FINE_POROSITY:g} (pore = 1), seed "
                            f"{FINE_SEED}; target edge 1 voxel")


def _build(name: str, cache: Path) -> Case:
    if fine_name(name):
        return _fine_case(name, *fine_name(name), cache)
    if name.startswith("blob"):
        # blob64 (the reference input), blob16 ... blob600 for the size sweep
        n = int(name[4:] or 64)
        return _blob_case(name, n, cache)
    if name == "berea128":
        import tifffile

        path = CT_DIR / "berea_128.tif"
        arr = tifffile.imread(path)
        frac = float(np.count_nonzero(arr == 0) / arr.size)
        opts = dict(threshold=127.5, phase="below", h_min=1.0, h_surface=1.0, h_max=8.0)
        return _voxel_case(name, path, arr.shape, frac, 1.0, 8.0, opts, inside_value=0,
                           threshold=127.5, inside_below=True, small=False,
                           note="Berea sandstone 128^3 (pore = 0), voxel resolution at the surface")
    if name == "berea400":
        import tifffile

        path = cache / "berea_400.tif"
        if not path.exists():
            folder = os.environ.get(LARGE_DATA_ENV)
            if not folder or not (Path(folder) / "berea_400.zip").is_file():
                raise FileNotFoundError(f"berea400 needs {LARGE_DATA_ENV}: a folder holding "
                                        "berea_400.zip")
            with zipfile.ZipFile(Path(folder) / "berea_400.zip") as z:
                member = [m for m in z.namelist() if m.lower().endswith((".tif", ".tiff"))][0]
                path.write_bytes(z.read(member))
        arr = tifffile.imread(path)
        frac = float(np.count_nonzero(arr == 0) / arr.size)
        opts = dict(threshold=127.5, phase="below", h_min=1.0, h_surface=1.0, h_max=8.0)
        return _voxel_case(name, path, arr.shape, frac, 1.0, 8.0, opts, inside_value=0,
                           threshold=127.5, inside_below=True, small=False,
                           estimate_from="berea128", estimate_factor=(arr.size / 128 ** 3),
                           note="Berea sandstone 400^3 (pore = 0), voxel resolution at the surface")
    if name == "sphere":
        r = 0.4
        spec = sphere_spec(r)
        path = cache / "sphere.json"
        path.write_text(json.dumps(spec))
        h = 0.04
        n = 50  # surface sample spacing h/2, like 1 voxel for an edge of 2 voxels
        sdf_path = cache / f"sphere_sdf_{n}.npy"
        if not sdf_path.exists():
            np.save(sdf_path, sphere_sdf(np.array([[0.5, 0.5, 0.5]]), np.array([r]), n))
        return Case(name=name, kind="csg", path=str(path), box_lo=(0, 0, 0), box_hi=(1, 1, 1),
                    ref_volume=4 / 3 * math.pi * r ** 3, h=h, h_max=8 * h,
                    options=dict(h_min=h, h_surface=h, h_max=8 * h),
                    surface_path=str(sdf_path), surface_spacing=1.0 / n, small=True,
                    note=f"CSG sphere r={r} in the unit box, surface edge {h}")
    if name == "pack10k":
        spec, centres, r = sphere_pack(10_000)
        path = cache / "pack10k.json"
        path.write_text(json.dumps(spec))
        h = r / 2
        n = int(round(2 / h))  # sample spacing h/2
        sdf_path = cache / f"pack10k_sdf_{n}.npy"
        if not sdf_path.exists():
            np.save(sdf_path, sphere_sdf(centres, np.full(len(centres), r), n))
        return Case(name=name, kind="csg", path=str(path), box_lo=(0, 0, 0), box_hi=(1, 1, 1),
                    ref_volume=len(centres) * 4 / 3 * math.pi * r ** 3, h=h, h_max=16 * h,
                    options=dict(h_min=h, h_surface=h, h_max=16 * h),
                    surface_path=str(sdf_path), surface_spacing=1.0 / n, small=False,
                    note=f"10 000 disjoint spheres r={r:.4f} in the unit box, surface edge {h:.4f}")
    if name == "tiny":
        # the smoke test's input: a 12^3 blob, bccmesh only
        return _blob_case("tiny", 12, cache, h=2.0, small=True)
    raise KeyError(f"unknown case {name!r}; known: {', '.join(CASES)}")


# name -> in the default (quick) selection
# (in this order: the big cases first, the small ones, on which every peer runs, last)
CASES = {
    "pack10k": True,
    "berea128": True,
    "fine96s16": True,
    "fine96s10": True,
    "sphere": True,
    "blob64": True,
    "berea400": False,
}
