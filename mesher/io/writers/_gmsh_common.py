"""What both Gmsh writers share: physical groups (a volume per region, a surface per patch, with
names) and the entities that carry them. Physical tags are unique over both dimensions:
regions get 1..R, patches R+1..R+P, in the order of their ids; read them by name."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: elements per chunk when streaming connectivity (bounds the writers' extra memory)
CHUNK = 1 << 16
TRIANGLE, TETRAHEDRON = 2, 4  # Gmsh element types


@dataclass(frozen=True)
class Group:
    dim: int           # 2 patch, 3 region
    tag: int           # physical tag = entity tag
    name: str
    cells: np.ndarray  # mesh.faces or mesh.tets
    ids: np.ndarray    # mesh.face_patch or mesh.region
    id: int            # this group's id in ids
    count: int


def region_tags(mesh) -> dict[int, int]:
    """{region id: physical tag}: 1..R in id order; for a labelled volume (docs/labels.md) the
    label value itself where it is positive, and the labels 0 and below the tags after the
    largest label, in label order (Gmsh's physical tags are positive)."""
    rids = sorted(mesh.region_names)
    if "labels" not in (getattr(mesh, "info", None) or {}):
        return {rid: i + 1 for i, rid in enumerate(rids)}
    top = max([r for r in rids if r > 0], default=0)
    tags = {r: r for r in rids if r > 0}
    for i, r in enumerate(r for r in rids if r <= 0):
        tags[r] = top + 1 + i
    return tags


def groups(mesh) -> list[Group]:
    """Physical groups in file order: regions (dim 3), then patches (dim 2); empty ones dropped.
    Patch tags follow the largest region tag."""
    out: list[Group] = []
    tags = region_tags(mesh)
    for rid in sorted(mesh.region_names):
        n = int(np.count_nonzero(mesh.region == rid))
        if n:
            out.append(Group(3, tags[rid], mesh.region_names[rid], mesh.tets, mesh.region, rid, n))
    tag = max(tags.values(), default=0)
    for pid in sorted(mesh.patch_names):
        tag += 1
        n = int(np.count_nonzero(mesh.face_patch == pid))
        if n:
            out.append(Group(2, tag, mesh.patch_names[pid], mesh.faces, mesh.face_patch, pid, n))
    return out


def check_names(mesh) -> None:
    for name in list(mesh.region_names.values()) + list(mesh.patch_names.values()):
        if '"' in name or "\n" in name or len(name) > 127:
            raise ValueError(f"invalid physical name {name!r}")


def physical_names_block(gs: list[Group]) -> bytes:
    lines = ["$PhysicalNames", str(len(gs))]
    lines += [f'{g.dim} {g.tag} "{g.name}"' for g in gs]
    lines.append("$EndPhysicalNames")
    return ("\n".join(lines) + "\n").encode()


def connectivity_chunks(g: Group):
    """The group's cells in file order, in chunks of at most CHUNK rows: (rows written before,
    1-based node tags as int64). Scans the mesh in slices, so no index of the whole group."""
    done = 0
    for s in range(0, len(g.cells), CHUNK):
        rows = g.cells[s:s + CHUNK][g.ids[s:s + CHUNK] == g.id]
        if len(rows):
            yield done, rows.astype(np.int64) + 1
            done += len(rows)


def ascii_rows(f, block: np.ndarray, row: str) -> None:
    """A 2-D block as text, one %-format per row, formatted in one go (np.savetxt formats row
    by row in Python, several times slower)."""
    if len(block):
        f.write(((row * len(block)) % tuple(block.ravel().tolist())).encode())
