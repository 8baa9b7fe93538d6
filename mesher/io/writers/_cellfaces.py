"""What the finite-volume writers (OpenFOAM polyMesh, Fluent) share: the tet mesh as cells and
faces. Every triangle of the tets once, with its owner and neighbour cells, in OpenFOAM's order
(internal faces sorted by owner then neighbour, i.e. upper-triangular; then the boundary patch by
patch, each face oriented out of its owner cell), the patch of each boundary face from the mesh's
own ``faces``/``face_patch``, and the boundary type of every patch."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the four faces of a positively oriented tet (a, b, c, d), each listed counter-clockwise seen
#: from outside, so that the right-hand normal points out of the tet
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.intp)

#: boundary types a user may give a patch; the solvers' own names are mapped from these
PATCH_TYPES = ("patch", "wall", "symmetry")
#: default type of a patch by name: the channel's inlet and outlet are open, walls and the
#: object's surface are walls, box faces are open (``patch``) unless the user says otherwise
DEFAULT_PATCH_TYPES = {"inlet": "patch", "outlet": "patch", "wall": "wall", "interface": "wall"}
#: boundary faces that no patch of the mesh holds (a mesh not made by generate())
DEFAULT_PATCH = "defaultFaces"


def patch_type(name: str, overrides: dict | None = None) -> str:
    if overrides and name in overrides:
        return overrides[name]
    return DEFAULT_PATCH_TYPES.get(name, "patch")


@dataclass
class Patch:
    name: str
    start: int   # first face of the patch in the face list
    count: int
    type: str    # one of PATCH_TYPES


@dataclass
class FaceZone:
    name: str
    faces: np.ndarray  # internal face indices
    flip: np.ndarray   # True where the face's normal is against the zone's orientation


@dataclass
class CellFaces:
    points: np.ndarray       # (N, 3) float64, only the points the tets use
    faces: np.ndarray        # (F, 3) int32, point indices; normal out of the owner
    owner: np.ndarray        # (F,) int32
    neighbour: np.ndarray    # (n_internal,) int32
    n_cells: int
    patches: list[Patch]
    face_zones: list[FaceZone]
    cell_zones: list[tuple[str, np.ndarray]]  # region name, cell indices

    @property
    def n_internal(self) -> int:
        return len(self.neighbour)


#: tets per slice when building the face keys (bounds the temporaries)
SLICE = 1 << 16


def _keys(tri: np.ndarray, n_points: int) -> np.ndarray:
    """One int64 key per triangle, equal for the same three points in any order (three 21-bit
    point indices); only for meshes of fewer than 2^21 points."""
    s = np.sort(tri, axis=1).astype(np.int64)
    return (s[:, 0] << 42) | (s[:, 1] << 21) | s[:, 2]


def _tet_face_order(tets: np.ndarray, n_points: int):
    """The 4 M faces of the tets (face i is face i % 4 of tet i // 4) sorted so that equal
    triangles are adjacent: (order, same) where same[j] says sorted faces j and j + 1 are the
    same triangle. Keys are built slice by slice, so the scratch is about 80 bytes per tet."""
    n4 = 4 * len(tets)
    if n_points < (1 << 21):
        key = np.empty(n4, np.int64)
        for s in range(0, len(tets), SLICE):
            key[4 * s:4 * (s + SLICE)] = _keys(tets[s:s + SLICE][:, TET_FACES].reshape(-1, 3), n_points)
        order = np.argsort(key, kind="stable")
        key = key[order]
        same = key[1:] == key[:-1]
        del key
        return _small(order), same
    # more points: two keys, (smallest << 31 | middle) and the largest, sorted together
    hi = np.empty(n4, np.int64)
    lo = np.empty(n4, np.int32)
    for s in range(0, len(tets), SLICE):
        t = np.sort(tets[s:s + SLICE][:, TET_FACES].reshape(-1, 3), axis=1)
        hi[4 * s:4 * (s + SLICE)] = (t[:, 0].astype(np.int64) << 31) | t[:, 1]
        lo[4 * s:4 * (s + SLICE)] = t[:, 2]
    order = np.lexsort((lo, hi))
    hi, lo = hi[order], lo[order]
    same = (hi[1:] == hi[:-1]) & (lo[1:] == lo[:-1])
    del hi, lo
    return _small(order), same


def _small(idx: np.ndarray) -> np.ndarray:
    """Face indices as int32 where they fit (half the memory of numpy's int64 indices)."""
    return idx.astype(np.int32) if len(idx) < (1 << 31) - 8 else idx


def _faces_of(tets: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """The triangles idx of the tets' 4 M faces (face i is face i % 4 of tet i // 4), outward;
    slice by slice, so the scratch stays small."""
    out = np.empty((len(idx), 3), np.int32)
    for s in range(0, len(idx), 4 * SLICE):
        i = idx[s:s + 4 * SLICE]
        out[s:s + len(i)] = tets[i // 4][np.arange(len(i))[:, None], TET_FACES[i % 4]]
    return out


def _mesh_face_keys(faces: np.ndarray, n_points: int):
    """Sortable keys of the mesh's own triangles, comparable with those of the tets' faces."""
    t = np.sort(faces, axis=1).astype(np.int64)
    if n_points < (1 << 21):
        return (t[:, 0] << 42) | (t[:, 1] << 21) | t[:, 2]
    return np.ascontiguousarray(t).view(np.dtype((np.void, 24))).ravel()


def cell_faces(mesh, patch_types: dict | None = None) -> CellFaces:
    tets = np.asarray(mesh.tets)
    n_cells = len(tets)
    if n_cells == 0:
        raise ValueError("the mesh has no tetrahedra")
    # Only the points the tets use (a solver counts every point as a mesh point).
    used = np.zeros(len(mesh.points), bool)
    used[tets.ravel()] = True
    if used.all():
        remap, points = None, np.asarray(mesh.points, np.float64)
    else:
        remap = np.cumsum(used, dtype=np.int64) - 1
        points = np.asarray(mesh.points, np.float64)[used]
        tets = remap[tets].astype(np.int32)
    n_points = len(points)

    order, same = _tet_face_order(tets, n_points)
    if np.any(same[1:] & same[:-1]):
        raise ValueError("a triangle is shared by more than two tets: not a valid mesh")
    first = _small(np.flatnonzero(same))             # pairs (order[i], order[i + 1])
    a, b = order[first], order[first + 1]
    ca, cb = a // 4, b // 4
    inst = np.where(ca < cb, a, b)                   # the owner's (lower cell's) copy
    own = np.minimum(ca, cb)
    nei = np.maximum(ca, cb)
    del a, b, ca, cb
    o = np.lexsort((nei, own))
    inst, own, nei = inst[o], own[o], nei[o]
    del o
    paired = np.zeros(len(order), bool)
    paired[first] = True
    paired[first + 1] = True
    bnd = order[~paired]                             # boundary copies, in key order
    del order, same, paired, first

    # The mesh's own boundary triangles: patch of each boundary face, zones of internal ones.
    mfaces = np.asarray(mesh.faces)
    if remap is not None and len(mfaces):
        mfaces = remap[mfaces]
    mkey = _mesh_face_keys(mfaces, n_points) if len(mfaces) else np.zeros(0, np.int64)
    mord = np.argsort(mkey, kind="stable")
    mks = mkey[mord]

    def lookup(k):
        """Index into mesh.faces of each key, -1 where the mesh has no such triangle."""
        if len(mks) == 0:
            return np.full(len(k), -1, np.int64)
        pos = np.minimum(np.searchsorted(mks, k), len(mks) - 1)
        return np.where(mks[pos] == k, mord[pos], -1)

    patch_ids = np.asarray(mesh.face_patch)
    bpatch_face = lookup(_mesh_face_keys(_faces_of(tets, bnd), n_points))
    unknown = max(list(mesh.patch_names) + [0]) + 1
    bpatch = (np.where(bpatch_face >= 0, patch_ids[np.maximum(bpatch_face, 0)], unknown)
              if len(patch_ids) else np.full(len(bnd), unknown))
    names = dict(mesh.patch_names)
    names[unknown] = DEFAULT_PATCH
    bo = np.lexsort((bnd // 4, bpatch))
    bnd, bpatch = bnd[bo], bpatch[bo]

    n_int = len(inst)
    patches = []
    start = n_int
    for pid in sorted(set(bpatch.tolist())):
        cnt = int(np.count_nonzero(bpatch == pid))
        name = names.get(pid, f"patch{pid}")
        patches.append(Patch(name, start, cnt, patch_type(name, patch_types)))
        start += cnt

    # Internal faces that are mesh triangles (the interface between two regions): a face zone
    # per patch, oriented as the mesh's triangle (outward of its face_region).
    face_zones = []
    iface = lookup(_mesh_face_keys(_faces_of(tets, inst), n_points))
    hit = np.flatnonzero(iface >= 0)
    if len(hit):
        fpatch = patch_ids[iface[hit]]
        fregion = np.asarray(mesh.face_region)[iface[hit]]
        flip = np.asarray(mesh.region)[own[hit]] != fregion
        for pid in sorted(set(fpatch.tolist())):
            sel = fpatch == pid
            face_zones.append(FaceZone(names.get(pid, f"patch{pid}"), hit[sel].astype(np.int32),
                                       flip[sel]))

    region = np.asarray(mesh.region)
    cell_zones = []
    for rid in sorted(mesh.region_names):
        ids = np.flatnonzero(region == rid).astype(np.int32)
        if len(ids):
            cell_zones.append((mesh.region_names[rid], ids))

    faces = np.concatenate([_faces_of(tets, inst), _faces_of(tets, bnd)]).astype(np.int32)
    owner = np.concatenate([own, bnd // 4]).astype(np.int32)
    return CellFaces(points, faces, owner, nei.astype(np.int32), n_cells, patches, face_zones,
                     cell_zones)
