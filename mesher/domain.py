"""Domains: what the mesher meshes. A domain has a box (the meshed region is object ∩ box), an
indicator function evaluated in C++ (paper §1: every input formalism converts into one), a
natural voxel size, default sizes and an ``info`` dict for the statistics.

* ``CsgDomain(spec)``: a CSG spec (DESIGN §3, ``mesher.csg``).
* ``VoxelDomain(array, spacing, origin, rule)``: a voxel volume indexed [z, y, x] with an inside
  rule (``InsideRule``); voxel (i, j, k) is the cube [origin + (k, j, i) s, origin + (k+1, j+1,
  i+1) s], its value sits at the cube centre, trilinear interpolation between centres.
"""
from __future__ import annotations

from typing import Any, Optional, Sequence

import numpy as np

from .csg import CsgSpec, compile_spec, parse_spec
from .errors import InputError

Triple = tuple[float, float, float]


def _triple(v: Any, name: str, positive: bool = False) -> Triple:
    try:
        t = tuple(float(x) for x in np.broadcast_to(np.asarray(v, dtype=float), (3,)))
    except (TypeError, ValueError):
        raise InputError("must be three numbers", field=name) from None
    if not all(np.isfinite(t)):
        raise InputError("must be finite", field=name)
    if positive and min(t) <= 0:
        raise InputError("must be > 0", field=name)
    return t  # type: ignore[return-value]


class CsgDomain:
    """A CSG spec as a domain. ``spec`` is a dict, a JSON text or a validated ``CsgSpec``."""

    kind = "csg"

    def __init__(self, spec: "dict | CsgSpec | str", *, info: Optional[dict] = None):
        self.spec = parse_spec(spec)
        self._program = compile_spec(self.spec)
        self._indicator = None
        self.info: dict = dict(info or {})
        self.info.setdefault("input_kind", "csg")
        self.info.setdefault("csg_ops", int(self._program.ops.shape[0]))
        self.info.setdefault("csg_primitives", self._program.n_primitives)
        self.info.setdefault("csg_pack_spheres", int(sum(len(r) for r in self._program.pack_radii)))

    @property
    def box(self) -> tuple[Triple, Triple]:
        return tuple(self.spec.box.min), tuple(self.spec.box.max)  # type: ignore[return-value]

    @property
    def voxel_size(self) -> None:
        return None

    def indicator(self):
        """The C++ indicator (built once, then cached; thread-safe to evaluate)."""
        if self._indicator is None:
            from . import _core
            p = self._program
            try:
                self._indicator = _core.CsgIndicator(p.ops, p.params, p.pack_centers, p.pack_radii)
            except ValueError as e:  # the core's own checks; the models should catch all first
                raise InputError(str(e), field="shape") from None
        return self._indicator

    def default_sizes(self) -> tuple[float, float]:
        """(h_max, h_min): 1/8 of the box's largest extent, and h_max / 8."""
        lo, hi = self.box
        h_max = max(h - l for l, h in zip(lo, hi)) / 8.0
        return h_max, h_max / 8.0

    def with_box(self, lo: Sequence[float], hi: Sequence[float], fill: Any = None) -> "CsgDomain":
        """The same shape in another box (``fill`` is ignored: outside the shape is outside)."""
        lo_t, hi_t = _triple(lo, "box.min"), _triple(hi, "box.max")
        data = {"box": {"min": lo_t, "max": hi_t}, "shape": self.spec.shape}
        try:
            spec = CsgSpec.model_validate(data)
        except Exception as e:  # an empty box
            raise InputError(str(e).splitlines()[-1].strip(), field="box") from None
        return CsgDomain(spec, info=dict(self.info))

    def __repr__(self) -> str:
        return f"CsgDomain(box={self.box}, ops={self.info['csg_ops']})"
