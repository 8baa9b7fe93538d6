"""Domains: what the mesher meshes. A domain has a box (the meshed region is object ∩ box), an
indicator function evaluated in C++ (paper §1: every input formalism converts into one), a
natural voxel size, default sizes and an ``info`` dict for the statistics.

* ``CsgDomain(spec)``: a CSG spec (docs/design.md §3, ``mesher.csg``).
* ``VoxelDomain(array, spacing, origin, rule)``: a voxel volume indexed [z, y, x] with an inside
  rule (``InsideRule``); voxel (i, j, k) is the cube [origin + (k, j, i) s, origin + (k+1, j+1,
  i+1) s], its value sits at the cube centre, trilinear interpolation between centres.

A volume is always meshed in this voxel space, whose axes are the array's; a ``WorldTransform``
(the rotations and flips of a NIfTI, NRRD or MetaImage header) then maps the mesh's nodes into
the file's world space.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, Optional, Sequence, Union

import numpy as np

from .csg import CsgSpec, compile_spec, parse_spec
from .errors import InputError
from .sizing import default_sizes

Triple = tuple[float, float, float]

#: The grid of ``unit_grid``: multiples of 2^-20 of the length unit.
_UNIT_GRID = 2.0 ** 20


def unit_grid(x: float) -> float:
    """x (a length in the core's units) on the grid of 2^-20 units when it lies within 1e-12
    (relative, at least 1e-12 units) of it: the rounding of the conversion from the input's
    units (a few ulps) is undone, so that e.g. 8 voxels given as 8e-3 at spacing 1e-3 is 8
    exactly and a mesh does not depend on the length unit (docs/design.md §6). Lengths that
    are not near the grid are kept as they are."""
    r = round(x * _UNIT_GRID) / _UNIT_GRID
    return r if abs(r - x) <= 1e-12 * max(abs(x), 1.0) else float(x)


@dataclass(frozen=True)
class CoreFrame:
    """The frame the core meshes in (docs/design.md §6): ``physical = origin + unit * core``.
    A volume is meshed in voxel units from its first voxel's corner, so that the voxel grid and
    the lattice meet exactly whatever the spacing; a CSG shape in its own units. (The core then
    meshes in the frame of its coarse cell, core/pipeline/core_frame.hpp.)"""

    unit: float
    origin: Triple
    lo: Triple  # the box in core units
    hi: Triple
    box: tuple[Triple, Triple]  # the box in physical units

    @classmethod
    def identity(cls, lo: Triple, hi: Triple) -> "CoreFrame":
        """The frame of a domain meshed in its own units."""
        return cls(1.0, (0.0, 0.0, 0.0), lo, hi, (lo, hi))

    def length(self, x: Optional[float]) -> Optional[float]:
        """A length option in core units."""
        if x is None or self.unit == 1.0:
            return x
        return unit_grid(float(x) / self.unit)

    def points(self, p: np.ndarray) -> np.ndarray:
        """Core points (N, 3) in physical units (the array itself when the frame is the
        identity). Nodes on a box face are on it exactly, as the core puts them on its own."""
        if self.unit == 1.0 and not any(self.origin):
            return p
        p = np.asarray(p, dtype=np.float64)
        out = np.asarray(self.origin, dtype=np.float64) + self.unit * p
        for a in range(3):
            for core, phys in ((self.lo[a], self.box[0][a]), (self.hi[a], self.box[1][a])):
                out[p[:, a] == core, a] = phys
        return out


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

    def __init__(self, spec: "dict | CsgSpec | str", *, info: Optional[dict] = None, threads: int = 0):
        self.spec = parse_spec(spec)
        self.threads = threads  # for building the indicator (a sphere pack's grid); 0: all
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

    def core_frame(self) -> CoreFrame:
        """The shape's own units: the identity map."""
        return CoreFrame.identity(*self.box)

    def core_indicator(self):
        """The indicator in the units of ``core_frame`` (for CSG the same as ``indicator``)."""
        return self.indicator()

    def indicator(self):
        """The C++ indicator (built once, then cached; thread-safe to evaluate)."""
        if self._indicator is None:
            from . import _core
            p = self._program
            try:
                self._indicator = _core.CsgIndicator(p.ops, p.params, p.pack_centers, p.pack_radii,
                                                     threads=self.threads)
            except ValueError as e:  # the core's own checks; the models should catch all first
                raise InputError(str(e), field="shape") from None
        return self._indicator

    def default_sizes(self) -> tuple[float, float]:
        """(h_max, h_min): 1/8 of the box's largest extent, and h_max / 8 (mesher.sizing)."""
        lo, hi = self.box
        return default_sizes([h - l for l, h in zip(lo, hi)], None)

    def with_box(self, lo: Sequence[float], hi: Sequence[float], fill: Any = None) -> "CsgDomain":
        """The same shape in another box (``fill`` is ignored: outside the shape is outside)."""
        lo_t, hi_t = _triple(lo, "box.min"), _triple(hi, "box.max")
        data = {"box": {"min": lo_t, "max": hi_t}, "shape": self.spec.shape}
        try:
            spec = CsgSpec.model_validate(data)
        except Exception as e:  # an empty box
            raise InputError(str(e).splitlines()[-1].strip(), field="box") from None
        return CsgDomain(spec, info=dict(self.info), threads=self.threads)

    def __repr__(self) -> str:
        return f"CsgDomain(box={self.box}, ops={self.info['csg_ops']})"


# --- voxel volumes -----------------------------------------------------------------------------

@dataclass(frozen=True)
class WorldTransform:
    """The map from voxel space to a file's world (scanner) space:
    ``world = pivot + direction @ (voxel - pivot)``.

    ``direction``'s columns are the world vectors of the array's x, y and z axes per unit length
    of voxel space (unit vectors, unless the header shears or scales them); ``pivot`` is the
    first voxel's centre, the same point in both spaces (a header's translation). The map is
    affine, so a mesh stays a mesh: straight edges, box faces on the mapped planes, volumes
    times ``|det|``; a map with a negative determinant (a flip) turns every tet inside out, so
    ``apply`` also swaps two nodes of each tet and face."""

    direction: tuple
    pivot: Triple

    @classmethod
    def from_info(cls, world: Optional[dict]) -> "Optional[WorldTransform]":
        if not world:
            return None
        return cls(tuple(tuple(float(v) for v in row) for row in world["direction"]),
                   tuple(float(v) for v in world["pivot"]))  # type: ignore[arg-type]

    @property
    def matrix(self) -> np.ndarray:
        return np.asarray(self.direction, dtype=np.float64).reshape(3, 3)

    @property
    def det(self) -> float:
        return float(np.linalg.det(self.matrix))

    def points(self, p: np.ndarray) -> np.ndarray:
        """Voxel-space points (N, 3) in world space (a new array)."""
        c = np.asarray(self.pivot, dtype=np.float64)
        return (np.asarray(p, dtype=np.float64) - c) @ self.matrix.T + c

    def apply(self, mesh) -> None:
        """Maps a mesh made in voxel space into world space, in place, keeping its tets
        positively oriented and its faces outward."""
        mesh.points = np.ascontiguousarray(self.points(mesh.points))
        if self.det < 0:
            mesh.tets[:, [1, 2]] = mesh.tets[:, [2, 1]]
            mesh.faces[:, [1, 2]] = mesh.faces[:, [2, 1]]
        mesh.info["world"] = self.describe()

    def describe(self) -> dict:
        return {"direction": [list(r) for r in self.direction], "pivot": list(self.pivot),
                "det": self.det}


RuleKind = Literal["bool", "threshold", "interval", "labels", "level_set"]


@dataclass(frozen=True)
class InsideRule:
    """Which voxels are the object (docs/design.md §3, paper §1 formalisms 1-4).

    * ``bool``: inside where the interpolated value >= 0.5 (boolean or 0/1 arrays);
    * ``threshold`` with ``phase='above'`` (inside where v >= threshold) or ``'below'``
      (v <= threshold); ``threshold='otsu'`` picks Otsu's threshold of the array;
    * ``interval``: inside where lo <= v <= hi (interval volume);
    * ``labels``: inside where the nearest voxel's label is one of ``labels`` (segmented image,
      not interpolated);
    * ``level_set``: inside where the interpolated value <= 0 (signed distance); NaN refused.
    """

    kind: RuleKind = "bool"
    threshold: Optional[Union[float, str]] = None
    phase: Optional[Literal["above", "below"]] = None
    lo: Optional[float] = None
    hi: Optional[float] = None
    labels: Optional[tuple] = None

    @classmethod
    def from_options(cls, options: Any, dtype: Any = None) -> "InsideRule":
        """The rule named by a ``MeshOptions`` (threshold/phase, interval, labels, level_set);
        with none given, boolean arrays are inside where true and other arrays need a rule."""
        if getattr(options, "threshold", None) is not None:
            return cls("threshold", threshold=options.threshold, phase=options.phase)
        if getattr(options, "interval", None) is not None:
            lo, hi = options.interval
            return cls("interval", lo=lo, hi=hi)
        if getattr(options, "labels", None) is not None:
            return cls("labels", labels=tuple(options.labels))
        if getattr(options, "level_set", False):
            return cls("level_set")
        if dtype is not None and np.dtype(dtype) != np.bool_:
            raise InputError(f"a {np.dtype(dtype).name} volume needs an inside rule: threshold "
                             "(with phase), interval, labels or level_set", field="threshold")
        return cls("bool")

    def describe(self) -> dict:
        d: dict = {"kind": self.kind}
        for k in ("threshold", "phase", "lo", "hi", "labels"):
            v = getattr(self, k)
            if v is not None:
                d[k] = list(v) if isinstance(v, tuple) else v
        return d


def resolve_inside_rule(array: np.ndarray, rule: InsideRule,
                        info: Optional[dict] = None) -> InsideRule:
    """The one resolver of inside rules, for the file readers (``mesher.io.volume.choose_rule``)
    and for ``VoxelDomain``: checks the rule, turns ``threshold='otsu'`` into a number and moves
    threshold and interval bounds on integer data to the half-integer that classifies every voxel
    the same way (the surface then never passes through a voxel centre; the voxel fraction is
    unchanged). Idempotent, so a resolved rule passes through unchanged. Records Otsu's value as
    ``info['threshold_otsu']``.

    Otsu's threshold t splits the voxels into his two classes, v <= t and v > t (scikit-image's
    ``threshold_otsu``): phase ``below`` is the first, ``above`` the second."""
    info = info if info is not None else {}
    integer = np.dtype(array.dtype).kind in "iu"
    k = rule.kind
    if k in ("bool", "level_set"):
        return InsideRule(k)
    if k == "threshold":
        t, phase = rule.threshold, rule.phase
        if t is None:
            raise InputError("the threshold rule needs a threshold", field="threshold")
        if phase not in ("above", "below"):
            raise InputError("the threshold rule needs phase 'above' or 'below'", field="phase")
        otsu = isinstance(t, str)
        if otsu:
            if t != "otsu":
                raise InputError(f"must be a number or 'otsu', got {t!r}", field="threshold")
            t = otsu_threshold(array)
            info["threshold_otsu"] = t
        t = float(t)
        if not np.isfinite(t):
            raise InputError("must be finite", field="threshold")
        if integer:  # the half-integer between the last voxel value out and the first in
            t = math.floor(t) + 0.5 if phase == "below" or otsu else math.ceil(t) - 0.5
        elif otsu and phase == "above":  # v > t as v >= the next double
            t = float(np.nextafter(t, np.inf))
        return InsideRule("threshold", threshold=t, phase=phase)
    if k == "interval":
        if rule.lo is None or rule.hi is None:
            raise InputError("the interval rule needs lo and hi", field="interval")
        lo, hi = float(rule.lo), float(rule.hi)
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
            raise InputError(f"needs finite lo <= hi, got {rule.lo} .. {rule.hi}",
                             field="interval")
        if integer:
            lo, hi = math.ceil(lo) - 0.5, math.floor(hi) + 0.5
            if lo > hi:
                raise InputError(f"no integer lies in the interval ({rule.lo}, {rule.hi})",
                                 field="interval")
        return InsideRule("interval", lo=lo, hi=hi)
    if k == "labels":
        if not rule.labels:
            raise InputError("give at least one label", field="labels")
        return InsideRule("labels", labels=tuple(float(x) for x in sorted(set(rule.labels))))
    raise InputError(f"unknown inside rule {k!r}", field="rule")


def otsu_threshold(a: np.ndarray) -> float:
    """Otsu's threshold of the voxel values (scikit-image)."""
    from skimage.filters import threshold_otsu

    if a.min() == a.max():
        raise InputError("Otsu's threshold needs at least two grey values (the volume is "
                         f"constant {a.min()})", field="threshold")
    return float(threshold_otsu(a))


_SUPPORTED = {np.dtype(t) for t in ("uint8", "int8", "uint16", "int16", "uint32", "int32",
                                     "uint64", "int64", "float32", "float64")}


def _core_array(array: Any) -> np.ndarray:
    """The array as the core reads it, without a copy when dtype and byte order allow."""
    if not isinstance(array, np.ndarray):
        try:
            array = np.asarray(array)
        except Exception:
            raise InputError("must be a numeric 3-D array", field="array") from None
    if array.ndim != 3:
        raise InputError(f"must be 3-D [z, y, x], got {array.ndim}-D shape {array.shape}",
                         field="array")
    if min(array.shape) < 1:
        raise InputError(f"has an empty axis: shape {array.shape}", field="array")
    dt = array.dtype
    if dt == np.bool_:
        return array.view(np.uint8)
    if dt.kind not in "uif" or dt.fields is not None:
        raise InputError(f"unsupported dtype {dt} (use bool, integers, float32 or float64)",
                         field="array")
    if dt.kind == "f" and dt.itemsize < 4:
        return array.astype(np.float32)
    if not dt.isnative:
        return array.astype(dt.newbyteorder("="))
    if dt not in _SUPPORTED:
        raise InputError(f"unsupported dtype {dt}", field="array")
    return array


class VoxelDomain:
    """A voxel volume [z, y, x] with spacing (sx, sy, sz), origin (x, y, z) and an inside rule.

    The default box is the array extent [origin, origin + (nx, ny, nz) s]; ``box=`` sets
    another one (the meshed region is object ∩ box). The array is not copied (booleans are
    viewed as uint8); keep it unchanged while the domain lives. ``world``: the map of the
    finished mesh into the file's world space (None: the mesh stays in voxel space)."""

    kind = "volume"

    def __init__(self, array: Any, spacing: Sequence[float] = (1.0, 1.0, 1.0),
                 origin: Sequence[float] = (0.0, 0.0, 0.0), rule: Optional[InsideRule] = None,
                 *, box: Optional[tuple] = None, info: Optional[dict] = None, threads: int = 0,
                 world: Optional[WorldTransform] = None):
        raw = array if isinstance(array, np.ndarray) else None
        self.array = _core_array(array)
        self.source_dtype = (raw.dtype if raw is not None else self.array.dtype)
        self.spacing = _triple(spacing, "spacing", positive=True)
        self.origin = _triple(origin, "origin")
        self._rule_info: dict = {}
        self.rule = self._resolve(rule if rule is not None else
                                  InsideRule.from_options(None, self.source_dtype))
        nz, ny, nx = self.array.shape
        extent_hi = tuple(o + n * s for o, n, s in zip(self.origin, (nx, ny, nz), self.spacing))
        if box is None:
            self._box = (self.origin, extent_hi)
        else:
            lo, hi = _triple(box[0], "box.min"), _triple(box[1], "box.max")
            if not all(a < b for a, b in zip(lo, hi)):
                raise InputError(f"empty or inverted box {lo} .. {hi}", field="box")
            self._box = (lo, hi)
        self.info: dict = dict(info or {})
        self.info.setdefault("input_kind", "volume")
        self.info.update(shape=list(self.array.shape), dtype=str(self.source_dtype),
                         spacing=list(self.spacing), origin=list(self.origin),
                         inside_rule=self.rule.describe())
        self.threads = threads  # for building the indicator (the pyramid of blocks); 0: all
        self.world = world  # where generate() puts the mesh; None: it stays in voxel space
        if world is not None:
            self.info["world"] = world.describe()
        self._frame = self._core_frame(box is None)
        self._core_indicator = self._build(self._core_spacing, (0.0, 0.0, 0.0))
        physical = self._core_spacing == self.spacing and not any(self.origin)
        self._indicator = self._core_indicator if physical else None

    # -- rule ----------------------------------------------------------------------------------
    def _resolve(self, rule: InsideRule) -> InsideRule:
        return resolve_inside_rule(self.array, rule, self._rule_info)

    def _core_frame(self, whole_array: bool) -> CoreFrame:
        """Voxel units from the first voxel's corner: the smallest spacing is 1 (the others
        their ratio to it), the array's extent is (nx, ny, nz) times that exactly."""
        unit = self.voxel_size
        self._core_spacing = tuple(unit_grid(s / unit) for s in self.spacing)
        nz, ny, nx = self.array.shape
        if whole_array:
            lo = (0.0, 0.0, 0.0)
            hi = tuple(n * s for n, s in zip((nx, ny, nz), self._core_spacing))
        else:
            lo, hi = (tuple(unit_grid((b - o) / unit) for b, o in zip(c, self.origin))
                      for c in self._box)
        return CoreFrame(unit, self.origin, lo, hi, self._box)  # type: ignore[arg-type]

    def _build(self, spacing, origin):
        from . import _core
        r = self.rule
        kw: dict = {}
        if r.kind == "threshold":
            name = r.phase
            kw["threshold"] = r.threshold
        elif r.kind == "interval":
            name = "interval"
            kw.update(lo=r.lo, hi=r.hi)
        elif r.kind == "labels":
            name = "labels"
            kw["labels"] = list(r.labels)
        else:
            name = r.kind
        try:
            ind = _core.VoxelIndicator(self.array, spacing, origin, name,
                                       threads=self.threads, **kw)
        except ValueError as e:
            msg = str(e)
            field = "array" if "NaN" in msg or "dtype" in msg else "rule"
            raise InputError(msg.replace("voxel array: ", ""), field=field) from None
        self.info.update(self._rule_info)
        return ind

    # -- domain interface -----------------------------------------------------------------------
    @property
    def box(self) -> tuple[Triple, Triple]:
        return self._box

    @property
    def voxel_size(self) -> float:
        return float(min(self.spacing))

    def indicator(self):
        """The C++ indicator in physical units (built once; keeps the array alive; thread-safe
        to evaluate)."""
        if self._indicator is None:
            self._indicator = self._build(self.spacing, self.origin)
        return self._indicator

    def core_frame(self) -> CoreFrame:
        """The voxel units the core meshes in (docs/design.md §6)."""
        return self._frame

    def core_indicator(self):
        """The indicator in the units of ``core_frame``."""
        return self._core_indicator

    def default_sizes(self) -> tuple[float, float]:
        """(h_max, h_min) = (8 voxels, 1 voxel), with the smallest spacing as the voxel
        (mesher.sizing)."""
        lo, hi = self.box
        return default_sizes([h - l for l, h in zip(lo, hi)], self.voxel_size)

    def inside_voxels(self) -> np.ndarray:
        """Boolean [z, y, x]: the voxels whose centre value is inside under the rule."""
        return self.inside_values(self.array)

    def voxel_fraction(self) -> float:
        """Fraction of the voxels inside under the rule (the volume a mesh should match)."""
        return float(np.count_nonzero(self.inside_voxels())) / self.array.size

    def fill_value(self, phase: Literal["inside", "outside"] = "outside") -> float:
        """A value of the array's dtype that is ``phase`` under the rule, far from the surface,
        used to pad the array (the channel set-up's sections).

        outside: bool 0; threshold above: the dtype's minimum (floats: below the data and t);
        below: the maximum; interval: a value beyond it; labels: the smallest non-negative
        integer not a label; level set: above the data's maximum (and > 0).
        inside: bool 1; threshold above: the dtype's maximum (floats: above the data and t);
        below: the minimum; interval: its middle (integers: the integer nearest it); labels:
        the smallest label; level set: below the data's minimum (and < 0)."""
        a, r = self.array, self.rule
        dt = a.dtype
        info = np.iinfo(dt) if dt.kind in "iu" else None
        inside = phase == "inside"
        if r.kind == "bool":
            return 1.0 if inside else 0.0
        if r.kind == "threshold":
            high = (r.phase == "above") == inside  # the fill lies above the threshold
            if high:
                v = float(info.max) if info else max(float(a.max()), r.threshold) + 1.0
            else:
                v = float(info.min) if info else min(float(a.min()), r.threshold) - 1.0
        elif r.kind == "interval":
            if inside:
                v = (r.lo + r.hi) / 2.0
                if info:
                    v = float(min(max(round(v), np.ceil(r.lo)), np.floor(r.hi)))
            elif info:
                v = float(info.min) if info.min < r.lo else float(info.max)
            else:
                v = r.lo - max(1.0, r.hi - r.lo)
        elif r.kind == "labels":
            labels = set(r.labels)
            v = (min(labels) if inside else
                 float(next(i for i in range(len(labels) + 1) if float(i) not in labels)))
        else:
            v = min(float(a.min()), 0.0) - 1.0 if inside else max(float(a.max()), 0.0) + 1.0
        representable = info is None or (v == int(v) and info.min <= v <= info.max)
        if not representable or bool(self.inside_values(np.asarray([v]))[0]) != inside:
            raise InputError(f"no {dt} value is {phase} the object under rule "
                             f"{r.describe()}: give a fill value", field="fill")
        return float(v)

    def inside_values(self, v: np.ndarray) -> np.ndarray:
        """The rule applied to values (as at voxel centres)."""
        r = self.rule
        if r.kind == "bool":
            return v >= 0.5
        if r.kind == "threshold":
            return v >= r.threshold if r.phase == "above" else v <= r.threshold
        if r.kind == "interval":
            return (v >= r.lo) & (v <= r.hi)
        if r.kind == "labels":
            return np.isin(v, np.asarray(r.labels))
        return v <= 0

    def with_box(self, lo: Sequence[float], hi: Sequence[float],
                 fill: Optional[float] = None) -> "VoxelDomain":
        """This volume in the box [lo, hi]: where the box leaves the array, the array is padded
        with ``fill`` (default ``fill_value("outside")``) by whole voxels, so that the padded
        array covers the box."""
        lo_t, hi_t = _triple(lo, "box.min"), _triple(hi, "box.max")
        if not all(a < b for a, b in zip(lo_t, hi_t)):
            raise InputError(f"empty or inverted box {lo_t} .. {hi_t}", field="box")
        nz, ny, nx = self.array.shape
        n = (nx, ny, nz)
        pad_lo, pad_hi = [], []
        for a in range(3):
            s, o = self.spacing[a], self.origin[a]
            pad_lo.append(max(0, int(np.ceil((o - lo_t[a]) / s - 1e-9))))
            pad_hi.append(max(0, int(np.ceil((hi_t[a] - (o + n[a] * s)) / s - 1e-9))))
        if fill is None:
            fill = self.fill_value("outside")
        dt = self.array.dtype
        if dt.kind in "iu":
            info = np.iinfo(dt)
            if not (float(fill) == int(fill) and info.min <= fill <= info.max):
                raise InputError(f"fill {fill} is not a {dt} value", field="fill")
        widths = [(pad_lo[2], pad_hi[2]), (pad_lo[1], pad_hi[1]), (pad_lo[0], pad_hi[0])]
        arr = self.array
        if any(w != (0, 0) for w in widths):
            arr = np.pad(self.array, widths, mode="constant", constant_values=dt.type(fill))
        origin = tuple(self.origin[a] - pad_lo[a] * self.spacing[a] for a in range(3))
        info = dict(self.info)
        info["padding_voxels"] = {"lo_xyz": pad_lo, "hi_xyz": pad_hi, "fill": float(fill)}
        src = arr.view(np.bool_) if self.source_dtype == np.bool_ else arr
        return VoxelDomain(src, self.spacing, origin, self.rule, box=(lo_t, hi_t), info=info,
                           threads=self.threads, world=self.world)

    def __repr__(self) -> str:
        return (f"VoxelDomain(shape={self.array.shape}, dtype={self.source_dtype}, "
                f"spacing={self.spacing}, rule={self.rule.describe()})")
