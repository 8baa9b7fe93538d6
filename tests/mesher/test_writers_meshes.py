"""Synthetic meshes for the writer, statistics and CLI tests (no tests here): a structured box of
n^3 cubes, 6 tets per cube (Kuhn), with boundary patches tagged like the core's output, and an
optional second region so that two-phase files (an interface between regions) can be checked
exactly: patch areas of the unit box are 1 per face, the interface plane x = 1/2 has area 1."""
from __future__ import annotations

import itertools

import numpy as np

from mesher.api import CORE_PATCH_NAMES, Mesh


def _kuhn_tets(n: int) -> tuple[np.ndarray, np.ndarray]:
    g = np.arange(n + 1)
    z, y, x = np.meshgrid(g, g, g, indexing="ij")
    points = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1).astype(np.float64) / n
    node = lambda i, j, k: (k * (n + 1) + j) * (n + 1) + i
    c = np.arange(n)
    K, J, I = np.meshgrid(c, c, c, indexing="ij")
    I, J, K = I.ravel(), J.ravel(), K.ravel()
    tets = []
    for perm in itertools.permutations(range(3)):
        steps = [np.zeros(3, int)]
        for ax in perm:
            s = steps[-1].copy()
            s[ax] = 1
            steps.append(s)
        t = np.stack([node(I + s[0], J + s[1], K + s[2]) for s in steps], axis=1).astype(np.int32)
        # Every tet of one permutation has the same orientation: fix it once.
        if np.linalg.det(np.diff(np.array(steps, float), axis=0)) < 0:
            t[:, [2, 3]] = t[:, [3, 2]]
        tets.append(t)
    return points, np.concatenate(tets)


def _faces_of(tets, cells):
    """All faces of the given tets, oriented outward: (face nodes (F,3), owner tet (F,))."""
    t = tets[cells]
    faces = np.concatenate([t[:, [1, 3, 2]], t[:, [0, 2, 3]], t[:, [0, 3, 1]], t[:, [0, 1, 2]]])
    owner = np.tile(cells, 4)
    return faces, owner


def box_mesh(n: int = 4, split_x: float | None = None) -> Mesh:
    """Unit box [0,1]^3 of n^3 cubes. With split_x, tets whose centroid has x > split_x are region
    1 ('fluid'), the others region 0 ('solid'), and the faces between them the interface."""
    points, tets = _kuhn_tets(n)
    cent = points[tets].mean(axis=1)
    region = np.zeros(len(tets), np.int8)
    if split_x is not None:
        region[cent[:, 0] > split_x] = 1
    faces, owner = _faces_of(tets, np.arange(len(tets)))
    key = np.sort(faces, axis=1).astype(np.int64)
    key = (key[:, 0] << 42) | (key[:, 1] << 21) | key[:, 2]  # node ids < 2^21
    _, inv, count = np.unique(key, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    boundary = count[inv] == 1
    out_faces, out_patch, out_region = [], [], []
    # box faces
    fp = points[faces[boundary]]
    patch = np.full(int(boundary.sum()), -1, np.int8)
    for axis in range(3):
        patch[np.all(fp[:, :, axis] == 0, axis=1)] = 1 + 2 * axis
        patch[np.all(fp[:, :, axis] == 1, axis=1)] = 2 + 2 * axis
    assert (patch >= 0).all()
    out_faces.append(faces[boundary]); out_patch.append(patch); out_region.append(region[owner[boundary]])
    if split_x is not None:
        # interface: faces shared by tets of different regions, kept once, outward for region 0
        inner = ~boundary & (region[owner] == 0)
        order = np.argsort(inv, kind="stable")
        partner_region = np.empty(len(faces), np.int8)
        # the two copies of an interior face are adjacent in `order`
        pairs = order[~boundary[order]].reshape(-1, 2)
        partner_region[pairs[:, 0]] = region[owner[pairs[:, 1]]]
        partner_region[pairs[:, 1]] = region[owner[pairs[:, 0]]]
        iface = inner & (partner_region == 1)
        out_faces.append(faces[iface]); out_patch.append(np.zeros(int(iface.sum()), np.int8))
        out_region.append(np.zeros(int(iface.sum()), np.int8))
    names = {0: "solid", 1: "fluid"} if split_x is not None else {0: "solid"}
    return Mesh(points=points, tets=tets, region=region, faces=np.concatenate(out_faces),
                face_patch=np.concatenate(out_patch), face_region=np.concatenate(out_region),
                patch_names=dict(CORE_PATCH_NAMES), region_names=names,
                timings_s={"synthetic": 0.0}, info={"box": {"min": [0, 0, 0], "max": [1, 1, 1]}})


def big_mesh(n: int) -> Mesh:
    """6 n^3 tets of the unit box, two regions (x < 1/2, x > 1/2), no patches: for memory
    measurements, built in well under a second for millions of tets."""
    points, tets = _kuhn_tets(n)
    region = (points[tets[:, 0], 0] >= 0.5).astype(np.int8)
    empty = np.zeros((0, 3), np.int32)
    return Mesh(points=points, tets=tets, region=region, faces=empty,
                face_patch=np.zeros(0, np.int8), face_region=np.zeros(0, np.int8),
                patch_names=dict(CORE_PATCH_NAMES), region_names={0: "solid", 1: "fluid"})
