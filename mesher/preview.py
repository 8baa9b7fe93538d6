"""A bounded extract of a mesh for a 3-D preview in a browser: the boundary triangles, decimated
by vertex clustering until they fit their budget, and the tets cut by a few clip planes across
the longest axis of the box, with their quality q. The extract has at most ``budget_bytes``
whatever the mesh (a 200 MB mesh is never shipped to a browser to be looked at).

File layout (little-endian), read by service/web/static/viewer.js:

    b"BCCPREV1"  uint32 header length  header (JSON, UTF-8, space-padded to 4 bytes)  arrays

The header names each array: ``{"arrays": {name: {"dtype", "shape", "offset"}}}`` with offsets
from the start of the array section (each aligned to 4 bytes), plus the box, the patch and
region names, the totals of the whole mesh and the clip planes (``clip.planes``: position, first
tet and tet count in ``clip_tets``).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

MAGIC = b"BCCPREV1"
#: Largest extract (bytes) by default: the browser downloads it in a second on a campus network.
DEFAULT_BUDGET_BYTES = 5_000_000
#: Number of clip planes at most (the viewer's slider steps through them).
MAX_PLANES = 9
#: Fewest clip planes kept before the planes' tets are cropped to a window instead.
MIN_PLANES = 3
#: Share of the budget spent on the boundary triangles; the rest goes to the clipped tets.
SURFACE_SHARE = 0.5
#: Bytes per boundary triangle (3 uint32 + patch + region) and per clustered vertex (3 float32),
#: with about one vertex per two triangles on a closed surface.
_TRI_BYTES = 12 + 1 + 1 + 12 / 2
#: Bytes per clipped tet (4 uint32 + q as uint8) and per vertex of it (about one per tet).
_TET_BYTES = 16 + 1 + 12


def _compact(points: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points the cells use, and the cells re-indexed to them."""
    used, inverse = np.unique(cells.ravel(), return_inverse=True)
    return points[used], inverse.reshape(cells.shape).astype(np.uint32)


def decimate_surface(points: np.ndarray, faces: np.ndarray, keep: np.ndarray, max_tris: int,
                     lo: np.ndarray, extent: float):
    """Vertex clustering: the vertices in each cell of a cubic grid merge into their mean; the
    triangles that collapse are dropped. The grid is refined or coarsened until at most
    ``max_tris`` triangles remain. ``keep``: per-face attributes carried along (K by c).
    Returns points, triangles, attributes and the cell size (0: not decimated)."""
    if len(faces) <= max_tris:
        pts, tris = _compact(points, faces)
        return pts, tris, keep, 0.0
    used, inverse = np.unique(faces.ravel(), return_inverse=True)
    p = points[used]
    tri0 = inverse.reshape(-1, 3)
    # a surface's triangle count goes with the square of the grid resolution
    res = max(2, int(math.sqrt(max_tris) * 0.8))
    for _ in range(12):
        cell = np.floor((p - lo) / (extent / res)).astype(np.int64)
        cell = np.clip(cell, 0, res)
        key = (cell[:, 0] * (res + 1) + cell[:, 1]) * (res + 1) + cell[:, 2]
        uk, cid = np.unique(key, return_inverse=True)
        t = cid[tri0]
        ok = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
        t, attrs = t[ok], keep[ok]
        # the same triangle twice (both sides of a thin wall) is drawn once
        srt = np.sort(t, axis=1).astype(np.int64)
        if len(uk) < 1 << 21:  # one int64 key per triangle: far faster than unique rows
            _, first = np.unique((srt[:, 0] << 42) | (srt[:, 1] << 21) | srt[:, 2],
                                 return_index=True)
        else:
            _, first = np.unique(srt, axis=0, return_index=True)
        first.sort()
        t, attrs = t[first], attrs[first]
        if len(t) <= max_tris:
            sums = np.zeros((len(uk), 3))
            np.add.at(sums, cid, p)
            cnt = np.bincount(cid, minlength=len(uk))[:, None]
            pts, tris = _compact(sums / np.maximum(cnt, 1), t)
            return pts, tris, attrs, extent / res
        res = max(2, int(res * math.sqrt(max_tris / len(t)) * 0.95))
    raise RuntimeError("surface decimation did not converge")  # pragma: no cover


def _clip_planes(points: np.ndarray, tets: np.ndarray, axis: int, lo: np.ndarray,
                 hi: np.ndarray, max_tets: int):
    """The tets cut by up to MAX_PLANES planes across ``axis``; when even MIN_PLANES planes
    hold more than ``max_tets`` tets, each plane keeps only the tets in a centred window of it
    (the window's side shrinks with the square root of the excess)."""
    coord = points[:, axis].astype(np.float32)
    c = coord[tets]
    tmin, tmax = c.min(axis=1), c.max(axis=1)
    del c

    def positions(k):
        return [float(lo[axis] + (hi[axis] - lo[axis]) * (i + 0.5) / k) for i in range(k)]

    def cut(k):
        return [np.flatnonzero((tmin <= x) & (tmax >= x)) for x in positions(k)]

    k = MAX_PLANES
    sel = cut(k)
    while k > MIN_PLANES and sum(len(s) for s in sel) > max_tets:
        k -= 2
        sel = cut(k)
    total = sum(len(s) for s in sel)
    window = 1.0
    if total > max_tets:
        window = math.sqrt(max_tets / total) * 0.98
        others = [a for a in range(3) if a != axis]
        mid = (lo[others] + hi[others]) / 2
        half = (hi[others] - lo[others]) * window / 2
        kept = []
        for s in sel:
            cs = points[tets[s]].mean(axis=1)[:, others]
            kept.append(s[np.all(np.abs(cs - mid) <= half, axis=1)])
        sel = kept
        # the window is a square fraction of the plane, the tets are not evenly spread in it
        while sum(len(s) for s in sel) > max_tets:
            sel = [s[: max(0, len(s) * 9 // 10)] for s in sel]
    return positions(k), sel, window


def extract(mesh, budget_bytes: int = DEFAULT_BUDGET_BYTES) -> bytes:
    """The preview extract of ``mesh`` (a mesher.Mesh) as bytes of at most ``budget_bytes``."""
    from . import _core

    points = np.asarray(mesh.points, dtype=np.float64)
    lo, hi = points.min(axis=0), points.max(axis=0)
    extent = float(max(hi - lo)) or 1.0
    axis = int(np.argmax(hi - lo))
    reserve = 64 * 1024  # header (names, plane list) and alignment
    room = max(0, budget_bytes - reserve)

    max_tris = int(room * SURFACE_SHARE / _TRI_BYTES)
    attrs = np.stack([mesh.face_patch.astype(np.int16), mesh.face_region.astype(np.int16)], 1)
    s_pts, s_tris, s_attr, cell = decimate_surface(points, mesh.faces, attrs, max_tris, lo, extent)

    tet_room = room - (len(s_pts) * 12 + len(s_tris) * 14)
    max_tets = max(0, int(tet_room / _TET_BYTES))
    planes, sel, window = _clip_planes(points, mesh.tets, axis, lo, hi, max_tets)
    idx = np.concatenate(sel) if sel else np.zeros(0, np.int64)
    cells = np.ascontiguousarray(mesh.tets[idx])
    q = _core.tet_qualities(points, cells, 0) if len(cells) else np.zeros(0)
    t_pts, t_cells = _compact(points, cells) if len(cells) else (np.zeros((0, 3)), cells)

    arrays = {
        "surface_points": s_pts.astype("<f4"),
        "surface_triangles": s_tris.astype("<u4"),
        "surface_patch": s_attr[:, 0].astype("u1"),
        "surface_region": s_attr[:, 1].astype("u1"),
        "clip_points": t_pts.astype("<f4"),
        "clip_tets": t_cells.astype("<u4"),
        "clip_q": np.clip(np.round(np.asarray(q) * 255), 0, 255).astype("u1"),
    }
    first = np.cumsum([0] + [len(s) for s in sel])
    header = {
        "version": 1,
        "box": {"min": lo.tolist(), "max": hi.tolist()},
        "n_tets": int(len(mesh.tets)), "n_faces": int(len(mesh.faces)),
        "patch_names": {str(k): v for k, v in mesh.patch_names.items()},
        "region_names": {str(k): v for k, v in mesh.region_names.items()},
        "surface": {"decimated": cell > 0, "cell": cell},
        "clip": {"axis": "xyz"[axis], "window": window, "q_scale": 255,
                 "planes": [{"position": x, "first": int(first[i]), "count": int(len(sel[i]))}
                            for i, x in enumerate(planes)]},
        "arrays": {},
    }
    off = 0
    blobs = []
    for name, a in arrays.items():
        b = a.tobytes()
        header["arrays"][name] = {"dtype": a.dtype.str.lstrip("<|"), "shape": list(a.shape),
                                  "offset": off}
        pad = (-len(b)) % 4
        blobs.append(b + b"\0" * pad)
        off += len(b) + pad
    hj = json.dumps(header, separators=(",", ":")).encode()
    hj += b" " * ((-len(hj)) % 4)
    out = MAGIC + np.uint32(len(hj)).astype("<u4").tobytes() + hj + b"".join(blobs)
    if len(out) > budget_bytes:  # the per-element estimates above were too optimistic
        raise RuntimeError(f"preview extract of {len(out)} bytes over its budget {budget_bytes}")
    return out


def read(data: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    """The header and the arrays of an extract (what the viewer reads, for tests and tools)."""
    if data[:8] != MAGIC:
        raise ValueError("not a bccmesh preview extract")
    n = int(np.frombuffer(data[8:12], "<u4")[0])
    header = json.loads(data[12:12 + n])
    base = 12 + n
    arrays = {}
    for name, a in header["arrays"].items():
        dt = np.dtype(a["dtype"]).newbyteorder("<")
        count = int(np.prod(a["shape"])) if a["shape"] else 0
        arr = np.frombuffer(data, dt, count, base + a["offset"]) if count else np.zeros(0, dt)
        arrays[name] = arr.reshape(a["shape"])
    return header, arrays


class PreviewOutput:
    """The extract as an output of ``mesher.pipeline.mesh_file`` (written beside the mesh files,
    through a temporary name)."""

    def __init__(self, path, budget_bytes: int = DEFAULT_BUDGET_BYTES):
        self.path, self.budget_bytes = Path(path), budget_bytes

    def write(self, mesh, progress=None) -> list[Path]:
        from .atomic import atomic_path

        data = extract(mesh, self.budget_bytes)
        with atomic_path(self.path) as tmp:
            tmp.write_bytes(data)
        return [self.path]
