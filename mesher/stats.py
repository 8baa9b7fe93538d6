"""Quality statistics of a mesh: the JSON of docs/design.md §4, written beside the mesh by the CLI and
served by the HTTP API. Measures are those of tests/tools/meshcheck.py (q = 9 (r/R)^2,
dihedral angles, diameter D = longest edge), computed in one parallel pass of the core
(core/metrics/metrics.hpp, mesh_stats) without per-tet arrays.
Table III's columns (paper §5) are under ``table_iii``; the histograms of q and D are those of
Fig. 12-13. Schema: openapi/stats.schema.json.
"""
from __future__ import annotations

import contextlib
import io
import resource
import sys
import time
from pathlib import Path

import numpy as np

from .errors import InputError
from .pieces import region_pieces

Q_BINS = 20          # q histogram over [0, 1]
DIHEDRAL_BINS = 36   # 5-degree bins over [0, 180]
DIAMETER_BINS = 20   # over [min D, max D]
P01 = 0.01           # the low quantile of q reported beside the median


def _box_volume(mesh) -> float:
    info = mesh.info or {}
    box = info.get("box")
    if box:  # in voxel space: a map into world space scales it by |det|
        ext = np.asarray(box["max"], float) - np.asarray(box["min"], float)
        return float(np.prod(ext)) * abs(float((info.get("world") or {}).get("det", 1.0)))
    if len(mesh.points):
        return float(np.prod(mesh.points.max(axis=0) - mesh.points.min(axis=0)))
    return 0.0


def peak_memory_bytes() -> int:
    """Peak resident set size of this process (ru_maxrss: KiB on Linux, bytes on macOS)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(rss if sys.platform == "darwin" else rss * 1024)


def _order_ranks(n: int) -> tuple[list[int], float]:
    """0-based ranks of the sorted q that numpy's median and 1 % quantile read, and the weight
    of the quantile's upper neighbour (numpy's "linear" method)."""
    vi = (n - 1) * P01
    lo = int(np.floor(vi))
    return sorted({(n - 1) // 2, n // 2, lo, min(lo + 1, n - 1)}), vi - lo


def _lerp(a: float, b: float, t: float) -> float:
    """numpy's quantile interpolation between neighbours a <= b, value for value."""
    diff = b - a
    return float(b - diff * (1 - t)) if t >= 0.5 else float(a + diff * t)


def _int8_ids(a: np.ndarray, what: str) -> np.ndarray:
    """Ids as the core's statistics take them (int8): int32 ids of CSG materials fit."""
    if a.dtype == np.int8:
        return a
    if len(a) and (a.min() < -128 or a.max() > 127):
        raise InputError(f"more {what} ids than the statistics take (-128 .. 127)", field=what)
    return a.astype(np.int8)


def _with_dropped(pieces: dict, dropped: dict, rid: int) -> dict:
    """The region's pieces and, when generate() made the mesh, the pieces below min_piece_volume
    it dropped (removed, or joined to the other region with material both)."""
    d = dropped.get(rid, dropped.get(str(rid)))
    if d is None:
        return pieces
    return {**pieces, "dropped": {"count": int(d["count"]), "tets": int(d["tets"]),
                                  "volume": float(d["volume"])}}


def compute_stats(mesh, options=None, domain_info: dict | None = None) -> dict:
    """The statistics JSON (docs/design.md §4) of a ``mesher.Mesh``. ``options``: the MeshOptions (or
    dict) the mesh was made with; ``domain_info``: what the input's preprocessing did.

    All figures come from one call into the core (``_core.mesh_stats``: one parallel pass over
    the tets, one over the faces, no per-tet arrays); the median and the 1 % quantile are the
    exact order statistics numpy's ``median`` / ``quantile`` give."""
    from . import __version__, _core

    n = len(mesh.tets)
    if n == 0:
        raise InputError("the mesh has no tetrahedra", field="tets")
    info = dict(mesh.info or {})
    if info.get("resolved_options"):  # generate() made the mesh: the options with defaults filled
        opts = dict(info["resolved_options"])
    elif options is None:
        opts = None
    elif hasattr(options, "model_dump"):
        opts = options.model_dump(mode="json")
    else:
        opts = dict(options)
    threads = int((opts or {}).get("threads") or 0)

    t0 = time.perf_counter()
    ranks, p01_weight = _order_ranks(n)
    q_edges = np.linspace(0.0, 1.0, Q_BINS + 1)
    # measured on the nodes divided by a power of two near the mesh's extent (exact): q, the
    # angles and the counts are those of the nodes themselves, and no product of lengths in the
    # core (q takes eighth powers) over- or underflows at any length unit (docs/design.md §6)
    unit = _power_of_two_near(mesh.points)
    points = mesh.points if unit == 1.0 else mesh.points / unit
    labelled = "labels" in info  # label values as region ids: per region below (mesher.labels)
    region_ids = np.zeros(n, np.int8) if labelled else _int8_ids(mesh.region, "region")
    patch_ids = np.minimum(mesh.face_patch, 0).astype(np.int8) if labelled else _int8_ids(mesh.face_patch, "patch")
    try:
        m = _core.mesh_stats(points, mesh.tets, region_ids, mesh.faces, patch_ids,
                             q_edges.tolist(), DIHEDRAL_BINS, DIAMETER_BINS, ranks, threads)
    except _core.CoreInputError as exc:
        raise InputError(str(exc)) from None
    m = _in_units(m, unit)
    at = dict(zip(ranks, m["q_at_ranks"]))
    median = at[n // 2] if n % 2 else (at[n // 2 - 1] + at[n // 2]) / 2.0
    vi_lo = int(np.floor((n - 1) * P01))
    p01 = _lerp(at[vi_lo], at[min(vi_lo + 1, n - 1)], p01_weight)

    total = float(m["volume"])
    box_vol = _box_volume(mesh)
    frac = (lambda v: float(v / box_vol) if box_vol > 0 else None)

    pieces = region_pieces(mesh)
    dropped = info.get("pieces_dropped") or {}
    regions = {}
    for rid, name in sorted(mesh.region_names.items()):
        g = m["regions"].get(int(rid))
        if not g or labelled:
            continue
        rv = float(g["volume"])
        regions[name] = {"id": int(rid), "n_tets": int(g["n_tets"]), "volume": rv,
                         "volume_fraction": frac(rv), "mean_q": float(g["q_sum"] / g["n_tets"]),
                         "mean_diameter": float(g["diameter_sum"] / g["n_tets"]),
                         "pieces": _with_dropped(pieces[int(rid)], dropped, int(rid))}

    patches = {}
    for pid, name in sorted(mesh.patch_names.items()):
        g = m["patches"].get(int(pid), {"n_faces": 0, "area": 0.0})
        patches[name] = {"id": int(pid), "n_faces": int(g["n_faces"]), "area": float(g["area"])}
    if labelled:
        from .labels import label_stats
        ls = label_stats(mesh)
        for name, r in ls["regions"].items():
            r["pieces"] = pieces.get(r["label"])  # (None: vanished)
            r["volume_fraction"] = frac(r["volume"])
        regions, patches = ls["regions"], ls["patches"]

    a_edges = np.linspace(0.0, 180.0, DIHEDRAL_BINS + 1)
    preprocessing = dict((domain_info if domain_info is not None else info.get("input")) or {})
    for key in ("channel", "world"):  # what generate() did to the input: padding, placement
        if info.get(key):
            preprocessing[key] = info[key]
    q_mean = float(m["q_sum"] / n)
    d_mean = float(m["diameter_sum"] / n)

    return {
        "n_nodes": int(len(mesh.points)),
        "n_tets": int(n),
        "volume": total,
        "volume_fraction": frac(total),
        "box_volume": box_vol,
        "regions": regions,
        "quality": {"min": float(m["q_min"]), "mean": q_mean, "median": float(median),
                    "p01": float(p01),
                    "histogram": {"bin_edges": [float(e) for e in q_edges],
                                  "counts": [int(c) for c in m["q_counts"]]}},
        "dihedral_deg": {"min": float(m["dihedral_min"]), "max": float(m["dihedral_max"]),
                         "histogram": {"bin_edges": [float(e) for e in a_edges],
                                       "counts": [int(c) for c in m["dihedral_counts"]]}},
        "diameter": {"min": float(m["diameter_min"]), "mean": d_mean, "max": float(m["diameter_max"]),
                     "histogram": {"bin_edges": [float(e) for e in m["diameter_edges"]],
                                   "counts": [int(c) for c in m["diameter_counts"]]}},
        "patches": patches,
        "validity": {"inverted": int(m["inverted"]), "zero_volume": int(m["zero_volume"])},
        "table_iii": {"n_tet": int(n), "mean_q": q_mean, "mean_diameter": d_mean, "volume": total,
                      "volume_fraction": frac(total)},
        "preprocessing": _jsonable(preprocessing) if preprocessing else {},
        "core": _jsonable(info.get("core", {})),
        "timings_s": {**{str(k): float(v) for k, v in (mesh.timings_s or {}).items()},
                      "stats": time.perf_counter() - t0},
        "peak_memory_bytes": peak_memory_bytes(),
        "options": opts,
        "version": __version__,
    }


def _power_of_two_near(points: np.ndarray) -> float:
    """The power of two nearest the largest extent of the points (1 for none or a point)."""
    if not len(points):
        return 1.0
    ext = float(np.max(points.max(axis=0) - points.min(axis=0)))
    if not (ext > 0 and np.isfinite(ext)):
        return 1.0
    return float(2.0 ** round(np.log2(ext)))


def _in_units(m: dict, unit: float) -> dict:
    """The lengths, areas and volumes of ``_core.mesh_stats`` measured on points / unit, in the
    points' units (exact: unit is a power of two)."""
    if unit == 1.0:
        return m
    m = dict(m)
    vol, area = unit ** 3, unit ** 2
    m["volume"] = m["volume"] * vol
    for k in ("diameter_min", "diameter_max", "diameter_sum"):
        m[k] = m[k] * unit
    m["diameter_edges"] = [e * unit for e in m["diameter_edges"]]
    m["regions"] = {r: {**g, "volume": g["volume"] * vol, "diameter_sum": g["diameter_sum"] * unit}
                    for r, g in dict(m["regions"]).items()}
    m["patches"] = {p: {**g, "area": g["area"] * area} for p, g in dict(m["patches"]).items()}
    return m


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return str(x)


# --- any mesh file (bccmesh stats) ----------------------------------------------------------

def read_mesh(path: str | Path):
    """A ``mesher.Mesh`` from any file meshio reads. Regions and patches come from our own cell
    data (``region``/``patch``, with ``<name>_patches.vtu`` beside a .vtu) or from Gmsh physical
    groups with their names; otherwise one region and no patches."""
    import meshio

    from .api import Mesh

    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", source=path.name)
    # .msh is ambiguous to meshio (ANSYS or Gmsh), and meshio exits the process when every
    # guess fails: name the format where we know it.
    fmt = {".msh": "gmsh", ".msh22": "gmsh"}.get(path.suffix.lower())
    # meshio prints its readers' complaints and exits on failure: keep its output, make it
    # one line of an InputError.
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            m = meshio.read(str(path), file_format=fmt)
    except (Exception, SystemExit) as exc:
        said = " ".join(out.getvalue().split()) or " ".join(str(exc).split()) or type(exc).__name__
        raise InputError(f"cannot read the mesh: {said}", source=path.name) from None

    # Names: Gmsh field data is name -> [tag, dim]; ours in .vtu is name -> [id] per file.
    names = {2: {}, 3: {}}
    for k, v in (m.field_data or {}).items():
        v = np.ravel(v)
        if v.size >= 2 and int(v[1]) in names:
            names[int(v[1])][int(v[0])] = str(k)
        elif v.size == 1:
            names[3][int(v[0])] = str(k)
    tets, tet_tags, tris, tri_tags = [], [], [], []
    ours = False  # the tets' tags are our region ids (cell data "region"), not Gmsh tags
    for i, block in enumerate(m.cells):
        tag = None
        for key in ("region", "gmsh:physical") if block.type == "tetra" else ("patch", "gmsh:physical"):
            if key in m.cell_data:
                tag = np.asarray(m.cell_data[key][i])
                ours = ours or (block.type == "tetra" and key == "region")
                break
        if block.type == "tetra":
            if tag is None and m.cell_sets:  # Abaqus: an *ELSET per region, by name
                tag = _tags_from_sets(m.cell_sets, i, len(block.data), names[3])
            tets.append(block.data)
            tet_tags.append(tag if tag is not None else np.zeros(len(block.data), int))
        elif block.type == "triangle":
            tris.append(block.data)
            tri_tags.append(tag if tag is not None else np.zeros(len(block.data), int))
    if not tets:
        raise InputError("the file has no tetrahedra", source=path.name)
    tets = _joined(tets)
    tet_tags = _joined(tet_tags)
    side = _patches_file(path)
    if side is not None:  # our VTU and XDMF: the patch triangles in a second file, same points
        s = meshio.read(str(side))
        tris = [c.data for c in s.cells if c.type == "triangle"]
        tri_tags = [np.asarray(s.cell_data["patch"][i]) for i, c in enumerate(s.cells)
                    if c.type == "triangle"] if "patch" in s.cell_data else []
        names[2].update({int(np.ravel(v)[0]): str(k) for k, v in (s.field_data or {}).items()})
    faces = _joined(tris) if tris else np.zeros((0, 3), np.int32)
    face_tags = _joined(tri_tags) if tri_tags else np.zeros(0, np.int64)

    # Compact ids (int8 in Mesh) in tag order, names where the file has them; our own region
    # ids without names (a file of an older writer) get the default names of generate().
    from .api import DEFAULT_REGION_NAMES

    if ours:
        for rid, name in enumerate(DEFAULT_REGION_NAMES):
            names[3].setdefault(rid, name)

    def compact(tags, dim, default):
        uniq, ids = _compact_ids(tags)
        out = {}
        for i, t in enumerate(uniq):
            out[i] = names[dim].get(int(t)) or (default if len(uniq) == 1 else f"{default}{int(t)}")
        return ids, out

    region, region_names = compact(tet_tags, 3, "region")
    face_patch, patch_names = compact(face_tags, 2, "patch")
    return Mesh(points=m.points, tets=tets, region=region, faces=faces, face_patch=face_patch,
                face_region=np.zeros(len(faces), np.int8), patch_names=patch_names,
                region_names=region_names, timings_s={},
                info={"file": path.name, "input": _file_info(path, fmt or m_format(path))})


def _patches_file(path: Path) -> Path | None:
    """The file of the patch triangles that our writers put beside a .vtu (``<name>_patches.vtu``)
    or an .xdmf (``<name>_facets.xdmf``), where it exists."""
    from .io.writers.xdmf import facets_path

    suffix = path.suffix.lower()
    side = (path.with_name(path.stem + "_patches.vtu") if suffix == ".vtu" else
            facets_path(path) if suffix in (".xdmf", ".xmf") else None)
    return side if side is not None and side.is_file() else None


def m_format(path: Path) -> str:
    return path.suffix.lower().lstrip(".")


def _file_info(path: Path, fmt: str) -> dict:
    """What the statistics say about a mesh file: its name and format; for Gmsh the version
    and encoding from its header (``msh22`` is a ``.msh`` like 4.1, and meshio reads both)."""
    info = {"source": path.name, "format": fmt}
    if fmt == "gmsh":
        with open(path, "rb") as f:
            head = f.read(64).split(b"\n")
        if len(head) > 1 and head[0].strip() == b"$MeshFormat":
            version, kind = (head[1].split() + [b"", b""])[:2]
            info["format"] = {b"2.2": "msh22", b"4.1": "msh"}.get(version, f"gmsh {version.decode()}")
            info["encoding"] = "binary" if kind == b"1" else "ascii"
    return info


def _tags_from_sets(cell_sets: dict, block: int, n: int, names: dict):
    """Tags of a block's cells from named cell sets (set k -> tag k, its name in ``names``),
    or None when the sets do not cover every cell."""
    tag = np.full(n, -1, np.int64)
    for k, (name, per_block) in enumerate(cell_sets.items()):
        idx = np.asarray(per_block[block] if block < len(per_block) else [], dtype=np.int64)
        if idx.size:
            tag[idx] = k
            names[k] = str(name)
    return tag if n and tag.min() >= 0 else None


def _joined(blocks: list) -> np.ndarray:
    """The blocks as one array, without a copy when there is one block."""
    return np.asarray(blocks[0]) if len(blocks) == 1 else np.concatenate(blocks)


def _compact_ids(tags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct tags (ascending) and each entry's index among them as int8; by a look-up
    table when the tags span a small range (the usual case: no sort of the whole array)."""
    tags = np.asarray(tags)
    if tags.size and np.issubdtype(tags.dtype, np.integer):
        lo, hi = int(tags.min()), int(tags.max())
        if hi - lo < (1 << 20):
            present = np.bincount((tags - lo).astype(np.intp, copy=False), minlength=hi - lo + 1) > 0
            uniq = np.flatnonzero(present) + lo
            table = np.zeros(hi - lo + 1, np.int8)
            table[uniq - lo] = np.arange(len(uniq))
            return uniq, table[tags - lo]
    uniq = np.unique(tags)
    return uniq, np.searchsorted(uniq, tags).astype(np.int8)


def plot_histograms(stats: dict, path: str | Path) -> None:
    """PNG of the histograms of q and D (paper Fig. 12-13)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .atomic import atomic_path

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, label in ((axes[0], "quality", "quality q"), (axes[1], "diameter", "diameter D")):
        h = stats[key]["histogram"]
        edges = np.asarray(h["bin_edges"])
        counts = np.asarray(h["counts"], float)
        share = counts / max(counts.sum(), 1)
        ax.bar(edges[:-1], share, width=np.diff(edges), align="edge", edgecolor="black", linewidth=0.5)
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of tetrahedra")
    axes[0].set_title(f"mean q = {stats['quality']['mean']:.3f}")
    axes[1].set_title(f"mean D = {stats['diameter']['mean']:.4g}")
    fig.suptitle(f"{stats['n_tets']} tetrahedra")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
