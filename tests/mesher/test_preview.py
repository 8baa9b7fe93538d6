"""The preview extract (mesher.preview): bounded whatever the mesh, exact for a small one."""
from __future__ import annotations

import time
from itertools import permutations

import numpy as np
import pytest
from scipy.spatial import cKDTree

import mesher
from mesher import _core, preview
from mesher.domain import CsgDomain
from tests.support.specs import SPHERE


def kuhn_mesh(n: int, seed: int = 1) -> mesher.Mesh:
    """n^3 cubes of 6 Kuhn tets each (jittered nodes, so q varies), two regions split by a
    gyroid, and the interface and box faces as boundary triangles: a mesh with far more
    boundary than a preview can hold."""
    rng = np.random.default_rng(seed)
    m = n + 1
    g = np.stack(np.meshgrid(*[np.arange(m, dtype=np.float64)] * 3, indexing="ij"), -1)
    pts = (g + rng.uniform(-0.1, 0.1, g.shape)).reshape(-1, 3)
    vid = lambda i, j, k: (i * m + j) * m + k  # noqa: E731
    c = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    tets = []
    for perm in permutations(range(3)):
        steps, cur, tv = [c.copy()], c.copy(), []
        for a in perm:
            cur = cur.copy()
            cur[:, a] += 1
            steps.append(cur)
        t = np.stack([vid(*s.T) for s in steps], 1)
        tets.append(t)
    tets = np.concatenate(tets).astype(np.int32)
    p = pts[tets]
    vol = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
    tets[vol < 0] = tets[vol < 0][:, [0, 2, 1, 3]]
    w = 2 * np.pi * 3 / n
    cc = (c + 0.5) * w
    inside = (np.sin(cc[:, 0]) * np.cos(cc[:, 1]) + np.sin(cc[:, 1]) * np.cos(cc[:, 2])
              + np.sin(cc[:, 2]) * np.cos(cc[:, 0])) > 0
    region = np.tile(inside.astype(np.int8), 6)
    cube = inside.reshape(n, n, n)
    faces, patch, freg = [], [], []

    def squares(mask, axis, offset):
        idx = np.argwhere(mask)
        idx[:, axis] += offset
        o = [a for a in range(3) if a != axis]
        corners = []
        for d0, d1 in ((0, 0), (1, 0), (1, 1), (0, 1)):
            q = idx.copy()
            q[:, o[0]] += d0
            q[:, o[1]] += d1
            corners.append(vid(*q.T))
        a, b, cq, d = corners
        return np.concatenate([np.stack([a, b, cq], 1), np.stack([a, cq, d], 1)])

    for axis in range(3):
        lo_ = [slice(None)] * 3
        hi_ = [slice(None)] * 3
        lo_[axis], hi_[axis] = slice(0, n - 1), slice(1, n)
        inter = cube[tuple(lo_)] != cube[tuple(hi_)]
        f = squares(inter, axis, 1)
        faces.append(f)
        patch.append(np.zeros(len(f), np.int8))
        freg.append(np.zeros(len(f), np.int8))
        for side, off in ((0, 0), (1, n)):
            sl = [slice(None)] * 3
            sl[axis] = slice(0, 1)
            f = squares(np.ones_like(cube[tuple(sl)]), axis, off)
            faces.append(f)
            patch.append(np.full(len(f), 1 + 2 * axis + side, np.int8))
            freg.append(np.ones(len(f), np.int8))
    return mesher.Mesh(pts, tets, region, np.concatenate(faces), np.concatenate(patch),
                       np.concatenate(freg), region_names={0: "inside", 1: "outside"})


def check_clip(header, arrays):
    """Every clip tet is cut by its plane; its stored q is the q of its (stored) nodes."""
    ax = "xyz".index(header["clip"]["axis"])
    cp, ct = arrays["clip_points"].astype(np.float64), arrays["clip_tets"].astype(np.int64)
    for pl in header["clip"]["planes"]:
        s = slice(pl["first"], pl["first"] + pl["count"])
        x = cp[ct[s]][:, :, ax]
        assert np.all(x.min(1) <= pl["position"] + 1e-4) and np.all(x.max(1) >= pl["position"] - 1e-4)
    if len(ct):
        q = _core.tet_qualities(cp, ct.astype(np.int32), 0)
        assert np.abs(np.round(q * 255) - arrays["clip_q"]).max() <= 2


def test_extract_of_a_4m_tet_mesh_is_at_most_5_mb():
    mesh = kuhn_mesh(88)
    assert len(mesh.tets) == 6 * 88 ** 3 > 4_000_000 and len(mesh.faces) > 200_000
    t0 = time.perf_counter()
    data = preview.extract(mesh)
    took = time.perf_counter() - t0
    assert len(data) <= 5_000_000, len(data)
    header, arrays = preview.read(data)
    assert header["n_tets"] == len(mesh.tets) and header["n_faces"] == len(mesh.faces)
    assert header["surface"]["decimated"] and len(arrays["surface_triangles"]) < len(mesh.faces)
    # the decimated surface lies on the original one, within a clustering cell
    tree = cKDTree(mesh.points[np.unique(mesh.faces)])
    d, _ = tree.query(arrays["surface_points"].astype(np.float64))
    assert d.max() <= header["surface"]["cell"] * np.sqrt(3)
    # every patch survives decimation
    assert set(np.unique(arrays["surface_patch"])) == set(range(7))
    assert len(header["clip"]["planes"]) >= preview.MIN_PLANES
    assert sum(p["count"] for p in header["clip"]["planes"]) > 10_000
    check_clip(header, arrays)
    assert took < 60, took


def test_extract_of_a_small_mesh_is_the_whole_boundary():
    mesh = mesher.generate(CsgDomain(SPHERE), {"h_max": 0.25, "h_min": 0.1})
    header, arrays = preview.read(preview.extract(mesh))
    assert not header["surface"]["decimated"]
    tri = arrays["surface_points"][arrays["surface_triangles"]]
    ref = mesh.points[mesh.faces].astype(np.float32)
    assert tri.shape == ref.shape and np.array_equal(tri, ref)
    assert np.array_equal(arrays["surface_patch"], mesh.face_patch.astype(np.uint8))
    assert header["patch_names"] == {str(k): v for k, v in mesh.patch_names.items()}
    # all tets cut by each plane, no window
    ax = "xyz".index(header["clip"]["axis"])
    x = mesh.points[mesh.tets][:, :, ax]
    assert header["clip"]["window"] == 1.0
    for pl in header["clip"]["planes"]:
        want = int(np.count_nonzero((x.min(1) <= pl["position"]) & (x.max(1) >= pl["position"])))
        assert pl["count"] == want > 0
    check_clip(header, arrays)


@pytest.mark.parametrize("budget", [60_000, 300_000])
def test_extract_keeps_a_smaller_budget(budget):
    mesh = kuhn_mesh(24)
    data = preview.extract(mesh, budget_bytes=budget + 64 * 1024)
    assert len(data) <= budget + 64 * 1024
    header, arrays = preview.read(data)
    assert header["surface"]["decimated"]
    check_clip(header, arrays)
