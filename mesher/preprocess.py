"""Preprocessing of voxel volumes that CT users need: crop, a Gaussian
pre-filter for noisy grey data, and dropping disconnected inside islands (floating grains, specks
of noise) that would otherwise become tiny separate mesh parts.

Each step works in place or on views where it can, and records what it did in ``info`` (the
statistics JSON reports it).
"""
from __future__ import annotations

import numpy as np

from .errors import InputError
from .io.volume import Volume, outside_value, rule_mask

#: Face connectivity (6 neighbours): the usual pore-network convention (berea_128's 99 pore
#: components are face-connected ones).
CONNECTIVITY = 1


def crop(vol: Volume, box, source: str | None = None) -> Volume:
    """Voxel index crop (z0, z1, y0, y1, x0, x1), half-open, as a view; the origin moves to the
    first kept voxel's corner so that physical positions are unchanged."""
    z0, z1, y0, y1, x0, x1 = (int(v) for v in box)
    nz, ny, nx = vol.array.shape
    for name, lo, hi, n in (("z", z0, z1, nz), ("y", y0, y1, ny), ("x", x0, x1, nx)):
        if not (0 <= lo < hi <= n):
            raise InputError(f"{name} range [{lo}, {hi}) is empty or outside the volume's "
                             f"0..{n}", field="crop", source=source)
    sx, sy, sz = vol.spacing
    ox, oy, oz = vol.origin
    info = dict(vol.info)
    info["crop"] = {"z": [z0, z1], "y": [y0, y1], "x": [x0, x1],
                    "shape_before": [nz, ny, nx]}
    return Volume(vol.array[z0:z1, y0:y1, x0:x1], vol.spacing,
                  (ox + x0 * sx, oy + y0 * sy, oz + z0 * sz), info)


def gaussian(vol: Volume, sigma: float, source: str | None = None) -> Volume:
    """Gaussian pre-filter of grey data, sigma in voxels (the same on every axis), in float32."""
    a = vol.array
    if a.dtype.kind == "b":
        raise InputError("a Gaussian filter applies to grey data, this volume is boolean",
                         field="gaussian_sigma", source=source)
    from scipy import ndimage  # imported when used: it costs a third of a second

    out = ndimage.gaussian_filter(a.astype(np.float32, copy=False), float(sigma),
                                  output=np.float32, mode="nearest")
    info = dict(vol.info)
    info["gaussian_sigma"] = float(sigma)
    return Volume(out, vol.spacing, vol.origin, info)


def remove_islands(a: np.ndarray, mask: np.ndarray, rule: dict, *, keep_largest: bool = False,
                   min_voxels: int | None = None, source: str | None = None) -> dict:
    """Drop inside components (face-connected) that are not the largest (``keep_largest``) or
    have fewer than ``min_voxels`` voxels: their voxels are set, in place in ``a`` and ``mask``,
    to a value that is outside under ``rule``. Returns what was removed."""
    from scipy import ndimage

    lab, n = ndimage.label(mask, structure=ndimage.generate_binary_structure(3, CONNECTIVITY))
    report = {"components": int(n), "components_removed": 0, "voxels_removed": 0}
    if n <= 1 and not min_voxels:
        return report
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    keep = np.ones(n + 1, dtype=bool)
    keep[0] = False
    if keep_largest and n:
        keep[1:] = False
        keep[1 + int(np.argmax(sizes[1:]))] = True
    if min_voxels:
        keep &= sizes >= int(min_voxels)
    if n and not keep[1:].any():
        field = "min_component_voxels" if min_voxels else "keep_largest"
        raise InputError(f"every inside component is smaller than {min_voxels} voxels "
                         f"(largest: {int(sizes[1:].max())})", field=field, source=source)
    drop_label = ~keep
    drop_label[0] = False
    report["components_removed"] = int(drop_label.sum())
    if not report["components_removed"]:
        return report
    drop = drop_label[lab]
    del lab
    report["voxels_removed"] = int(np.count_nonzero(drop))
    fill = outside_value(a, mask, rule)
    if fill is None:  # cannot happen with two or more components; keep the data unchanged
        raise InputError("no voxel value is outside under the inside rule", field="data",
                         source=source)
    a[drop] = fill
    mask[drop] = False
    report["fill_value"] = fill.item() if hasattr(fill, "item") else fill
    return report


def preprocess(vol: Volume, options, source: str | None = None, *,
               own: bool = False) -> tuple[Volume, dict, np.ndarray]:
    """crop -> Gaussian -> inside rule (Otsu is computed after both) -> islands. Returns the
    volume, the rule (``InsideRule`` keywords) and the inside mask per voxel; the volume's info
    gets the voxel fraction and what was removed. With ``own`` the array is the caller's to
    change (islands are then removed in place, without a copy)."""
    from .io.volume import choose_rule

    o = options
    if o.crop is not None:
        vol = crop(vol, o.crop, source)
    if o.gaussian_sigma is not None:
        if o.labels is not None:
            raise InputError("a Gaussian filter would mix labels; it applies to grey data",
                             field="gaussian_sigma", source=source)
        vol = gaussian(vol, o.gaussian_sigma, source)
    info = vol.info
    rule = choose_rule(vol.array, o, info, source)
    mask = rule_mask(vol.array, rule)
    if o.keep_largest or o.min_component_voxels:
        a = vol.array
        if not (own and a.flags.writeable):
            a = np.array(a)  # a copy of just the (cropped) voxels we mesh
            mask = a if rule["kind"] == "bool" else mask
            vol = Volume(a, vol.spacing, vol.origin, info)
        info["islands"] = remove_islands(a, mask, rule, keep_largest=o.keep_largest,
                                         min_voxels=o.min_component_voxels, source=source)
    info["voxel_fraction"] = float(np.count_nonzero(mask)) / mask.size
    return vol, rule, mask
