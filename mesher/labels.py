"""Labelled volumes: every label of a segmented volume a conforming region (docs/labels.md).

``material: all`` meshes every label, ``material: [a, b, ...]`` those labels (the others are
meshed too, so that the kept regions' interfaces are the same, and then dropped). A region's id
in the mesh (``Mesh.region``) is its label value; its name comes from ``region_names``
({label: name}) or is ``label_<value>``. Boundary patches: the six box faces (``xmin`` ...,
ids 1..6, one per face whatever material touches it: the solver tells the materials apart by
the region each triangle bounds, ``face_region``), one patch per pair of touching materials
(``<name a>|<name b>``, a below b in label order, ids from 7 on; also against a label that is
not kept, whose triangles bound the kept one).
"""
from __future__ import annotations

import time
from typing import TYPE_CHECKING, Optional, Sequence

import numpy as np

from .errors import InputError
from .pieces import tet_volumes

if TYPE_CHECKING:
    from .csg_materials import CsgMaterialsDomain

#: patch ids of the box faces (core/base/common.hpp), as for two materials
BOX_PATCHES = {1: "xmin", 2: "xmax", 3: "ymin", 4: "ymax", 5: "zmin", 6: "zmax"}
#: the first id of the interface patches
FIRST_PAIR_PATCH = 7


def default_region_name(label: int) -> str:
    return f"label_{int(label)}"


class LabelDomain:
    """A labelled volume [z, y, x] of integer labels (any values that fit 32 bits) with spacing
    (sx, sy, sz) and origin (x, y, z); the box is the array's extent."""

    kind = "labels"

    def __init__(self, array, spacing: Sequence[float] = (1.0, 1.0, 1.0),
                 origin: Sequence[float] = (0.0, 0.0, 0.0), *, info: Optional[dict] = None):
        a = np.asarray(array)
        if a.ndim != 3:
            raise InputError(f"a labelled volume has 3 axes, this one {a.ndim}", field="array")
        if a.dtype == np.bool_:
            a = a.astype(np.int32)
        if not np.issubdtype(a.dtype, np.integer):
            if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
                raise InputError("a labelled volume holds integer labels", field="array")
        lo, hi = (a.min(), a.max()) if a.size else (0, 0)
        if lo < np.iinfo(np.int32).min or hi > np.iinfo(np.int32).max:
            raise InputError("labels must fit 32-bit integers", field="array")
        self.array = np.ascontiguousarray(a, dtype=np.int32)
        self.spacing = tuple(float(s) for s in spacing)
        self.origin = tuple(float(o) for o in origin)
        if len(self.spacing) != 3 or min(self.spacing) <= 0:
            raise InputError("spacing must be three positive numbers", field="spacing")
        nz, ny, nx = self.array.shape
        self._box = (self.origin, tuple(o + n * s for o, n, s in zip(self.origin, (nx, ny, nz), self.spacing)))
        self.labels, counts = np.unique(self.array, return_counts=True)
        self.voxel_counts = dict(zip(self.labels.tolist(), counts.tolist()))
        self.info = dict(info or {})
        self.info.setdefault("input_kind", "volume")
        self.info.update(shape=list(self.array.shape), spacing=list(self.spacing),
                         origin=list(self.origin), labels=self.labels.tolist())
        self.world = None

    @property
    def box(self):
        return self._box

    @property
    def voxel_size(self) -> float:
        return float(min(self.spacing))

    def default_sizes(self) -> tuple[float, float]:
        """(h_max, h_min) = (8 voxels, 1 voxel), as for other volumes."""
        return 8.0 * self.voxel_size, self.voxel_size

    def voxel_volume(self) -> float:
        return float(np.prod(self.spacing))


def label_domain(vol, options, source: Optional[str] = None) -> LabelDomain:
    """A LabelDomain from a volume read by ``mesher.io.read_volume`` (its crop applied)."""
    from .preprocess import crop

    if options.crop is not None:
        vol = crop(vol, options.crop, source)
    from .io.volume import check_rule_applies

    check_rule_applies(vol.array.dtype, options, source)  # integer labels, or phases of grey data
    info = dict(vol.info)
    array = vol.array
    if options.phases is not None:
        array = grey_phases(array, options.phases, info)
    elif options.gaussian_sigma is not None:
        raise InputError("a labelled volume is not filtered: labels are no grey values",
                         field="gaussian_sigma", source=source)
    try:
        d = LabelDomain(array, vol.spacing, vol.origin, info=info)
    except InputError as e:
        raise InputError(e.detail, field=e.field, source=source) from None
    return d


def grey_phases(a: np.ndarray, phases, info: dict) -> np.ndarray:
    """Labels 0..N of grey data by the thresholds t1 < ... < tN, label i where t_i <= v <
    t_(i+1) (``np.digitize``), or by ``multiotsu:K``: the K-1 thresholds of scikit-image's
    threshold_multiotsu, applied the same way (as its documentation does). The thresholds used
    go into ``info``."""
    if isinstance(phases, str):
        from skimage.filters import threshold_multiotsu

        k = int(phases.removeprefix("multiotsu:"))
        if len(np.unique(a)) < k:
            raise InputError(f"multi-Otsu with {k} classes needs at least {k} grey values",
                             field="phases")
        t = threshold_multiotsu(a, classes=k)
        info["phases"] = {"multiotsu": k, "thresholds": [float(x) for x in t]}
        return np.digitize(a, bins=t).astype(np.int32)
    info["phases"] = {"thresholds": [float(x) for x in phases]}
    return np.digitize(a, bins=np.asarray(phases, float), right=False).astype(np.int32)


def region_names_for_labels(options, labels: Sequence[int]) -> dict[int, str]:
    """{label: name} of the kept labels: ``region_names`` where given, else label_<value>."""
    given = options.region_names if isinstance(options.region_names, dict) else {}
    unknown = sorted(set(given) - set(int(x) for x in labels))
    if unknown:
        raise InputError(f"no label {unknown[0]} in the volume (its labels: "
                         f"{', '.join(map(str, labels))})", field="region_names", source="options")
    return {int(lab): given.get(int(lab), default_region_name(lab)) for lab in labels}


def kept_labels(options, labels: Sequence[int]) -> list[int]:
    if options.material == "all":
        return [int(x) for x in labels]
    missing = sorted(set(options.material) - set(int(x) for x in labels))
    if missing:
        raise InputError(f"no label {missing[0]} in the volume (its labels: "
                         f"{', '.join(map(str, labels))})", field="material", source="options")
    return sorted(set(int(x) for x in options.material))


def _pair_patches(face_region: np.ndarray, face_other: np.ndarray, face_patch: np.ndarray,
                  names: dict[int, str]) -> tuple[np.ndarray, dict[int, str]]:
    """Patch ids: box faces as the core gives them, one id per touching pair of labels (named
    in label order whichever side the triangles bound)."""
    patch = face_patch.astype(np.int32)
    patch_names = {0: "interface", **BOX_PATCHES}
    inter = face_other != np.iinfo(np.int32).min
    lo = np.minimum(face_region, face_other)
    hi = np.maximum(face_region, face_other)
    pairs = np.unique(np.stack([lo[inter], hi[inter]], 1), axis=0) if inter.any() \
        else np.zeros((0, 2), np.int32)
    for i, (a, b) in enumerate(pairs.tolist()):
        pid = FIRST_PAIR_PATCH + i
        patch_names[pid] = f"{names[a]}|{names[b]}"
        patch[inter & (lo == a) & (hi == b)] = pid
    return patch, patch_names


def generate_labelled(domain: LabelDomain, options, progress=None):
    """Mesh every kept label of ``domain`` as a conforming region (``mesher.Mesh``, region =
    label value, int32)."""
    from . import _core
    from .api import Mesh, _wrap_progress, core_errors

    t0 = time.perf_counter()
    if not isinstance(domain, LabelDomain):
        raise InputError("material all or a list of labels needs a labelled volume (integer "
                         "labels), not a CSG spec", field="material", source="options")
    labels = domain.labels.tolist()
    keep = kept_labels(options, labels)
    all_names = region_names_for_labels(options, labels)  # (the dropped ones name their patches)
    names = {lab: all_names[lab] for lab in keep}
    clash = sorted(set(all_names.values()) & ({"interface"} | set(BOX_PATCHES.values())))
    if clash:
        raise InputError(f"{clash[0]!r} is also a boundary patch name: choose another",
                         field="region_names", source="options")
    lo, hi = (tuple(float(x) for x in c) for c in domain.box)
    # meshed in voxel units (smallest spacing 1, origin 0) as other volumes are (docs/design.md
    # §6), the nodes mapped back after
    from .option_table import CORE_OPTIONS

    unit = float(min(domain.spacing))
    origin = np.asarray(domain.origin, float)
    core_options = options.core_dict()
    for o in CORE_OPTIONS:
        if o.length and core_options.get(o.name) is not None:
            core_options[o.name] = core_options[o.name] / unit
    t_setup = time.perf_counter() - t0
    with core_errors():
        raw = _core.generate_labels(domain.array, [s / unit for s in domain.spacing], [0.0, 0.0, 0.0],
                                    list((np.asarray(lo) - origin) / unit),
                                    list((np.asarray(hi) - origin) / unit), keep, core_options,
                                    _wrap_progress(progress))
    raw["points"] = origin + raw["points"] * unit
    values = np.asarray(raw["label_values"], np.int32)
    region = values[raw["material"]]
    fm, fo = raw["face_material"], raw["face_other"]
    face_region = values[fm]
    face_other = np.where(fo >= 0, values[np.maximum(fo, 0)], np.iinfo(np.int32).min).astype(np.int32)
    face_patch, patch_names = _pair_patches(face_region, face_other, raw["face_patch"], all_names)
    info = {"core": {str(k): v for k, v in dict(raw.get("info", {})).items()},
            "input": dict(domain.info), "box": {"min": list(lo), "max": list(hi)},
            "resolved_options": options.model_dump(mode="json"),
            "labels": {"values": labels, "kept": keep,
                       "voxel_counts": {str(k): int(v) for k, v in domain.voxel_counts.items()},
                       "voxel_volume": domain.voxel_volume()}}
    timings = {"setup": t_setup, **{str(k): float(v) for k, v in dict(raw.get("timings_s", {})).items()}}
    mesh = Mesh(points=raw["points"], tets=raw["tets"], region=region, faces=raw["faces"],
                face_patch=face_patch, face_region=face_region, patch_names=patch_names,
                region_names=names, timings_s=timings, info=info)
    mesh.face_other = face_other
    return mesh


def label_stats(mesh) -> dict:
    """Per region: volume against the label's voxel volume, quality (min, mean, histogram) and
    dihedral range; per patch (box faces, interfaces between two labels): its area. A kept label without tets is listed with
    ``vanished``: true (too thin for h_min), never left out."""
    from . import _core

    labels = mesh.info["labels"]
    vv = float(labels["voxel_volume"])
    P, T = mesh.points, mesh.tets
    q = np.asarray(_core.tet_qualities(P, T, 0))
    vol = tet_volumes(P, T)
    dih = tet_dihedral_range(P, T)
    diam = tet_diameters(P, T)
    edges = np.linspace(0.0, 1.0, 21)
    regions = {}
    for lab in labels["kept"]:
        name = mesh.region_names[int(lab)]
        sel = mesh.region == lab
        n = int(sel.sum())
        voxel_volume = labels["voxel_counts"][str(lab)] * vv
        r = {"id": int(lab), "label": int(lab), "n_tets": n, "volume": 0.0, "voxel_volume": voxel_volume,
             "vanished": n == 0, "mean_q": 0.0, "mean_diameter": 0.0}
        if n:
            v = float(vol[sel].sum())
            r.update(volume=v, volume_error=(v - voxel_volume) / voxel_volume,
                     mean_q=float(q[sel].mean()), mean_diameter=float(diam[sel].mean()),
                     quality={"min": float(q[sel].min()), "mean": float(q[sel].mean()),
                              "histogram": {"bin_edges": edges.tolist(),
                                            "counts": np.histogram(q[sel], edges)[0].tolist()}},
                     dihedral_deg={"min": float(dih[sel, 0].min()), "max": float(dih[sel, 1].max())})
        regions[name] = r
    areas = face_areas(P, mesh.faces)
    patches = {}
    for pid, name in sorted(mesh.patch_names.items()):
        sel = mesh.face_patch == pid
        patches[name] = {"id": int(pid), "n_faces": int(sel.sum()), "area": float(areas[sel].sum()),
                         "interface": pid >= FIRST_PAIR_PATCH}
    return {"regions": regions, "patches": patches}


def tet_diameters(P: np.ndarray, T: np.ndarray) -> np.ndarray:
    """The longest edge of every tet."""
    X = P[T]
    pairs = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
    return np.max(np.stack([np.linalg.norm(X[:, i] - X[:, j], axis=1) for i, j in pairs], 1), axis=1)


def face_areas(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    a, b, c = (P[F[:, i]] for i in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def tet_dihedral_range(P: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(min, max) dihedral angle in degrees of every tet, M by 2."""
    X = P[T]
    faces = ((1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1))
    n = []
    for f in faces:
        a, b, c = X[:, f[0]], X[:, f[1]], X[:, f[2]]
        m = np.cross(b - a, c - a)
        n.append(m / np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-300))
    angles = []
    for i in range(4):
        for j in range(i + 1, 4):
            cos = -np.einsum("ij,ij->i", n[i], n[j])
            angles.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    A = np.stack(angles, 1)
    return np.stack([A.min(1), A.max(1)], 1)


def generate_csg_materials(domain: "CsgMaterialsDomain", options, progress=None):
    """Mesh every material of ``domain`` as a conforming region (``mesher.Mesh``, region = id)."""
    from . import _core
    from .api import Mesh, _wrap_progress, core_errors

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
    with core_errors():
        raw = _core.generate_objects(inds, list(lo), list(hi), [i - 1 for i in keep],
                                     options.core_dict(), _wrap_progress(progress))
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


__all__ = ["LabelDomain", "label_domain", "generate_labelled", "generate_csg_materials", "label_stats",
           "region_names_for_labels", "default_region_name", "BOX_PATCHES", "FIRST_PAIR_PATCH"]
