"""Shared checks of final meshes (the result dict of ``_core.generate``): validity, volume,
quality, dihedral angles, boundary areas; plus a hand-made BCC template for conformity tests.

Validity as the issues define it: no inverted or zero-volume tets, every interior face shared by
exactly two tets, the boundary of every region closed (every boundary edge in exactly two of its
boundary triangles), every boundary node on the object surface or on the box to bisection
tolerance, boundary triangles outward for their region, no unused (or hanging) nodes.
"""
from __future__ import annotations

import numpy as np

FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])  # outward for positive tets
PATCH_NAMES = {0: "interface", 1: "xmin", 2: "xmax", 3: "ymin", 4: "ymax", 5: "zmin", 6: "zmax"}


def tet_volumes(points, tets):
    p = points[tets]
    return np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0]) / 6.0


def tet_quality(points, tets):
    """q = 9 (r/R)^2 per tet (paper Eq. 1), 0 for inverted ones."""
    p = points[tets]
    a, b, c, d = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
    vol = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0

    def tri(x, y, z):
        return 0.5 * np.linalg.norm(np.cross(y - x, z - x), axis=1)

    area = tri(b, c, d) + tri(a, c, d) + tri(a, b, d) + tri(a, b, c)
    n = np.linalg.norm
    p1 = n(b - a, axis=1) * n(d - c, axis=1)
    p2 = n(c - a, axis=1) * n(d - b, axis=1)
    p3 = n(d - a, axis=1) * n(c - b, axis=1)
    s = (p1 + p2 + p3) * (p1 + p2 - p3) * (p1 - p2 + p3) * (-p1 + p2 + p3)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = 3 * vol / area
        R = np.sqrt(np.maximum(s, 0)) / (24 * vol)
        q = 9 * (r / R) ** 2
    q[~(vol > 0)] = 0
    return np.nan_to_num(q)


def dihedral_angles_deg(points, tets):
    """The six dihedral angles of every tet, (M, 6) degrees."""
    p = points[tets]
    # face normals (outward) for faces opposite each vertex
    normals = []
    for f in FACES:
        x, y, z = p[:, f[0]], p[:, f[1]], p[:, f[2]]
        nv = np.cross(y - x, z - x)
        normals.append(nv / np.linalg.norm(nv, axis=1, keepdims=True))
    out = []
    for i in range(4):
        for j in range(i + 1, 4):
            cosang = -np.einsum("ij,ij->i", normals[i], normals[j])
            out.append(np.degrees(np.arccos(np.clip(cosang, -1, 1))))
    return np.stack(out, axis=1)


def triangle_areas(points, faces):
    p = points[faces]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def mesh_volume(mesh, region=None):
    v = tet_volumes(mesh["points"], mesh["tets"])
    if region is not None:
        v = v[mesh["region"] == region]
    return float(v.sum())


def patch_area(mesh, patch):
    sel = mesh["face_patch"] == patch
    return float(triangle_areas(mesh["points"], mesh["faces"][sel]).sum())


def quality_summary(mesh):
    q = tet_quality(mesh["points"], mesh["tets"])
    dih = dihedral_angles_deg(mesh["points"], mesh["tets"])
    return {"n_tets": len(q), "mean_q": float(q.mean()), "min_q": float(q.min()),
            "min_dihedral": float(dih.min()), "max_dihedral": float(dih.max())}


def _face_keys(tri):
    s = np.sort(tri, axis=1).astype(np.int64)
    return (s[:, 0] << 42) | (s[:, 1] << 21) | s[:, 2]


def check_mesh(mesh, indicator=None, box=None, surface_tol=None):
    """Assert the validity of a final mesh. indicator: the object's _core indicator (checks that
    every interface node is on the surface: the indicator changes sign within surface_tol of it);
    box: (lo, hi) (checks box patches lie exactly on their planes and no node lies outside)."""
    pts, tets = mesh["points"], mesh["tets"]
    region, faces = mesh["region"], mesh["faces"]
    fpatch, fregion = mesh["face_patch"], mesh["face_region"]
    n = len(pts)
    assert n < (1 << 21), "helper packs node ids in 21 bits"
    assert tets.shape[1] == 4 and len(region) == len(tets)
    assert faces.shape[1] == 3 and len(fpatch) == len(faces) == len(fregion)
    assert tets.min() >= 0 and tets.max() < n
    # every node is used (unused nodes removed, ids compacted)
    assert np.all(np.bincount(tets.ravel(), minlength=n) > 0), "unused nodes in the mesh"
    vol = tet_volumes(pts, tets)
    scale = np.ptp(pts, axis=0).max()
    assert np.all(vol > 1e-14 * scale ** 3), f"{int((vol <= 1e-14 * scale ** 3).sum())} inverted or zero-volume tets"

    # faces: every face in at most two tets; once = boundary of its region; twice with two
    # regions = interface of material both
    allf = tets[:, FACES].reshape(-1, 3)
    owner = np.repeat(np.arange(len(tets)), 4)
    keys = _face_keys(allf)
    order = np.argsort(keys, kind="stable")
    ks = keys[order]
    uniq, start, counts = np.unique(ks, return_index=True, return_counts=True)
    assert counts.max() <= 2, "a face shared by more than two tets"
    once = order[start[counts == 1]]
    twice_a = order[start[counts == 2]]
    twice_b = order[start[counts == 2] + 1]
    diff = region[owner[twice_a]] != region[owner[twice_b]]
    # expected boundary faces: once-faces, and region interfaces (oriented from region 0)
    ia, ib = twice_a[diff], twice_b[diff]
    from0 = np.where(region[owner[ia]] == 0, ia, ib)
    expected = np.concatenate([once, from0])
    exp_keys = _face_keys(allf[expected])
    got_keys = _face_keys(faces)
    assert len(np.unique(got_keys)) == len(got_keys), "a boundary face listed twice"
    assert np.array_equal(np.sort(exp_keys), np.sort(got_keys)), "boundary faces do not match the tets"
    # orientation: same cyclic order as the owning tet's outward face
    exp_sorted = np.argsort(exp_keys)
    got_sorted = np.argsort(got_keys)
    ef = allf[expected][exp_sorted]
    gf = faces[got_sorted]
    same = np.zeros(len(ef), bool)
    for r in range(3):
        same |= np.all(np.roll(ef, r, axis=1) == gf, axis=1)
    assert same.all(), f"{int((~same).sum())} boundary faces not outward for their region"
    # face_region: region of the owning tet (interfaces: 0)
    assert np.array_equal(fregion[got_sorted], region[owner[expected][exp_sorted]])

    # closed boundary: per region, every edge of its boundary triangles in exactly two of them
    for r in np.unique(region):
        sel = (fregion == r) | ((fpatch == 0) & diff.any() & (fregion == 0))
        if r != 0:
            inter = (fpatch == 0) & (fregion == 0)
            sel = (fregion == r) | inter
        f = faces[sel]
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1).astype(np.int64)
        _, c = np.unique(e[:, 0] << 32 | e[:, 1], return_counts=True)
        assert np.all(c == 2), f"region {r}: boundary not closed ({int((c != 2).sum())} bad edges)"

    if box is not None:
        lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
        assert np.all(pts >= lo) and np.all(pts <= hi), "nodes outside the box"
        planes = [(0, lo[0]), (0, hi[0]), (1, lo[1]), (1, hi[1]), (2, lo[2]), (2, hi[2])]
        for k, (ax, c) in enumerate(planes):
            nodes = np.unique(faces[fpatch == k + 1])
            assert np.all(pts[nodes, ax] == c), f"patch {PATCH_NAMES[k + 1]} not on its plane"
    if indicator is not None:
        nodes = np.unique(faces[fpatch == 0])
        if len(nodes):
            tol = surface_tol if surface_tol is not None else 1e-5 * scale
            x = pts[nodes]
            vals = [indicator.values(np.ascontiguousarray(x))]
            for ax in range(3):
                for s in (-1, 1):
                    y = x.copy()
                    y[:, ax] += s * tol
                    vals.append(indicator.values(np.ascontiguousarray(y)))
            v = np.stack(vals, axis=1)
            ok = (v[:, 0] == 0) | ((v.min(axis=1) <= 0) & (v.max(axis=1) >= 0))
            assert ok.all(), f"{int((~ok).sum())} interface nodes off the surface by more than {tol}"


def bcc_template(lo, hi, a, rotated=False):
    """Uniform BCC mesh covering the box [lo, hi] with cell edge a (one cell of margin), from the
    two interlaced cubic grids (paper Fig. 2): each edge of grid A with pairs of nearest edges of
    grid B. rotated: the lattice turned 45 degrees about y (paper §3.1), covering the box too.
    Returns points (N,3) f64, tets (M,4) i32 (positively oriented), node_box (N,) u8 (zeros)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    centre = 0.5 * (lo + hi)
    half = 0.5 * (hi - lo)
    if rotated:
        r = np.linalg.norm(half[[0, 2]])
        half = np.array([r, half[1], r])
    n = np.ceil(2 * half / a).astype(int) + 2
    org = centre - 0.5 * n * a
    nx, ny, nz = n
    ia = np.arange((nx + 1) * (ny + 1) * (nz + 1))
    A = np.stack(np.unravel_index(ia, (nx + 1, ny + 1, nz + 1)), axis=1)
    B = np.stack(np.unravel_index(np.arange(nx * ny * nz), (nx, ny, nz)), axis=1)
    pts = np.concatenate([A * a, (B + 0.5) * a]) + org
    na = len(A)

    def aid(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    def bid(i, j, k):
        return na + (i * ny + j) * nz + k

    tets = []
    for axis in range(3):
        o1, o2 = [d for d in range(3) if d != axis]
        shape = n + 1
        shape[axis] -= 1
        shape[o1] -= 2
        shape[o2] -= 2
        g = np.stack(np.meshgrid(*[np.arange(s) for s in shape], indexing="ij"), -1).reshape(-1, 3)
        g[:, o1] += 1
        g[:, o2] += 1
        e = np.zeros(3, int)
        e[axis] = 1
        p0 = aid(*g.T)
        p1 = aid(*(g + e).T)
        # cells around the edge: offsets in (o1, o2) of (-1,-1), (0,-1), (0,0), (-1,0)
        ring = [(-1, -1), (0, -1), (0, 0), (-1, 0)]
        cells = []
        for d1, d2 in ring:
            c = g.copy()
            c[:, o1] += d1
            c[:, o2] += d2
            cells.append(bid(*c.T))
        for k in range(4):
            tets.append(np.stack([p0, p1, cells[k], cells[(k + 1) % 4]], axis=1))
    tets = np.concatenate(tets).astype(np.int32)
    if rotated:
        c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
        rel = pts - centre
        pts = centre + np.stack([c * rel[:, 0] + s * rel[:, 2], rel[:, 1], -s * rel[:, 0] + c * rel[:, 2]], axis=1)
    v = tet_volumes(pts, tets)
    neg = v < 0
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]
    return np.ascontiguousarray(pts), np.ascontiguousarray(tets), np.zeros(len(pts), np.uint8)


# --- topology and box fidelity: the guarantees every mesh must keep, whatever its input --------

def _as_arrays(mesh):
    """points, tets, region, faces, face_patch of a ``mesher.Mesh`` or a core result dict."""
    get = (lambda k: mesh[k]) if isinstance(mesh, dict) else (lambda k: getattr(mesh, k))
    return (np.asarray(get("points")), np.asarray(get("tets")), np.asarray(get("region")),
            np.asarray(get("faces")), np.asarray(get("face_patch")))


def _components(n, a, b):
    """Connected components of the graph on n nodes with edges (a[i], b[i]): labels (n,)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(len(a), np.int8), (a, b)), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _same_region_face_pairs(tets, region):
    """(t1, f1, t2, f2): the pairs of tets of one region sharing a face, f: the local index of
    the vertex opposite that face."""
    allf = np.sort(tets[:, FACES].reshape(-1, 3), axis=1).astype(np.int64)
    keys = (allf[:, 0] << 42) | (allf[:, 1] << 21) | allf[:, 2]
    order = np.argsort(keys, kind="stable")
    ks = keys[order]
    dup = np.nonzero(ks[1:] == ks[:-1])[0]
    i, j = order[dup], order[dup + 1]
    t1, t2 = i // 4, j // 4
    keep = region[t1] == region[t2]
    return t1[keep], i[keep] % 4, t2[keep], j[keep] % 4


def _fans(tets, region, simplices, pairs=None):
    """Per simplex kind (vertices: simplices = [[0],[1],[2],[3]]; edges: the six vertex pairs of
    a tet): the number of face-connected fans of same-region tets around every vertex / edge.
    Returns (keys of the simplices with more than one fan, their fan counts)."""
    tets = np.asarray(tets, np.int64)
    m = len(tets)
    k = len(simplices)
    table = np.zeros(4 ** len(simplices[0]), np.int64)   # sorted local vertices -> simplex
    for idx, s in enumerate(simplices):
        table[int(np.dot(s, 4 ** np.arange(len(s) - 1, -1, -1)))] = idx
    t1, f1, t2, f2 = pairs if pairs is not None else _same_region_face_pairs(tets, region)
    # a corner (tet, local simplex) is joined to its neighbour across a shared face when the face
    # contains the simplex, i.e. the simplex avoids the vertex opposite the face
    a_list, b_list = [], []
    for s_idx, s in enumerate(simplices):
        for opp in range(4):
            if opp in s:
                continue
            sel = f1 == opp
            if not sel.any():
                continue
            ta, tb, fb = t1[sel], t2[sel], f2[sel]
            verts = tets[ta][:, list(s)]
            # the same simplex in the neighbour: find the local indices of its vertices there
            nb = tets[tb]
            pos = np.stack([np.argmax(nb == verts[:, c:c + 1], axis=1) for c in range(len(s))], axis=1)
            pos.sort(axis=1)
            idx = table[pos @ (4 ** np.arange(pos.shape[1] - 1, -1, -1))]
            a_list.append(ta * k + s_idx)
            b_list.append(tb * k + idx)
    a = np.concatenate(a_list) if a_list else np.zeros(0, np.int64)
    b = np.concatenate(b_list) if b_list else np.zeros(0, np.int64)
    lab = _components(m * k, a, b)
    verts = tets[:, np.array(simplices)]            # (m, k, len(s))
    verts = np.sort(verts, axis=2).reshape(m * k, -1)
    key = verts[:, 0] if verts.shape[1] == 1 else (verts[:, 0] << 32) | verts[:, 1]
    key = key * 2 + np.repeat(region.astype(np.int64), k)  # per region
    order = np.lexsort((lab, key))
    key, lab = key[order], lab[order]
    new_pair = np.ones(len(key), bool)
    new_pair[1:] = (key[1:] != key[:-1]) | (lab[1:] != lab[:-1])
    uk, cnt = np.unique(key[new_pair], return_counts=True)
    return uk[cnt > 1] // 2, cnt[cnt > 1]


VERTEX_SIMPLICES = [[0], [1], [2], [3]]
EDGE_SIMPLICES = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]


def nonmanifold_vertices(mesh, pairs=None):
    """Node ids around which the tets of one region form more than one face-connected fan (two
    pieces of a region touching at a node)."""
    _, tets, region, _, _ = _as_arrays(mesh)
    keys, _ = _fans(tets, region, VERTEX_SIMPLICES, pairs)
    return np.unique(keys)


def nonmanifold_edges(mesh, pairs=None):
    """(a, b) node pairs around which the tets of one region are not one face-connected ring or
    fan (two pieces of a region touching along an edge)."""
    _, tets, region, _, _ = _as_arrays(mesh)
    keys, _ = _fans(tets, region, EDGE_SIMPLICES, pairs)
    keys = np.unique(keys)
    return np.stack([keys >> 32, keys & 0xffffffff], axis=1)


def region_pieces(mesh, pairs=None):
    """{region: (tets, volume) of each of its face-connected pieces, largest first}."""
    pts, tets, region, _, _ = _as_arrays(mesh)
    if pairs is None:
        pairs = _same_region_face_pairs(np.asarray(tets, np.int64), region)
    t1, _, t2, _ = pairs
    lab = _components(len(tets), t1, t2)
    vol = tet_volumes(pts, tets)
    out = {}
    for r in np.unique(region):
        sel = region == r
        n = np.bincount(lab[sel])
        v = np.bincount(lab[sel], weights=vol[sel])
        keep = n > 0
        out[int(r)] = sorted(zip(n[keep].tolist(), v[keep].tolist()), reverse=True)
    return out


def box_violations(mesh, box):
    """Box fidelity of a mesh of (object ∩ box): {"outside": nodes outside the box, "max_out": by
    how far, "off_plane": box-patch nodes not bitwise on their plane, "off_edge": nodes on two
    box patches of different axes not bitwise on both planes}."""
    pts, _, _, faces, fpatch = _as_arrays(mesh)
    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    out = np.maximum(lo - pts, 0).max(axis=1)
    out = np.maximum(out, np.maximum(pts - hi, 0).max(axis=1))
    planes = [(0, lo[0]), (0, hi[0]), (1, lo[1]), (1, hi[1]), (2, lo[2]), (2, hi[2])]
    on = np.zeros((len(pts), 6), bool)
    off_plane = 0
    for k, (ax, c) in enumerate(planes):
        nodes = np.unique(faces[fpatch == k + 1])
        on[nodes, k] = True
        off_plane += int(np.count_nonzero(pts[nodes, ax] != c))
    axes_hit = (on[:, 0::2] | on[:, 1::2])
    edge_nodes = np.nonzero(axes_hit.sum(axis=1) >= 2)[0]
    off_edge = 0
    for n in edge_nodes:
        for k in np.nonzero(on[n])[0]:
            ax, c = planes[k]
            if pts[n, ax] != c:
                off_edge += 1
                break
    return {"outside": int(np.count_nonzero(out > 0)), "max_out": float(out.max(initial=0.0)),
            "off_plane": off_plane, "off_edge": off_edge}


def guarantee_report(mesh, box):
    """Every guarantee measured at once (for messages and the record of failures)."""
    pts, tets, region, _, _ = _as_arrays(mesh)
    mesh_d = mesh if isinstance(mesh, dict) else {k: getattr(mesh, k) for k in
                                                  ("points", "tets", "region", "faces",
                                                   "face_patch", "face_region")}
    q = quality_summary(mesh_d)
    pairs = _same_region_face_pairs(np.asarray(tets, np.int64), region)
    pieces = region_pieces(mesh, pairs)
    return {**q, **box_violations(mesh, box),
            "nonmanifold_vertices": int(len(nonmanifold_vertices(mesh, pairs))),
            "nonmanifold_edges": int(len(nonmanifold_edges(mesh, pairs))),
            "pieces": {r: len(s) for r, s in pieces.items()},
            "smallest_piece": min((s[-1] for s in pieces.values()), default=(0, 0.0))}
