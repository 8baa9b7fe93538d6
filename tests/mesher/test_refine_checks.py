"""Mesh checks shared by the lattice, refinement and roughness tests (no tests in here).

Everything is computed from the arrays alone: numpy for the combinatorics, a k-d tree for the
geometric search of hanging nodes, exact convex clipping for volumes inside the box."""
from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial import QhullError

# q of a regular BCC tet and of its green children (paper Tables I and II, docs/design.md §2).
Q_BCC = 0.9
Q_GREEN = (0.4738, 0.4912, 0.3235, 0.5084, 0.5132)
Q_TEMPLATE = (Q_BCC,) + Q_GREEN

EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])  # outward for a positive tet


def corners(points, tets):
    return [points[tets[:, i]] for i in range(4)]


def volumes(points, tets):
    a, b, c, d = corners(points, tets)
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0


def quality(points, tets):
    """q = 9 (r/R)^2 vectorised (same formula as core/quality.hpp)."""
    a, b, c, d = corners(points, tets)
    vol = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0
    tri = lambda x, y, z: 0.5 * np.linalg.norm(np.cross(y - x, z - x), axis=1)
    area = tri(b, c, d) + tri(a, c, d) + tri(a, b, d) + tri(a, b, c)
    r_in = 3.0 * vol / area
    n = lambda x: np.linalg.norm(x, axis=1)
    p1, p2, p3 = n(b - a) * n(d - c), n(c - a) * n(d - b), n(d - a) * n(c - b)
    s = (p1 + p2 + p3) * (p1 + p2 - p3) * (p1 - p2 + p3) * (-p1 + p2 + p3)
    R = np.sqrt(np.maximum(s, 0)) / (24.0 * vol)
    return np.where(vol > 0, 9.0 * (r_in / R) ** 2, 0.0)


def diameters(points, tets):
    a, b, c, d = corners(points, tets)
    pairs = [(a, b), (a, c), (a, d), (b, c), (b, d), (c, d)]
    return np.max([np.linalg.norm(x - y, axis=1) for x, y in pairs], axis=0)


def _keys(ids, n):
    s = np.sort(ids, axis=1).astype(np.int64)
    k = s[:, 0]
    for j in range(1, s.shape[1]):
        k = k * n + s[:, j]
    return k


def boundary_faces(tets, n_points):
    """Faces used once, oriented outward; raises AssertionError when a face is used > 2 times."""
    f = np.concatenate([tets[:, fc] for fc in FACES])
    k = _keys(f, n_points)
    uniq, inv, cnt = np.unique(k, return_inverse=True, return_counts=True)
    assert cnt.max() <= 2, f"{int((cnt > 2).sum())} faces shared by more than two tets"
    return f[cnt[inv] == 1]


def check_conforming(points, tets, tol_rel=1e-9):
    """Valid conforming tet mesh: positive volumes, interior faces shared by exactly two tets, a
    closed boundary, no overlaps (volume = volume enclosed by the boundary), no hanging nodes."""
    n = len(points)
    vol = volumes(points, tets)
    scale = np.cbrt(np.median(np.abs(vol)))
    assert vol.min() > 1e-6 * scale**3, f"inverted or zero-volume tet: min volume {vol.min()}"
    bf = boundary_faces(tets, n)
    # Closed boundary: every boundary edge is used by exactly two boundary faces, in opposite
    # directions (an oriented closed surface).
    e = np.concatenate([bf[:, [0, 1]], bf[:, [1, 2]], bf[:, [2, 0]]])
    fwd = e[:, 0].astype(np.int64) * n + e[:, 1]
    bwd = e[:, 1].astype(np.int64) * n + e[:, 0]
    assert len(np.unique(fwd)) == len(fwd), "a boundary edge is used twice in the same direction"
    assert np.array_equal(np.sort(fwd), np.sort(bwd)), "the boundary surface is not closed"
    # No overlaps and no cracks: divergence theorem over the boundary.
    a, b, c = points[bf[:, 0]], points[bf[:, 1]], points[bf[:, 2]]
    enclosed = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    assert abs(enclosed - vol.sum()) <= 1e-9 * vol.sum(), (enclosed, vol.sum())
    # No hanging nodes: no node at 1/4, 1/2, 3/4 of an edge or at a dyadic point inside a face.
    tree = cKDTree(points)
    tol = tol_rel * scale
    edges = np.unique(np.sort(np.concatenate([tets[:, e] for e in EDGES]), axis=1), axis=0)
    p, q = points[edges[:, 0]], points[edges[:, 1]]
    for t in (0.25, 0.5, 0.75):
        d, _ = tree.query(p + t * (q - p), distance_upper_bound=tol)
        assert np.all(np.isinf(d)), f"hanging node on an edge (at {t})"
    faces = np.unique(np.sort(np.concatenate([tets[:, fc] for fc in FACES]), axis=1), axis=0)
    fa, fb, fc = (points[faces[:, i]] for i in range(3))
    for w in ((2, 1, 1), (1, 2, 1), (1, 1, 2)):
        x = (w[0] * fa + w[1] * fb + w[2] * fc) / 4.0
        d, _ = tree.query(x, distance_upper_bound=tol)
        assert np.all(np.isinf(d)), "hanging node inside a face"


def edge_level_spread(tets, levels, n_points):
    """Max over edges of (max - min) level of the tets sharing the edge."""
    e = np.sort(np.concatenate([tets[:, ed] for ed in EDGES]), axis=1).astype(np.int64)
    k = e[:, 0] * n_points + e[:, 1]
    lv = np.tile(levels.astype(np.int64), 6)
    order = np.argsort(k, kind="stable")
    k, lv = k[order], lv[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    return int((np.maximum.reduceat(lv, starts) - np.minimum.reduceat(lv, starts)).max())


def edge_diameter_ratio(points, tets):
    n = len(points)
    D = diameters(points, tets)
    e = np.sort(np.concatenate([tets[:, ed] for ed in EDGES]), axis=1).astype(np.int64)
    k = e[:, 0] * n + e[:, 1]
    dv = np.tile(D, 6)
    order = np.argsort(k, kind="stable")
    k, dv = k[order], dv[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    return float((np.maximum.reduceat(dv, starts) / np.minimum.reduceat(dv, starts)).max())


def _box_corners(lo, hi):
    return np.array(list(itertools.product(*zip(lo, hi))), dtype=float)


def volume_in_box(points, tets, lo, hi):
    """Exact volume of the union of the tets clipped to the box (tets must not overlap)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    points = points - lo  # relative coordinates: the clipping is exact to rounding near 0
    lo, hi = lo - lo, hi - lo
    P = corners(points, tets)
    mn = np.minimum.reduce(P)
    mx = np.maximum.reduce(P)
    eps = 1e-12 * np.max(hi - lo)
    inside = np.all(mn >= lo - eps, axis=1) & np.all(mx <= hi + eps, axis=1)
    total = volumes(points, tets[inside]).sum()
    straddle = ~inside & np.all(mx > lo, axis=1) & np.all(mn < hi, axis=1)
    bc = _box_corners(lo, hi)
    box_edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
    for t in np.flatnonzero(straddle):
        v = points[tets[t]]
        cand = [x for x in v if np.all(x >= lo - eps) and np.all(x <= hi + eps)]
        # Box corners inside the tet (barycentric coordinates >= 0).
        M = np.column_stack([v[1] - v[0], v[2] - v[0], v[3] - v[0]])
        lam = np.linalg.solve(M, (bc - v[0]).T).T
        inside_t = np.all(lam >= -1e-12, axis=1) & (lam.sum(axis=1) <= 1 + 1e-12)
        cand += list(bc[inside_t])
        # Tet edges against the box planes.
        for i, j in EDGES:
            p, q = v[i], v[j]
            for ax in range(3):
                for val in (lo[ax], hi[ax]):
                    den = q[ax] - p[ax]
                    if den == 0:
                        continue
                    s = (val - p[ax]) / den
                    if 0 <= s <= 1:
                        x = p + s * (q - p)
                        if np.all(x >= lo - eps) and np.all(x <= hi + eps):
                            cand.append(x)
        # Box edges against the tet's face planes.
        for fc in FACES:
            a, b, c = v[fc]
            nrm = np.cross(b - a, c - a)
            for i, j in box_edges:
                p, q = bc[i], bc[j]
                den = np.dot(nrm, q - p)
                if den == 0:
                    continue
                s = np.dot(nrm, a - p) / den
                if 0 <= s <= 1:
                    x = p + s * (q - p)
                    l = np.linalg.solve(M, x - v[0])
                    if np.all(l >= -1e-12) and l.sum() <= 1 + 1e-12:
                        cand.append(x)
        if len(cand) < 4:
            continue
        try:
            total += ConvexHull(np.array(cand)).volume
        except QhullError:  # a flat intersection
            pass
    return total
