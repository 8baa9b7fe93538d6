"""The CSG grammar of docs/design.md §3 as pydantic v2 models, and its compiler to the flat program that
the C++ core evaluates per point (``mesher/src/core/indicator/csg.hpp``).

A spec is ``{"box": {"min": [x, y, z], "max": [x, y, z]}, "shape": node}``; every node is an object
with exactly one key naming its kind:

* primitives: ``sphere {center, radius}``, ``box {min, max}``, ``cylinder {p0, p1, radius}``
  (finite, capped), ``cone {p0, p1, r0, r1}`` (capped frustum; one radius may be 0),
  ``torus {center, axis, major, minor}``, ``ellipsoid {center, radii}``, ``halfspace {point,
  normal}`` (inside where ``(x - point) . normal <= 0``: the normal points out of the solid),
  ``spheres {centers: [[x, y, z], ...], radii: [...] | r}`` (a pack, spatially indexed);
* operations: ``union [..]``, ``intersection [..]``, ``difference [first, ...rest]`` (first minus
  the union of the rest), ``complement node``, ``transform {translate, rotate: {axis,
  angle_deg}, scale, shape}``: the shape is scaled about the origin (a number or one factor per
  axis), then rotated about the axis through the origin (right-handed, degrees), then translated.

The domain box (top-level ``box``) is required; the meshed region is (shape ∩ box).

``python -m mesher.csg`` prints the JSON Schema (checked in as ``openapi/csg.schema.json``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal, Optional, Union

import numpy as np
from pydantic import (BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError,
                      field_serializer, field_validator, model_validator)
from pydantic.json_schema import WithJsonSchema

from .errors import InputError

#: Deepest nesting of nodes a spec may have (the top-level shape is depth 1).
MAX_DEPTH = 64
#: Most nodes (primitives and operations, a sphere pack counts as one) in one spec.
MAX_NODES = 10_000
#: Most spheres in all packs of one spec together.
MAX_PACK_SPHERES = 1_000_000

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Point = tuple[Finite, Finite, Finite]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _nonzero(v: Point, what: str) -> Point:
    if not any(c != 0 for c in v):
        raise ValueError(f"{what} must not be the zero vector")
    return v


# --- primitives --------------------------------------------------------------------------------

class Sphere(_Model):
    """Ball of the given radius."""

    center: Point
    radius: Positive


class Box(_Model):
    """Axis-aligned box [min, max]; min < max on every axis."""

    min: Point
    max: Point

    @model_validator(mode="after")
    def _ordered(self) -> "Box":
        for a, (lo, hi) in enumerate(zip(self.min, self.max)):
            if not lo < hi:
                raise ValueError(f"empty or inverted box: min[{a}] = {lo} must be < max[{a}] = {hi}")
        return self


class Cylinder(_Model):
    """Finite cylinder with flat caps, axis from p0 to p1."""

    p0: Point
    p1: Point
    radius: Positive

    @model_validator(mode="after")
    def _axis(self) -> "Cylinder":
        if tuple(self.p0) == tuple(self.p1):
            raise ValueError("p0 and p1 must differ")
        return self


class Cone(_Model):
    """Cone frustum with flat caps: radius r0 at p0, r1 at p1 (one of them may be 0)."""

    p0: Point
    p1: Point
    r0: NonNegative
    r1: NonNegative

    @model_validator(mode="after")
    def _shape(self) -> "Cone":
        if tuple(self.p0) == tuple(self.p1):
            raise ValueError("p0 and p1 must differ")
        if self.r0 == 0 and self.r1 == 0:
            raise ValueError("r0 and r1 must not both be 0")
        return self


class Torus(_Model):
    """Torus around the axis through center: major = radius of the centre circle, minor =
    radius of the tube."""

    center: Point
    axis: Point
    major: Positive
    minor: Positive

    @field_validator("axis")
    @classmethod
    def _axis(cls, v: Point) -> Point:
        return _nonzero(v, "axis")


class Ellipsoid(_Model):
    """Axis-aligned ellipsoid with semi-axes radii (use transform to turn it)."""

    center: Point
    radii: tuple[Positive, Positive, Positive]


class Halfspace(_Model):
    """The half space (x - point) . normal <= 0: the normal points out of the solid."""

    point: Point
    normal: Point

    @field_validator("normal")
    @classmethod
    def _normal(cls, v: Point) -> Point:
        return _nonzero(v, "normal")


_CENTERS_SCHEMA = {"type": "array", "items": {"type": "array", "items": {"type": "number"},
                                              "minItems": 3, "maxItems": 3},
                   "minItems": 1, "maxItems": MAX_PACK_SPHERES}
_RADII_SCHEMA = {"anyOf": [{"type": "number", "exclusiveMinimum": 0},
                           {"type": "array", "items": {"type": "number", "exclusiveMinimum": 0},
                            "minItems": 1, "maxItems": MAX_PACK_SPHERES}]}


class Spheres(_Model):
    """A pack of spheres (e.g. a packed bed): centers n by 3, radii n numbers or one for all.
    Validated with numpy, not per element, so that a million spheres validate quickly."""

    model_config = ConfigDict(extra="forbid", frozen=True, arbitrary_types_allowed=True)

    centers: Annotated[Any, WithJsonSchema(_CENTERS_SCHEMA)]
    radii: Annotated[Any, WithJsonSchema(_RADII_SCHEMA)]

    @field_validator("centers", mode="before")
    @classmethod
    def _centers(cls, v: Any) -> np.ndarray:
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("must be a list of [x, y, z] numbers") from None
        if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 1:
            raise ValueError("must be a non-empty list of [x, y, z] numbers")
        if a.shape[0] > MAX_PACK_SPHERES:
            raise ValueError(f"at most {MAX_PACK_SPHERES} spheres")
        if not np.isfinite(a).all():
            raise ValueError("must be finite numbers")
        a = np.ascontiguousarray(a)
        a.flags.writeable = False
        return a

    @field_validator("radii", mode="before")
    @classmethod
    def _radii(cls, v: Any) -> np.ndarray:
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("must be a number or a list of numbers") from None
        if a.ndim > 1 or a.size < 1:
            raise ValueError("must be a number or a non-empty list of numbers")
        if not (np.isfinite(a).all() and (a > 0).all()):
            raise ValueError("must be > 0")
        a = np.ascontiguousarray(np.atleast_1d(a))
        a.flags.writeable = False
        return a

    @model_validator(mode="after")
    def _lengths(self) -> "Spheres":
        n = self.centers.shape[0]
        if self.radii.shape[0] not in (1, n):
            raise ValueError(f"radii: {self.radii.shape[0]} radii for {n} centers")
        return self

    @field_serializer("centers", "radii")
    def _as_lists(self, v: np.ndarray) -> list:
        return v.tolist()

    def radii_full(self) -> np.ndarray:
        n = self.centers.shape[0]
        return np.ascontiguousarray(np.broadcast_to(self.radii, (n,)), dtype=np.float64)


class Rotate(_Model):
    """Right-handed rotation by angle_deg degrees about axis (through the origin)."""

    axis: Point
    angle_deg: Finite

    @field_validator("axis")
    @classmethod
    def _axis(cls, v: Point) -> Point:
        return _nonzero(v, "axis")


class Transform(_Model):
    """shape scaled about the origin (one factor or one per axis), then rotated, then
    translated."""

    translate: Point = (0.0, 0.0, 0.0)
    rotate: Optional[Rotate] = None
    scale: Union[Positive, tuple[Positive, Positive, Positive]] = 1.0
    shape: "Node"


# --- nodes: one key naming the kind ------------------------------------------------------------

class SphereNode(_Model):
    sphere: Sphere


class BoxNode(_Model):
    box: Box


class CylinderNode(_Model):
    cylinder: Cylinder


class ConeNode(_Model):
    cone: Cone


class TorusNode(_Model):
    torus: Torus


class EllipsoidNode(_Model):
    ellipsoid: Ellipsoid


class HalfspaceNode(_Model):
    halfspace: Halfspace


class SpheresNode(_Model):
    spheres: Spheres


class UnionNode(_Model):
    """Points in any of the shapes."""

    union: list["Node"] = Field(min_length=1)


class IntersectionNode(_Model):
    """Points in all of the shapes."""

    intersection: list["Node"] = Field(min_length=1)


class DifferenceNode(_Model):
    """Points in the first shape and in none of the others."""

    difference: list["Node"] = Field(min_length=1)


class ComplementNode(_Model):
    """Points not in the shape (within the domain box)."""

    complement: "Node"


class TransformNode(_Model):
    transform: Transform


NODE_KINDS: dict[str, type[_Model]] = {
    "sphere": SphereNode, "box": BoxNode, "cylinder": CylinderNode, "cone": ConeNode,
    "torus": TorusNode, "ellipsoid": EllipsoidNode, "halfspace": HalfspaceNode,
    "spheres": SpheresNode, "union": UnionNode, "intersection": IntersectionNode,
    "difference": DifferenceNode, "complement": ComplementNode, "transform": TransformNode,
}
_OPERATIONS = ("union", "intersection", "difference", "complement", "transform")


def _node_kind(v: Any) -> Optional[str]:
    if isinstance(v, dict):
        if len(v) == 1:
            k = next(iter(v))
            return k if k in NODE_KINDS else None
        return None
    for k in NODE_KINDS:
        if isinstance(v, NODE_KINDS[k]):
            return k
    return None


Node = Annotated[
    Union[tuple(Annotated[m, Tag(k)] for k, m in NODE_KINDS.items())],  # type: ignore[misc]
    Discriminator(
        _node_kind, custom_error_type="unknown_node",
        custom_error_message="a node is an object with exactly one key, one of: "
        + ", ".join(NODE_KINDS)),
]

for _m in (Transform, UnionNode, IntersectionNode, DifferenceNode, ComplementNode, TransformNode):
    _m.model_rebuild()


class CsgSpec(_Model):
    """A CSG spec: the domain box and the shape in it."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, title="bccmesh CSG spec",
        json_schema_extra={"examples": [{
            "box": {"min": [0, 0, 0], "max": [1, 1, 1]},
            "shape": {"difference": [
                {"box": {"min": [0.1, 0.1, 0.1], "max": [0.9, 0.9, 0.9]}},
                {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}]}}]})

    box: Box
    shape: Node


# --- validation with JSON paths ----------------------------------------------------------------

def _path(loc: tuple) -> str:
    out = ""
    prev = None
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            # the discriminator inserts the tag before the node's own key: keep one of them
            if part in NODE_KINDS and prev == part:
                prev = None
                continue
            if prev in NODE_KINDS and part == prev:
                continue
            out += ("." if out else "") + str(part)
        prev = part
    return out


def _message(err: dict) -> str:
    ctx = err.get("ctx") or {}
    t = err.get("type")
    if t == "greater_than":
        return f"must be > {ctx.get('gt'):g}"
    if t == "greater_than_equal":
        return f"must be >= {ctx.get('ge'):g}"
    if t == "missing":
        return "is required"
    if t == "extra_forbidden":
        return "is not a known field"
    if t == "unknown_node":
        inp = err.get("input")
        keys = list(inp)[:4] if isinstance(inp, dict) else type(inp).__name__
        return f"unknown CSG node {keys}: {err['msg']}"
    msg = str(err.get("msg", "invalid"))
    return msg[len("Value error, "):] if msg.startswith("Value error, ") else msg


def _check_size(spec: Any) -> None:
    """Depth and node-count bounds, checked on the raw JSON before pydantic recurses into it."""
    if not isinstance(spec, dict) or "shape" not in spec:
        return  # pydantic reports the missing pieces
    stack = [(spec["shape"], "shape", 1)]
    nodes = 0
    spheres = 0
    while stack:
        node, path, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise InputError(f"the CSG tree is deeper than {MAX_DEPTH} levels", field=path)
        nodes += 1
        if nodes > MAX_NODES:
            raise InputError(f"more than {MAX_NODES} CSG nodes", field=path)
        if not isinstance(node, dict) or len(node) != 1:
            continue
        (kind, body), = node.items()
        sub = f"{path}.{kind}"
        if kind in ("union", "intersection", "difference") and isinstance(body, list):
            stack.extend((c, f"{sub}[{i}]", depth + 1) for i, c in enumerate(body))
        elif kind == "complement":
            stack.append((body, sub, depth + 1))
        elif kind == "transform" and isinstance(body, dict) and "shape" in body:
            stack.append((body["shape"], f"{sub}.shape", depth + 1))
        elif kind == "spheres" and isinstance(body, dict):
            c = body.get("centers")
            spheres += len(c) if isinstance(c, (list, tuple, np.ndarray)) else 0
            if spheres > MAX_PACK_SPHERES:
                raise InputError(f"more than {MAX_PACK_SPHERES} spheres in all packs",
                                 field=f"{sub}.centers")


def parse_spec(spec: "dict | CsgSpec | str") -> CsgSpec:
    """Validates a spec (a dict, a JSON text or a CsgSpec). Raises InputError naming the JSON
    path of the first offending field, e.g. ``shape.difference[1].sphere.radius: must be > 0``."""
    if isinstance(spec, CsgSpec):
        return spec
    if isinstance(spec, (str, bytes)):
        try:
            spec = json.loads(spec)
        except json.JSONDecodeError as e:
            raise InputError(f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}") from None
    if not isinstance(spec, dict):
        raise InputError("a CSG spec is a JSON object with 'box' and 'shape'")
    _check_size(spec)
    try:
        return CsgSpec.model_validate(spec)
    except ValidationError as e:
        errs = e.errors(include_url=False)
        # an unknown node makes pydantic report every alternative; the node itself is the news
        first = next((x for x in errs if x.get("type") == "unknown_node"), errs[0])
        path = _path(tuple(first["loc"])) or "spec"
        raise InputError(_message(first), field=path) from None


def json_schema() -> dict:
    """The JSON Schema of a CSG spec (draft 2020-12), generated from the models."""
    schema = CsgSpec.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = "https://bccmesh.example/schemas/csg.schema.json"
    return schema


# --- compiler ----------------------------------------------------------------------------------

# Opcodes: keep equal to enum CsgOp in mesher/src/core/indicator/csg.hpp.
OP = dict(sphere=1, box=2, cylinder=3, cone=4, torus=5, ellipsoid=6, halfspace=7, spheres=8,
          empty=9, min=20, max=21, maxneg=22, neg=23, xform_push=30, xform_pop=31,
          union_group=40)
#: Unions of at least this many children are evaluated through a bounding volume hierarchy.
GROUP_MIN_CHILDREN = 8
#: Unbounded coordinates of a bounding box, as the core reads them.
UNBOUNDED = 1e300

_INF_BOX = (np.full(3, -np.inf), np.full(3, np.inf))


def bounds(n: _Model) -> tuple[np.ndarray, np.ndarray]:
    """A bounding box (lo, hi) of a node's solid, +-inf where it is unbounded."""
    if isinstance(n, SphereNode):
        c = np.asarray(n.sphere.center, dtype=float)
        return c - n.sphere.radius, c + n.sphere.radius
    if isinstance(n, BoxNode):
        return np.asarray(n.box.min, dtype=float), np.asarray(n.box.max, dtype=float)
    if isinstance(n, (CylinderNode, ConeNode)):
        g = n.cylinder if isinstance(n, CylinderNode) else n.cone
        r = g.radius if isinstance(n, CylinderNode) else max(g.r0, g.r1)
        p = np.array([g.p0, g.p1], dtype=float)
        return p.min(axis=0) - r, p.max(axis=0) + r
    if isinstance(n, TorusNode):
        c = np.asarray(n.torus.center, dtype=float)
        e = n.torus.major + n.torus.minor
        return c - e, c + e
    if isinstance(n, EllipsoidNode):
        c, r = np.asarray(n.ellipsoid.center, dtype=float), np.asarray(n.ellipsoid.radii, dtype=float)
        return c - r, c + r
    if isinstance(n, SpheresNode):
        c, r = n.spheres.centers, n.spheres.radii_full()[:, None]
        return (c - r).min(axis=0), (c + r).max(axis=0)
    if isinstance(n, UnionNode):
        bs = [bounds(c) for c in n.union]
        return np.min([b[0] for b in bs], axis=0), np.max([b[1] for b in bs], axis=0)
    if isinstance(n, IntersectionNode):
        bs = [bounds(c) for c in n.intersection]
        return np.max([b[0] for b in bs], axis=0), np.min([b[1] for b in bs], axis=0)
    if isinstance(n, DifferenceNode):
        return bounds(n.difference[0])
    if isinstance(n, TransformNode):
        lo, hi = bounds(n.transform.shape)
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            return _INF_BOX
        t = n.transform
        s = np.broadcast_to(np.asarray(t.scale, dtype=float), (3,))
        R = _rotation(t.rotate.axis, t.rotate.angle_deg) if t.rotate else np.eye(3)
        corners = np.array([[(lo, hi)[i >> a & 1][a] for a in range(3)] for i in range(8)])
        x = (corners * s) @ R.T + np.asarray(t.translate, dtype=float)
        return x.min(axis=0), x.max(axis=0)
    return _INF_BOX  # halfspace, complement


@dataclass
class Program:
    """The flat program: ops (n, 2) int64 (opcode, arg), params float64, one (centers (m, 3),
    radii (m,)) per sphere pack. Postfix: operands before their operator."""

    ops: np.ndarray
    params: np.ndarray
    pack_centers: list = field(default_factory=list)
    pack_radii: list = field(default_factory=list)

    @property
    def n_primitives(self) -> int:
        return int(np.count_nonzero(self.ops[:, 0] < 20))


def _rotation(axis: Point, angle_deg: float) -> np.ndarray:
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    t = math.radians(angle_deg)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * (K @ K)


class _Compiler:
    def __init__(self) -> None:
        self.ops: list[tuple[int, int]] = []
        self.params: list[float] = []
        self.centers: list[np.ndarray] = []
        self.radii: list[np.ndarray] = []

    def emit(self, op: str, values: "list[float] | None" = None) -> None:
        off = len(self.params)
        if values is not None:
            self.params.extend(float(v) for v in values)
        self.ops.append((OP[op], off))

    def fold(self, children: list, op: str) -> None:
        self.node(children[0])
        for c in children[1:]:
            self.node(c)
            self.emit(op)

    def group(self, children: list) -> None:
        """A union behind a BVH: the record n, end, per child (begin, end, lo, hi), then the
        children's code one after another."""
        off = len(self.params)
        self.params.extend([0.0] * (2 + 8 * len(children)))
        self.ops.append((OP["union_group"], off))
        self.params[off] = float(len(children))
        for i, c in enumerate(children):
            begin = len(self.ops)
            self.node(c)
            lo, hi = bounds(c)
            lo = np.where(np.isfinite(lo), lo, -UNBOUNDED)
            hi = np.where(np.isfinite(hi), hi, UNBOUNDED)
            rec = off + 2 + 8 * i
            self.params[rec:rec + 8] = [float(begin), float(len(self.ops)), *lo, *hi]
        self.params[off + 1] = float(len(self.ops))

    def node(self, n: _Model) -> None:
        if isinstance(n, SphereNode):
            s = n.sphere
            self.emit("sphere", [*s.center, s.radius])
        elif isinstance(n, BoxNode):
            self.emit("box", [*n.box.min, *n.box.max])
        elif isinstance(n, CylinderNode):
            c = n.cylinder
            self.emit("cylinder", [*c.p0, *c.p1, c.radius])
        elif isinstance(n, ConeNode):
            c = n.cone
            self.emit("cone", [*c.p0, *c.p1, c.r0, c.r1])
        elif isinstance(n, TorusNode):
            t = n.torus
            ax = np.asarray(t.axis, dtype=float)
            self.emit("torus", [*t.center, *(ax / np.linalg.norm(ax)), t.major, t.minor])
        elif isinstance(n, EllipsoidNode):
            e = n.ellipsoid
            self.emit("ellipsoid", [*e.center, *e.radii])
        elif isinstance(n, HalfspaceNode):
            h = n.halfspace
            nv = np.asarray(h.normal, dtype=float)
            self.emit("halfspace", [*h.point, *(nv / np.linalg.norm(nv))])
        elif isinstance(n, SpheresNode):
            self.ops.append((OP["spheres"], len(self.centers)))
            self.centers.append(np.ascontiguousarray(n.spheres.centers, dtype=np.float64))
            self.radii.append(n.spheres.radii_full())
        elif isinstance(n, UnionNode):
            if len(n.union) >= GROUP_MIN_CHILDREN:
                self.group(n.union)
            else:
                self.fold(n.union, "min")
        elif isinstance(n, IntersectionNode):
            self.fold(n.intersection, "max")
        elif isinstance(n, DifferenceNode):
            self.fold(n.difference, "maxneg")
        elif isinstance(n, ComplementNode):
            self.node(n.complement)
            self.emit("neg")
        elif isinstance(n, TransformNode):
            t = n.transform
            s = np.broadcast_to(np.asarray(t.scale, dtype=float), (3,))
            R = _rotation(t.rotate.axis, t.rotate.angle_deg) if t.rotate else np.eye(3)
            # forward x = t + R S u, so u = S^-1 R^T (x - t); the value of the shape in u is a
            # distance bound in u units, and |du| <= |dx| / min(s): times min(s) it stays one in x
            M = np.diag(1.0 / s) @ R.T
            self.emit("xform_push", [*M.ravel(), *t.translate])
            self.node(t.shape)
            self.emit("xform_pop", [float(s.min())])
        else:  # pragma: no cover - the models admit no other node
            raise InputError(f"unknown CSG node {type(n).__name__}")


def compile_spec(spec: "dict | CsgSpec | str") -> Program:
    """Validates the spec and compiles its shape to the flat program of the C++ core."""
    spec = parse_spec(spec)
    c = _Compiler()
    c.node(spec.shape)
    return Program(ops=np.asarray(c.ops, dtype=np.int64).reshape(-1, 2),
                   params=np.asarray(c.params, dtype=np.float64),
                   pack_centers=c.centers, pack_radii=c.radii)


def main() -> None:
    print(json.dumps(json_schema(), indent=2, sort_keys=True))


if __name__ == "__main__":
    main()
