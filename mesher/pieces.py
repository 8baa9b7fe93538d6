"""Face-connected pieces of a mesh's regions: two tets of a region are in one piece when a chain
of tets of that region, each sharing a face with the next, joins them (pieces that touch only at
a node or along an edge are apart: a solver sees separate bodies there). The statistics report
them per region; ``keep_largest`` keeps the largest piece of each region of the mesh, and
``drop_small_pieces`` removes the pieces below ``min_piece_volume`` (default: h_min cubed)."""
from __future__ import annotations

import numpy as np

#: the faces of a positively oriented tet, outward, opposite vertex 0, 1, 2, 3
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])

#: the default ``min_piece_volume`` in units of h_min cubed: about a dozen of the finest tets
#: (a BCC tet of diameter h_min holds h_min^3 / 12), below which a piece is lattice debris
#: (a thin join cut by the conformity) rather than a resolved part of the input
MIN_PIECE_H_MIN_CUBES = 1.0


def default_min_piece_volume(h_min: float) -> float:
    return MIN_PIECE_H_MIN_CUBES * float(h_min) ** 3


def _sorted_face_order(faces: np.ndarray, n_points: int, stable: bool = True) -> np.ndarray:
    s = np.sort(faces, axis=1).astype(np.int64)
    if n_points < (1 << 21):  # three ids in one 64-bit key
        return np.argsort((s[:, 0] << 42) | (s[:, 1] << 21) | s[:, 2],
                          kind="stable" if stable else None), s
    return np.lexsort((s[:, 2], s[:, 1], s[:, 0])), s


def _face_keys(faces: np.ndarray) -> np.ndarray:
    """One key per triangle, the same for any order of its nodes."""
    s = np.ascontiguousarray(np.sort(np.asarray(faces, np.int64).reshape(-1, 3), axis=1))
    if not s.size or s.max() < (1 << 21):  # three ids in one 64-bit key
        return (s[:, 0] << 42) | (s[:, 1] << 21) | s[:, 2]
    return s.view([("a", np.int64), ("b", np.int64), ("c", np.int64)]).ravel()


def piece_labels(tets: np.ndarray, region: np.ndarray, n_points: int,
                 faces: np.ndarray | None = None) -> np.ndarray:
    """A piece label per tet (labels are shared by no two regions). With ``faces``, the mesh's
    boundary triangles (box and interface): the tets around a node on none of them are all of
    one region and one piece (its star is a ball), so only the faces whose three nodes are on
    the boundary are paired; without, every face of every tet is."""
    from scipy.sparse import coo_matrix, csr_matrix
    from scipy.sparse.csgraph import connected_components

    tets = np.asarray(tets)
    m = len(tets)
    first = None
    if faces is None:
        f = tets[:, TET_FACES].reshape(-1, 3)
        owner = np.repeat(np.arange(m), 4)
    else:
        on_boundary = np.zeros(n_points, bool)
        on_boundary[np.asarray(faces).ravel()] = True
        inner = ~on_boundary[tets]
        # tet -- inner node links as one CSR graph over tets and nodes, built in place
        counts = inner.sum(axis=1)
        indptr = np.zeros(m + n_points + 1, np.int64)
        np.cumsum(counts, out=indptr[1:m + 1])
        indptr[m + 1:] = indptr[m]
        indices = (tets[inner] + m).astype(np.int32)
        graph = csr_matrix((np.ones(len(indices), np.int8), indices, indptr),
                           shape=(m + n_points, m + n_points))
        first = connected_components(graph, directed=False)[1][:m]
        del graph, indices, indptr
        cand = np.flatnonzero(counts <= 1)  # tets with a face all on the boundary
        f = tets[cand][:, TET_FACES].reshape(-1, 3)
        owner = np.repeat(cand, 4)
        on = on_boundary[f].all(axis=1)
        f, owner = f[on], owner[on]
    # the two copies of a face are adjacent in any sorted order: the faster unstable sort
    order, s = _sorted_face_order(f, n_points, stable=False)
    fs = s[order]
    same = np.nonzero(np.all(fs[1:] == fs[:-1], axis=1))[0]
    a, b = owner[order[same]], owner[order[same + 1]]
    keep = region[a] == region[b]
    a, b = a[keep], b[keep]
    if first is None:
        graph = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(m, m))
        return connected_components(graph, directed=False)[1]
    # the face pairs join the components found through the inner nodes
    k = int(first.max()) + 1
    graph = coo_matrix((np.ones(len(a), np.int8), (first[a], first[b])), shape=(k, k))
    return connected_components(graph, directed=False)[1][first]


def tet_volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    p = points
    return np.einsum("ij,ij->i", np.cross(p[tets[:, 1]] - p[tets[:, 0]], p[tets[:, 2]] - p[tets[:, 0]]),
                     p[tets[:, 3]] - p[tets[:, 0]]) / 6.0


def region_pieces(mesh) -> dict[int, dict]:
    """{region id: {"count", "smallest_tets", "smallest_volume"}} of a ``mesher.Mesh``."""
    if len(mesh.tets) == 0:
        return {}
    label = piece_labels(mesh.tets, mesh.region, len(mesh.points), mesh.faces)
    vol = tet_volumes(mesh.points, mesh.tets)
    out = {}
    for r in np.unique(mesh.region):
        sel = mesh.region == r
        n = np.bincount(label[sel])
        v = np.bincount(label[sel], weights=vol[sel])
        present = n > 0
        n, v = n[present], v[present]
        k = int(np.argmin(n))
        out[int(r)] = {"count": int(len(n)), "smallest_tets": int(n[k]),
                       "smallest_volume": float(v[k])}
    return out


def _largest_only(label: np.ndarray, volumes, sel: np.ndarray) -> tuple[np.ndarray, int]:
    """The tets of `sel` outside its largest piece (by volume), and how many pieces that is."""
    lab = label[sel]
    v = np.bincount(lab, weights=volumes(np.flatnonzero(sel)))
    present = np.bincount(lab) > 0
    largest = int(np.argmax(np.where(present, v, -np.inf)))
    out = np.zeros(len(label), bool)
    out[np.nonzero(sel)[0][lab != largest]] = True
    return out, int(present.sum()) - 1


def boundary_faces(points, tets, region, box):
    """The core's boundary triangles of a mesh (core/conform, extract_faces): faces of one tet,
    with the patch of the box plane all three nodes lie on, else the interface; faces between
    the two regions once, from region 0; outward for their region. Returns faces, face_patch,
    face_region."""
    allf = tets[:, TET_FACES].reshape(-1, 3)
    order, s = _sorted_face_order(allf, len(points))
    fs = s[order]
    start = np.ones(len(fs), bool)
    start[1:] = np.any(fs[1:] != fs[:-1], axis=1)
    count = np.diff(np.append(np.nonzero(start)[0], len(fs)))
    first = order[start]
    once = first[count == 1]
    two_a, two_b = first[count == 2], order[np.nonzero(start)[0][count == 2] + 1]
    ra, rb = region[two_a // 4], region[two_b // 4]
    diff = ra != rb
    from0 = np.where(ra[diff] == 0, two_a[diff], two_b[diff])
    pick = np.concatenate([once, from0])
    faces = allf[pick]
    patch = np.zeros(len(pick), np.int8)
    lo, hi = (np.asarray(c, float) for c in box)
    on_box = np.concatenate([np.ones(len(once), bool), np.zeros(len(from0), bool)])
    for k, (ax, c) in enumerate([(0, lo[0]), (0, hi[0]), (1, lo[1]), (1, hi[1]), (2, lo[2]), (2, hi[2])]):
        hit = on_box & (patch == 0) & np.all(points[faces][:, :, ax] == c, axis=1)
        patch[hit] = k + 1
    return (np.ascontiguousarray(faces, dtype=np.int32), patch,
            np.ascontiguousarray(region[pick // 4], dtype=np.int8))


def keep_largest_pieces(mesh) -> dict:
    """One piece per region, in place: with one region, its other pieces are removed (and the
    nodes only they used); with two (material both), the object's other pieces join the
    complement, then the complement's other pieces (cavities) join the object, so that the box
    stays filled. Returns {region id: pieces removed or joined to the other region}."""
    out = _reassign(mesh, _largest_only)
    return {r: d["count"] for r, d in out.items()}


def drop_small_pieces(mesh, min_volume: float) -> dict:
    """The pieces of each region smaller than ``min_volume``, in place, as ``keep_largest_pieces``
    removes or joins them; a region's largest piece (the one with the most tets) stays
    whatever its volume. Returns
    {region id: {"count", "tets", "volume"}} of the pieces dropped (volume: the sum)."""
    if not min_volume > 0:
        return {int(r): {"count": 0, "tets": 0, "volume": 0.0} for r in np.unique(mesh.region)}
    return _reassign(mesh, lambda label, volumes, sel: _smaller_than(label, volumes, sel,
                                                                     min_volume))


def _smaller_than(label, volumes, sel, min_volume):
    """The tets of `sel` in its pieces below `min_volume` (never the piece with the most tets,
    its largest), and their count. Only the other pieces' tets are measured: a few."""
    idx = np.flatnonzero(sel)
    lab = label[idx]
    n = np.bincount(lab)
    biggest = int(np.argmax(n))
    rest = lab != biggest
    v = np.bincount(lab[rest], weights=volumes(idx[rest]), minlength=len(n))
    small = (n > 0) & (v < min_volume)
    small[biggest] = False
    out = np.zeros(len(label), bool)
    out[idx[small[lab]]] = True
    return out, int(small.sum())


def _reassign(mesh, pick) -> dict:
    """Removes (one region) or moves to the other region (two) the tets `pick(label, volume,
    selection)` chooses among each region's pieces, region by region (the labels found again
    after each region's move); returns {region id: {"count", "tets", "volume"}}."""
    pts, tets = mesh.points, mesh.tets
    region = mesh.region.copy()

    def volumes(idx):
        return tet_volumes(pts, tets[idx])

    regions = [int(r) for r in np.unique(region)]
    changed = {}
    keep = np.ones(len(tets), bool)
    for r in regions:
        sel = region == r
        if len(regions) == 1:
            sel = np.ones(len(tets), bool)
        # (the faces before any move: the boundary nodes after one are among theirs, and a
        # node wrongly taken for a boundary one only costs its faces' pairing)
        move, n = pick(piece_labels(tets, region, len(pts), mesh.faces), volumes, sel)
        changed[r] = {"count": n, "tets": int(move.sum()),
                      "volume": float(volumes(np.flatnonzero(move)).sum())}
        if len(regions) == 1:
            keep = ~move
        else:
            region[move] = regions[1] if r == regions[0] else regions[0]
    if not any(d["count"] for d in changed.values()):
        return changed
    # the pieces that go or change region are few tets: the boundary triangles are updated at
    # them, instead of being found again over the whole mesh
    if len(regions) == 1:
        _remove_faces_of(mesh, tets[~keep])
    else:
        _faces_after_move(mesh, np.flatnonzero(region != mesh.region), region)
    tets, region = tets[keep], region[keep]
    used = np.zeros(len(pts), bool)
    used[tets.ravel()] = True
    remap = (np.cumsum(used) - 1).astype(np.int32)
    mesh.points = np.ascontiguousarray(pts[used])
    mesh.tets = np.ascontiguousarray(remap[tets])
    mesh.region = np.ascontiguousarray(region)
    mesh.faces = np.ascontiguousarray(remap[mesh.faces])
    return changed


def _remove_faces_of(mesh, gone: np.ndarray) -> None:
    """The boundary triangles once the pieces `gone` (tets) are removed from a one-region mesh:
    a piece's faces are all boundary triangles (a face shared with another tet of the region
    would join it to a piece), and no other tet gains one."""
    drop = np.isin(_face_keys(mesh.faces), _face_keys(gone[:, TET_FACES].reshape(-1, 3)))
    mesh.faces = np.ascontiguousarray(mesh.faces[~drop])
    mesh.face_patch = np.ascontiguousarray(mesh.face_patch[~drop])
    mesh.face_region = np.ascontiguousarray(mesh.face_region[~drop])


def _faces_after_move(mesh, moved: np.ndarray, region: np.ndarray) -> None:
    """The boundary triangles once the tets `moved` changed region (to `region`, per tet): only
    faces of moved tets can change; they are found again among the tets that share a node with
    one (which hold both tets of every such face), the others kept."""
    tets = mesh.tets
    mk = _face_keys(tets[moved][:, TET_FACES].reshape(-1, 3))
    near = np.zeros(len(mesh.points), bool)
    near[tets[moved].ravel()] = True
    sub = np.flatnonzero(near[tets].any(axis=1))
    box = (mesh.info or {}).get("box")
    box = (box["min"], box["max"]) if box else (mesh.points.min(axis=0), mesh.points.max(axis=0))
    f, p, r = boundary_faces(mesh.points, tets[sub], region[sub], box)
    new = np.isin(_face_keys(f), mk)
    old = ~np.isin(_face_keys(mesh.faces), mk)
    mesh.faces = np.ascontiguousarray(np.concatenate([mesh.faces[old], f[new]]), dtype=np.int32)
    mesh.face_patch = np.ascontiguousarray(np.concatenate([mesh.face_patch[old], p[new]]))
    mesh.face_region = np.ascontiguousarray(np.concatenate([mesh.face_region[old], r[new]]))
