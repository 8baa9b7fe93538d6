"""CSG specs of several materials (docs/labels.md): ``{"box", "materials": [{"name", "shape"},
...], "background": name or null}``. The objects come in priority order: where they overlap,
the earlier one wins; the rest of the box is the background material (named ``background``
unless ``background`` names it), dropped when ``background`` is null. Region ids: 1, 2, ... for
the objects in order, then the background; every material a conforming region, with a patch
per pair of touching materials as for labelled volumes (``mesher.labels``).
"""
from __future__ import annotations

import re
import time
from typing import Optional

import numpy as np

from .errors import Canceled, InputError, LimitError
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


def generate_csg_materials(domain: CsgMaterialsDomain, options, progress=None):
    """Mesh every material of ``domain`` as a conforming region (``mesher.Mesh``, region = id)."""
    from . import _core
    from .api import Mesh, _wrap_progress
    from .labels import BOX_PATCHES, _pair_patches

    t0 = time.perf_counter()
    ids = sorted(domain.names)
    if options.material == "all":
        keep = [i for i in ids if i != ids[-1] or domain.keep_background]
    else:
        missing = sorted(set(options.material) - set(ids))
        if missing:
            raise InputError(f"no material {missing[0]} (the materials are {', '.join(map(str, ids))})",
                             field="material", source="options")
        keep = sorted(set(options.material))
    names = {i: domain.names[i] for i in keep}
    all_names = dict(domain.names)
    clash = sorted(set(all_names.values()) & ({"interface"} | set(BOX_PATCHES.values())))
    if clash:
        raise InputError(f"{clash[0]!r} is also a boundary patch name: choose another",
                         field="materials", source="options")
    lo, hi = (tuple(float(x) for x in c) for c in domain.box)
    inds = [o.indicator() for o in domain.objects]
    try:
        raw = _core.generate_objects(inds, list(lo), list(hi), [i - 1 for i in keep],
                                     options.core_dict(), _wrap_progress(progress))
    except _core.CoreCancelled as exc:
        raise Canceled(str(exc) or "canceled") from None
    except _core.CoreLimitError as exc:
        raise LimitError(str(exc), limit="max_tets", value=options.max_tets or 0) from None
    except _core.CoreInputError as exc:
        raise InputError(str(exc)) from None
    region = (raw["material"] + 1).astype(np.int32)
    face_region = (raw["face_material"] + 1).astype(np.int32)
    fo = raw["face_other"]
    face_other = np.where(fo >= 0, fo + 1, np.iinfo(np.int32).min).astype(np.int32)
    face_patch, patch_names = _pair_patches(face_region, face_other, raw["face_patch"], all_names)
    info = {"core": {str(k): v for k, v in dict(raw.get("info", {})).items()},
            "input": dict(domain.info), "box": {"min": list(lo), "max": list(hi)},
            "resolved_options": options.model_dump(mode="json"),
            "materials": {"names": {str(k): v for k, v in all_names.items()}, "kept": keep}}
    timings = {"setup": time.perf_counter() - t0,
               **{str(k): float(v) for k, v in dict(raw.get("timings_s", {})).items()}}
    mesh = Mesh(points=raw["points"], tets=raw["tets"], region=region, faces=raw["faces"],
                face_patch=face_patch, face_region=face_region, patch_names=patch_names,
                region_names=names, timings_s=timings, info=info)
    mesh.face_other = face_other
    return mesh


__all__ = ["CsgMaterialsDomain", "generate_csg_materials", "BACKGROUND"]
