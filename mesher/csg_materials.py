"""CSG specs of several materials (docs/labels.md): ``{"box", "materials": [{"name", "shape"},
...], "background": name or null}``. The objects come in priority order: where they overlap,
the earlier one wins; the rest of the box is the background material (named ``background``
unless ``background`` names it), dropped when ``background`` is null. Region ids: 1, 2, ... for
the objects in order, then the background; every material a conforming region, with a patch
per pair of touching materials as for labelled volumes (``mesher.labels``).
"""
from __future__ import annotations

import re
from typing import Optional

from .errors import InputError
from .options import REGION_NAME_PATTERN

#: the background's name unless the spec names it
BACKGROUND = "background"
#: a material's name: a region name (mesher.options)
NAME = re.compile(REGION_NAME_PATTERN)


class CsgMaterialsDomain:
    """The objects of a materials spec, each a ``CsgDomain`` of the spec's box."""

    kind = "csg"

    def __init__(self, spec: dict, *, threads: int = 0, info: Optional[dict] = None):
        from .domain import CsgDomain

        if not isinstance(spec, dict) or not isinstance(spec.get("materials"), list) or not spec["materials"]:
            raise InputError("materials: give a list of {name, shape}", field="materials")
        unknown = sorted(set(spec) - {"box", "materials", "background"})
        if unknown:
            raise InputError(f"{unknown[0]}: is not a field of a materials spec (box, materials, "
                             "background)", field=unknown[0])
        names, self.objects = [], []
        for i, m in enumerate(spec["materials"]):
            if not isinstance(m, dict) or set(m) != {"name", "shape"}:
                raise InputError(f"materials[{i}]: give exactly name and shape", field=f"materials.{i}")
            names.append(m["name"])
            self.objects.append(CsgDomain({"box": spec.get("box"), "shape": m["shape"]}, threads=threads))
        background = spec.get("background", BACKGROUND)
        self.keep_background = background is not None
        names.append(background if background is not None else BACKGROUND)
        for n in names:
            if not isinstance(n, str) or not NAME.fullmatch(n):
                raise InputError(f"material name {n!r}: 1 to 64 letters, digits, _ or -, starting "
                                 "with a letter", field="materials")
        if len(set(names)) != len(names):
            raise InputError("the material names must differ", field="materials")
        self.names = {i + 1: n for i, n in enumerate(names)}  # region id -> name
        self.info = dict(info or {})
        self.info.update(input_kind="csg", materials=names)
        self.world = None

    @property
    def box(self):
        return self.objects[0].box

    @property
    def voxel_size(self) -> None:
        return None

    def default_sizes(self) -> tuple[float, float]:
        return self.objects[0].default_sizes()


__all__ = ["CsgMaterialsDomain", "BACKGROUND"]
