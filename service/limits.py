"""Limits checked before a job is queued, and the size estimate behind MAX_TETS and the timeout.

The estimate models a graded BCC mesh (paper §3.1-3.2): the bulk of the box at the coarsest
size h_max (12 tets per cubic cell of edge h_max), plus the surface region at h_surface and the
graded layers above it, with the object's surface area guessed from its box. It is a guard that
refuses absurd requests at once; the core enforces ``max_tets`` exactly while it refines.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

from mesher.options import MeshOptions

from . import defaults as d


#: Estimates are clipped here (absurd sizes must not overflow).
ESTIMATE_CAP = 10 ** 18


def default_sizes(extent: Sequence[float], voxel: Optional[float]) -> tuple[float, float]:
    """(h_max, h_min) when the options leave them open (the mesher domains' rules)."""
    if voxel is not None:
        return d.DEFAULT_H_MAX_VOXELS * voxel, d.DEFAULT_H_MIN_VOXELS * voxel
    h_max = max(extent) * d.DEFAULT_H_MAX_BOX_FRACTION
    return h_max, h_max * d.DEFAULT_H_MIN_OVER_H_MAX


def padded_extent(extent: Sequence[float], opts: MeshOptions) -> list[float]:
    """The box extent after the channel set-up pads it with inlet and outlet sections."""
    ext = list(extent)
    if opts.inlet_length or opts.outlet_length:
        axis = opts.flow_axis or ("y" if opts.orientation == "rotated" else "x")
        ext["xyz".index(axis)] += opts.inlet_length + opts.outlet_length
    return ext


def estimate_tets(extent: Sequence[float], opts: MeshOptions, *, voxel: Optional[float],
                  surface_factor: float) -> int:
    ext = padded_extent(extent, opts)
    h_max_def, h_min_def = default_sizes(ext, voxel)
    h_max = opts.h_max or h_max_def
    h_min = opts.h_min or min(h_min_def, h_max)
    h_s = max(opts.h_surface or h_min, h_min)
    volume = ext[0] * ext[1] * ext[2]
    box_area = 2 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
    try:
        n_bulk = d.TETS_PER_BCC_CELL * volume / h_max ** 3
        n_surface = d.SURFACE_TETS_PER_AREA * surface_factor * box_area / h_s ** 2
        # never more than the box filled at h_surface
        n_full = d.TETS_PER_BCC_CELL * volume / h_s ** 3
        n = max(n_bulk, min(n_bulk + n_surface, n_full))
    except (ZeroDivisionError, OverflowError):  # sizes so small that the powers underflow
        return ESTIMATE_CAP
    return int(math.ceil(n)) if math.isfinite(n) and n < ESTIMATE_CAP else ESTIMATE_CAP


def timeout_for(estimated_tets: int, cap_s: int) -> int:
    t = d.JOB_TIMEOUT_MIN_S + estimated_tets / d.TIMEOUT_TETS_PER_S
    return int(min(cap_s, math.ceil(t)))


def volume_extent(shape: Sequence[int], opts: MeshOptions) -> tuple[list[float], float]:
    """Physical extent (x, y, z) and voxel size of a volume of shape (Z, Y, X) after the crop."""
    nz, ny, nx = (int(s) for s in shape[:3])
    if opts.crop is not None:
        z0, z1, y0, y1, x0, x1 = opts.crop
        nz, ny, nx = (max(0, min(b, n) - max(a, 0)) for (a, b), n in
                      zip(((z0, z1), (y0, y1), (x0, x1)), (nz, ny, nx)))
    sx, sy, sz = opts.spacing or (1.0, 1.0, 1.0)
    return [nx * sx, ny * sy, nz * sz], min(sx, sy, sz)
