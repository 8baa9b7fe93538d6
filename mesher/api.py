"""The Python API of the mesher: ``generate(domain, options, progress) -> Mesh``.

Resolves the size defaults from the domain, applies the channel set-up (paper Fig. 11), runs the
whole C++ pipeline (``_core.generate``) and names the regions and boundary patches of its output.
The C++ core is imported only when a mesh is generated, so that ``import mesher`` stays pure
Python (the service validates options without the core).
"""
from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from .channel import CHANNEL_PATCH_NAMES, ChannelSetup
from .domain import CoreFrame
from .option_table import length_names
from .errors import Canceled, InputError, LimitError
from .options import MeshOptions, validate_options
from .sizing import resolve_sizes

#: patch ids of the core's boundary triangles (core/base/common.hpp, docs/design.md §2 item 6)
CORE_PATCH_NAMES = {0: "interface", 1: "xmin", 2: "xmax", 3: "ymin", 4: "ymax", 5: "zmin", 6: "zmax"}
#: region ids of the core: 0 inside the object, 1 outside it (material outside or both)
INSIDE, OUTSIDE = 0, 1
#: the names of regions 0 and 1 unless the ``region_names`` option gives others: they say on
#: which side of the input's rule (the CSG shape, the threshold, the labels) a region lies, not
#: what it is physically (the object of a scan may be its pore space or its grains)
DEFAULT_REGION_NAMES = ("inside", "outside")


ProgressCallback = Callable[[str, float], Optional[bool]]


@dataclass
class Mesh:
    """A tetrahedral mesh with named regions and boundary patches. Array shapes: points N by 3
    (float64, physical units), tets M by 4 (int32, positively oriented), region M (int8),
    faces K by 3 (int32, outward for their region), face_patch K (int8), face_region K (int8);
    for a labelled volume (mesher.labels) region, face_patch and face_region are int32 (the
    label values)."""

    points: np.ndarray
    tets: np.ndarray
    region: np.ndarray
    faces: np.ndarray
    face_patch: np.ndarray
    face_region: np.ndarray
    patch_names: dict[int, str] = field(default_factory=lambda: dict(CORE_PATCH_NAMES))
    region_names: dict[int, str] = field(default_factory=lambda: {INSIDE: DEFAULT_REGION_NAMES[0]})
    timings_s: dict[str, float] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Normalise dtypes without copying arrays that already have them.
        self.points = np.ascontiguousarray(self.points, dtype=np.float64).reshape(-1, 3)
        self.tets = np.ascontiguousarray(self.tets, dtype=np.int32).reshape(-1, 4)
        self.region = _ids(self.region)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32).reshape(-1, 3)
        self.face_patch = _ids(self.face_patch)
        self.face_region = _ids(self.face_region)
        if len(self.region) != len(self.tets):
            raise ValueError(f"region has {len(self.region)} entries for {len(self.tets)} tets")
        if not (len(self.face_patch) == len(self.face_region) == len(self.faces)):
            raise ValueError("faces, face_patch and face_region differ in length")

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def n_tets(self) -> int:
        return len(self.tets)

    def nbytes(self) -> int:
        """Memory of the mesh's own arrays (the writers' budget is about twice this)."""
        return sum(a.nbytes for a in (self.points, self.tets, self.region, self.faces,
                                       self.face_patch, self.face_region))


def _ids(a) -> np.ndarray:
    """Region and patch ids as int8, or int32 where they come as int32 (label values)."""
    a = np.asarray(a)
    return np.ascontiguousarray(a, dtype=np.int32 if a.dtype == np.int32 else np.int8).reshape(-1)


def resolve_options(domain, options: MeshOptions | dict | None) -> MeshOptions:
    """Fill the "derive from the input" defaults (None) of the sizing options from the domain
    (``mesher.sizing``, which the service's estimate shares)."""
    options = validate_options(options)
    lo, hi = domain.box
    extent = [float(h) - float(l) for l, h in zip(lo, hi)]
    voxel = getattr(domain, "voxel_size", None)
    sizes = resolve_sizes(extent, voxel, h_max=options.h_max, h_min=options.h_min,
                          h_surface=options.h_surface, roughness_voxel=options.roughness_voxel)
    if options.min_piece_volume is None:
        from .pieces import default_min_piece_volume

        sizes["min_piece_volume"] = default_min_piece_volume(sizes["h_min"])
    return options.model_copy(update=sizes)


def region_names_for(options: MeshOptions) -> dict[int, str]:
    """{region id: name} of the regions the ``material`` option keeps: ``region_names`` when
    given, else ``DEFAULT_REGION_NAMES``."""
    inside, outside = options.region_names or DEFAULT_REGION_NAMES
    return {"inside": {INSIDE: inside}, "outside": {OUTSIDE: outside},
            "both": {INSIDE: inside, OUTSIDE: outside}}[options.material]


def _check_names(region_names: dict[int, str], patch_names: dict[int, str]) -> None:
    clash = sorted(set(region_names.values()) & set(patch_names.values()))
    if clash:
        raise InputError(f"{clash[0]!r} is also a boundary patch name: choose another",
                         field="region_names", source="options")


def _wrap_progress(progress: ProgressCallback | None):
    if progress is None:
        return None

    def cb(stage: str, fraction: float) -> bool:
        return progress(stage, fraction) is not False

    return cb


@contextmanager
def core_errors():
    """The core's exceptions as the library's, for every entry into the core: a limit keeps its
    name and value (mesher/src/core/base/common.hpp)."""
    from . import _core

    try:
        yield
    except _core.CoreCancelled as exc:
        raise Canceled(str(exc) or "canceled") from None
    except _core.CoreLimitError as exc:
        value = exc.value if exc.value != int(exc.value) else int(exc.value)
        raise LimitError(str(exc), limit=exc.limit, value=value) from None
    except _core.CoreInputError as exc:
        raise InputError(str(exc)) from None
    except MemoryError:
        raise LimitError("not enough memory for this mesh; raise h_min or h_max, or set max_tets",
                         limit="memory", value=0) from None


def generate(domain, options: MeshOptions | dict | None = None,
             progress: ProgressCallback | None = None) -> Mesh:
    """Mesh a domain (``mesher.domain.CsgDomain`` or ``VoxelDomain``). ``progress(stage,
    fraction)`` may return False to cancel (raises ``mesher.Canceled``). Raises
    ``mesher.InputError`` / ``mesher.LimitError`` for input that cannot be meshed."""
    from . import _core

    t0 = time.perf_counter()
    options = resolve_options(domain, options)
    from .csg_materials import CsgMaterialsDomain
    if isinstance(domain, CsgMaterialsDomain):  # CSG objects in priority order (docs/labels.md)
        if not options.labelled:
            raise InputError("a CSG spec of materials needs material all or a list of region ids",
                             field="material", source="options")
        from .labels import generate_csg_materials
        return generate_csg_materials(domain, options, progress)
    if options.labelled:  # every label a region (docs/labels.md)
        from .labels import generate_labelled
        return generate_labelled(domain, options, progress)
    region_names = region_names_for(options)
    channel = ChannelSetup.from_options(options)
    sample = domain
    if channel is not None:
        domain = channel.apply(domain)
    _check_names(region_names, CHANNEL_PATCH_NAMES if channel is not None else CORE_PATCH_NAMES)
    lo, hi = (tuple(float(x) for x in c) for c in domain.box)
    # the core meshes in the domain's own units (voxels for a volume, docs/design.md §6) and
    # the nodes are mapped back below, so that the mesh does not depend on the length unit
    # (a domain without a frame of its own is meshed in its own units)
    core_frame = getattr(domain, "core_frame", None)
    frame = core_frame() if core_frame else CoreFrame.identity(lo, hi)
    core_options = options.core_dict()
    for k in length_names():
        core_options[k] = frame.length(core_options[k])
    indicator = domain.core_indicator() if core_frame else domain.indicator()
    t_setup = time.perf_counter() - t0

    with core_errors():
        raw = _core.generate(indicator, list(frame.lo), list(frame.hi), core_options,
                             _wrap_progress(progress))

    timings = {"setup": t_setup}
    timings.update({str(k): float(v) for k, v in dict(raw.get("timings_s", {})).items()})
    info = {"core": {str(k): v for k, v in dict(raw.get("info", {})).items()}}
    for k in length_names():  # the sizes the core resolved, in physical units again
        if k in info["core"]:
            info["core"][k] = float(info["core"][k]) * frame.unit
    dinfo = getattr(sample, "info", None)
    if dinfo:
        info["input"] = dict(dinfo)
    if channel is not None:
        info["channel"] = channel.describe(domain)
    info["box"] = {"min": list(lo), "max": list(hi)}  # in voxel space when there is a world map
    info["resolved_options"] = options.model_dump(mode="json")

    mesh = Mesh(points=frame.points(raw["points"]), tets=raw["tets"], region=raw["region"],
                faces=raw["faces"], face_patch=raw["face_patch"], face_region=raw["face_region"],
                patch_names=dict(CORE_PATCH_NAMES), region_names=region_names,
                timings_s=timings, info=info)
    from .pieces import drop_small_pieces, keep_largest_pieces

    if options.keep_largest:  # one piece per region, whatever the lattice made of thin joins
        info["pieces_removed"] = keep_largest_pieces(mesh)
    # no piece below the bound survives unless asked for (min_piece_volume 0); the statistics
    # report what went
    info["pieces_dropped"] = drop_small_pieces(mesh, options.min_piece_volume)
    if channel is not None:
        channel.rename_patches(mesh)
        channel.check_faces(mesh)
    world = getattr(domain, "world", None)
    if world is not None:
        world.apply(mesh)
    return mesh
