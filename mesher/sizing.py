"""The default sizes, computed once: the mesher resolves them before the core runs (the core
takes h_max, h_min and roughness_voxel resolved, mesher/src/core/refine/sizing.cpp), and the
service's tet estimate calls the same function without importing the core.

Volumes measure in voxels (the smallest spacing): h_max 8 voxels, h_min 1 voxel (at most
h_max). CSG shapes measure in their box: h_max 1/8 of the largest extent, h_min h_max/8 (of the
h_max given, when only h_max is). h_surface defaults to h_min, the roughness sample's voxel to
the scan's voxel, h_min/4 for CSG.
"""
from __future__ import annotations

from typing import Optional, Sequence

#: h_max and h_min of a volume, in voxels
H_MAX_VOXELS, H_MIN_VOXELS = 8.0, 1.0
#: h_max of a CSG shape as a fraction of its box's largest extent; its h_min as one of h_max
H_MAX_BOX_FRACTION, H_MIN_OVER_H_MAX = 1.0 / 8.0, 1.0 / 8.0
#: the roughness sample's voxel of a CSG shape, as a fraction of h_min
ROUGHNESS_VOXEL_OVER_H_MIN = 1.0 / 4.0


def default_sizes(extent: Sequence[float], voxel: Optional[float]) -> tuple[float, float]:
    """(h_max, h_min) of an input with box ``extent`` (x, y, z) and ``voxel`` (None: CSG) when
    the options give neither."""
    if voxel:
        return H_MAX_VOXELS * voxel, H_MIN_VOXELS * voxel
    h_max = max(extent) * H_MAX_BOX_FRACTION
    return h_max, h_max * H_MIN_OVER_H_MAX


def resolve_sizes(extent: Sequence[float], voxel: Optional[float], *, h_max: Optional[float],
                  h_min: Optional[float], h_surface: Optional[float] = None,
                  roughness_voxel: Optional[float] = None) -> dict[str, float]:
    """The four sizes the core takes, with every None (= derive from the input) filled."""
    d_max, d_min = default_sizes(extent, voxel)
    if h_max is None:
        h_max = d_max
    if h_min is None:
        h_min = min(d_min, h_max) if voxel else h_max * H_MIN_OVER_H_MAX
    if h_surface is None:
        h_surface = h_min
    if roughness_voxel is None:
        roughness_voxel = float(voxel) if voxel else h_min * ROUGHNESS_VOXEL_OVER_H_MIN
    return {"h_max": float(h_max), "h_min": float(h_min), "h_surface": float(h_surface),
            "roughness_voxel": float(roughness_voxel)}
