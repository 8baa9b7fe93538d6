"""Voxel volumes and their inside rules (docs/design.md §3).

A :class:`Volume` is what a reader returns: the array [z, y, x], the voxel ``spacing`` and the
``origin`` (both (x, y, z), physical units; the origin is the first voxel's corner), and ``info``
(format, where spacing came from, what preprocessing did).

An inside rule says which voxel values are inside (paper §1's formalisms): ``bool`` (True
inside), ``threshold`` (value >= t with phase above, <= t with phase below; t may be Otsu's),
``interval`` (lo <= value <= hi), ``labels`` (value in a set; nearest voxel) and ``level_set``
(value <= 0). :func:`choose_rule` picks it from the options and has it parametrised by the one
resolver, ``mesher.domain.resolve_inside_rule`` (Otsu's threshold, and on integer data the
half-integer bounds: ``<= 127`` is ``<= 127.5``, so that the interpolated surface never passes
exactly through a voxel centre and the voxel fraction is unchanged); :func:`rule_mask`
evaluates it per voxel (the voxel fraction the mesh must reproduce).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ..errors import InputError

Triple = tuple[float, float, float]


@dataclass
class Volume:
    array: np.ndarray
    spacing: Triple = (1.0, 1.0, 1.0)
    origin: Triple = (0.0, 0.0, 0.0)
    info: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.array.shape)  # type: ignore[return-value]

    @property
    def extent(self) -> Triple:
        """Physical size (x, y, z) = shape x spacing."""
        z, y, x = self.array.shape
        return (x * self.spacing[0], y * self.spacing[1], z * self.spacing[2])

    @property
    def box(self) -> tuple[Triple, Triple]:
        lo = tuple(float(o) for o in self.origin)
        return lo, tuple(o + e for o, e in zip(lo, self.extent))  # type: ignore[return-value]


def _rule_field(o) -> str:
    if o.level_set:
        return "level_set"
    for name in ("threshold", "interval", "labels"):
        if getattr(o, name) is not None:
            return name
    return "data"


def check_finite(a: np.ndarray, options, source: str | None = None) -> None:
    """NaN or infinity has no inside or outside: refuse it (min/max propagate NaN, no copy)."""
    if a.dtype.kind == "f" and a.size:
        lo, hi = a.min(), a.max()
        if not (math.isfinite(lo) and math.isfinite(hi)):
            n = int(np.count_nonzero(~np.isfinite(a)))
            raise InputError(f"{n} voxels are NaN or infinite", field=_rule_field(options),
                             source=source)


def check_rule_applies(dtype, options, source: str | None = None) -> None:
    """Refuse options whose inside rule cannot apply to voxels of ``dtype``: a numeric volume
    without a rule, a threshold on a boolean one, labels on reals. Needs the dtype only, so the
    service runs it on the upload's header before queuing (``options``: MeshOptions or dict)."""
    from ..options import validate_options

    o = validate_options(options)
    kind = np.dtype(dtype).kind
    if o.labelled:  # every label a region (docs/labels.md): no inside rule, integer labels
        if kind not in "iub" and o.phases is None:
            raise InputError(f"material {o.material!r} meshes the labels of an integer label image, "
                             f"this volume is {np.dtype(dtype)}: give phases (thresholds or "
                             "multiotsu:K) to make labels of grey values", field="material", source=source)
        return
    if kind == "b":
        if o.threshold is not None or o.interval is not None or o.level_set:
            raise InputError("a boolean volume is inside where true; threshold, interval and "
                             "level_set apply to numeric volumes", field=_rule_field(o),
                             source=source)
        if o.labels is not None:
            raise InputError("labels apply to integer label images, this volume is boolean",
                             field="labels", source=source)
    elif o.labels is not None and kind not in "iu":
        raise InputError(f"labels need an integer label image, this volume is "
                         f"{np.dtype(dtype)}", field="labels", source=source)
    elif _rule_field(o) == "data":
        raise InputError(f"a numeric volume ({np.dtype(dtype)}) needs an inside rule: threshold "
                         "T|otsu with phase above|below, interval LO HI, labels 1,3,... or "
                         "level_set", field="threshold", source=source)


def choose_rule(a: np.ndarray, options, info: Optional[dict] = None,
                source: str | None = None) -> dict:
    """The inside rule for array ``a`` under ``options`` (a MeshOptions), as the keyword
    arguments of ``mesher.domain.InsideRule``, resolved by the one resolver
    (``mesher.domain.resolve_inside_rule``). Records the choice in ``info``."""
    from ..domain import InsideRule, resolve_inside_rule

    o = options
    info = info if info is not None else {}
    check_rule_applies(a.dtype, o, source)
    named = InsideRule("bool") if a.dtype.kind == "b" else InsideRule.from_options(o)
    try:
        resolved = resolve_inside_rule(a, named, info)
    except InputError as e:
        raise InputError(e.detail, field=e.field, source=source) from None
    if named.kind == "threshold":
        otsu = named.threshold == "otsu"
        info["threshold"] = float(info["threshold_otsu"] if otsu else named.threshold)
    rule = {k: v for k, v in resolved.describe().items() if v is not None}
    if rule["kind"] == "labels":
        rule["labels"] = [int(v) for v in rule["labels"]]
    check_finite(a, o, source)
    info["inside_rule"] = rule["kind"]
    if rule["kind"] != "bool":
        info["rule"] = {k: v for k, v in rule.items() if k != "kind"}
    return rule


def rule_mask(a: np.ndarray, rule: dict) -> np.ndarray:
    """Inside per voxel (bool array of a's shape) under ``rule`` (voxel centres only)."""
    k = rule["kind"]
    if k == "bool":
        return a.astype(bool, copy=False)
    if k == "threshold":
        t = rule["threshold"]
        return a >= t if rule["phase"] == "above" else a <= t
    if k == "interval":
        return (a >= rule["lo"]) & (a <= rule["hi"])
    if k == "labels":
        return np.isin(a, np.asarray(rule["labels"], dtype=np.int64))
    if k == "level_set":
        return a <= 0
    raise ValueError(f"unknown inside rule {k!r}")


def outside_value(a: np.ndarray, mask: np.ndarray, rule: dict):
    """A value that is definitely outside under ``rule``: the most outside value of the data
    when the rule has a direction, else the value of some outside voxel. None if no voxel is
    outside."""
    k = rule["kind"]
    if k == "bool":
        return False
    if k == "threshold":
        v = a.min() if rule["phase"] == "above" else a.max()
    elif k == "level_set":
        v = a.max()
    elif k == "interval":
        lo, hi = a.min(), a.max()
        v = lo if lo < rule["lo"] else hi
    else:
        idx = np.argmin(mask)  # first outside voxel (mask is False there)
        v = a.ravel()[idx]
    return v if not rule_mask(np.asarray([v], dtype=a.dtype), rule)[0] else None
