"""Components of a phase: the voxel image's (scipy.ndimage.label, face connectivity, of the voxels
whose centre the indicator puts inside) against the mesh's face-connected pieces of the region
that meshes that phase. A piece holds an image component when at least HOLD_VOXELS voxels' worth
of its tets (by volume) have their centroid in a voxel of that component. Components of fewer
than MIN_VOXELS voxels are not compared: the lattice at h_min = 1 voxel does not resolve them
(one or two voxels alone give no piece, a 2 x 2 x 1 speck 0.75 voxel³, below the default
min_piece_volume)."""
from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix

from mesher.pieces import piece_labels, tet_volumes

#: the smallest image component compared (a 2 x 2 x 2 cube)
MIN_VOXELS = 8
#: how much of a piece must lie in a component's voxels to hold it, in voxels
HOLD_VOXELS = 0.25


def image_phase(domain) -> np.ndarray:
    """The voxels whose centre the domain's indicator puts inside, (z, y, x)."""
    nz, ny, nx = domain.array.shape
    sx, sy, sz = domain.spacing
    ox, oy, oz = domain.origin
    ind = domain.indicator()
    X, Y = np.meshgrid(ox + (np.arange(nx) + 0.5) * sx, oy + (np.arange(ny) + 0.5) * sy)
    out = np.zeros((nz, ny, nx), bool)
    for k in range(nz):
        p = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, oz + (k + 0.5) * sz)])
        out[k] = (np.asarray(ind.values(np.ascontiguousarray(p))) < 0).reshape(ny, nx)
    return out


def compare(mesh, domain, region: int, phase_mask: np.ndarray) -> dict:
    """{"image": components of at least MIN_VOXELS voxels, "pieces": the region's pieces that
    hold one, "lost": components no piece holds, "split": components held by several pieces,
    "merged": pieces holding several components} (the last three as lists of voxel counts)."""
    lab, n = ndimage.label(phase_mask)
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    big = np.flatnonzero(sizes >= MIN_VOXELS)
    big = big[big > 0]
    sel = mesh.region == region
    tets = mesh.tets[sel]
    piece = np.unique(piece_labels(mesh.tets, mesh.region, len(mesh.points))[sel],
                      return_inverse=True)[1]
    vol = tet_volumes(mesh.points, tets)
    sp, org = np.asarray(domain.spacing, float), np.asarray(domain.origin, float)
    idx = np.floor((mesh.points[tets].mean(axis=1) - org) / sp).astype(np.int64)
    idx = np.clip(idx, 0, np.array(lab.shape[::-1]) - 1)
    comp = lab[idx[:, 2], idx[:, 1], idx[:, 0]]
    held = coo_matrix((vol, (piece, comp)), shape=(piece.max() + 1, n + 1)).tocsc()[:, big]
    holds = held.toarray() >= HOLD_VOXELS * float(np.prod(sp))  # pieces x big components
    per_comp, per_piece = holds.sum(axis=0), holds.sum(axis=1)
    return {"image": int(len(big)), "pieces": int((per_piece > 0).sum()),
            "lost": sorted(int(sizes[big[k]]) for k in np.flatnonzero(per_comp == 0)),
            "split": sorted(int(sizes[big[k]]) for k in np.flatnonzero(per_comp > 1)),
            "merged": [sorted(int(sizes[big[k]]) for k in np.flatnonzero(holds[p]))
                       for p in np.flatnonzero(per_piece > 1)]}
