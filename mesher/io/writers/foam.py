"""OpenFOAM polyMesh: a case folder ``<path>/constant/polyMesh`` with ``points``, ``faces``,
``owner``, ``neighbour``, ``boundary``, and ``cellZones`` (one per region) and ``faceZones`` (one
per patch that lies between two regions, e.g. ``interface`` with ``material both``); plus a
minimal ``system/controlDict``, ``fvSchemes`` and ``fvSolution`` where the case has none, so
that ``checkMesh -case <path>`` runs (a solver's own set-up is never overwritten).

Faces are in OpenFOAM's order (internal faces upper-triangular, then patch by patch; see
``_cellfaces``). Patch types: ``inlet``/``outlet`` and box faces ``patch``, ``wall`` and
``interface`` ``wall``, or what the ``patch_types`` option says per patch. Binary by default
(exact and compact); ASCII with the ``ascii`` option. Written without OpenFOAM: the new
polyMesh is written to a hidden folder beside the old one and renamed into place.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ...atomic import atomic_folder, atomic_path
from . import register_writer, writer_options
from ._cellfaces import CellFaces, cell_faces

SLICE = 1 << 16
FOAM_TYPES = {"patch": "patch", "wall": "wall", "symmetry": "symmetry"}
CONTROL_DICT = """\
application     simpleFoam;
startFrom       latestTime;
startTime       0;
stopAt          endTime;
endTime         1000;
deltaT          1;
writeControl    timeStep;
writeInterval   1000;
purgeWrite      0;
writeFormat     ascii;
writePrecision  12;
writeCompression off;
timeFormat      general;
timePrecision   6;
runTimeModifiable false;
"""
#: what an fvMesh (checkMesh, the solvers) needs to start; a solver case sets its own
FV_SCHEMES = """\
ddtSchemes { default steadyState; }
gradSchemes { default Gauss linear; }
divSchemes { default none; }
laplacianSchemes { default Gauss linear corrected; }
interpolationSchemes { default linear; }
snGradSchemes { default corrected; }
"""
FV_SOLUTION = "solvers {}\n"
#: system files written when the case has none of its own
SYSTEM_FILES = {"controlDict": CONTROL_DICT, "fvSchemes": FV_SCHEMES, "fvSolution": FV_SOLUTION}


def header(cls: str, obj: str, binary: bool, note: str | None = None,
           location: str = "constant/polyMesh") -> str:
    fmt = "binary" if binary else "ascii"
    arch = '    arch        "LSB;label=32;scalar=64";\n' if binary else ""
    extra = f'    note        "{note}";\n' if note else ""
    return ("FoamFile\n{\n    version     2.0;\n"
            f"    format      {fmt};\n{arch}    class       {cls};\n{extra}"
            f'    location    "{location}";\n    object      {obj};\n}}\n\n')


def _rows(f, block: np.ndarray, row: str) -> None:
    if len(block):
        f.write(((row * len(block)) % tuple(block.ravel().tolist())).encode())


def _list(f, a: np.ndarray, binary: bool, row: str, dtype) -> None:
    """An OpenFOAM list: count, then the values in parentheses (raw bytes when binary)."""
    a = np.ascontiguousarray(a, dtype=dtype)
    f.write(f"{len(a)}\n(".encode())
    if binary:
        f.write(a.tobytes())
    else:
        f.write(b"\n")
        for s in range(0, len(a), SLICE):
            _rows(f, a[s:s + SLICE].reshape(-1, *a.shape[1:]) if a.ndim > 1 else
                  a[s:s + SLICE].reshape(-1, 1), row)
    f.write(b")\n")


def _write_poly(cf: CellFaces, folder: Path, binary: bool, patch_types: dict | None) -> list[Path]:
    files = []
    nf = len(cf.faces)

    def open_(name):
        p = folder / name
        files.append(p)
        return open(p, "wb")

    with open_("points") as f:
        f.write(header("vectorField", "points", binary).encode())
        _list(f, cf.points, binary, "(%.17g %.17g %.17g)\n", "<f8")
    with open_("faces") as f:
        if binary:  # faceCompactList: offsets, then the point labels
            f.write(header("faceCompactList", "faces", True).encode())
            _list(f, np.arange(0, 3 * nf + 1, 3), True, "", "<i4")
            f.write(b"\n")
            _list(f, cf.faces.reshape(-1), True, "", "<i4")
        else:
            f.write(header("faceList", "faces", False).encode())
            _list(f, cf.faces, False, "3(%d %d %d)\n", "<i4")
    note = (f"nPoints:{len(cf.points)} nCells:{cf.n_cells} nFaces:{nf} "
            f"nInternalFaces:{cf.n_internal}")
    for name, arr in (("owner", cf.owner), ("neighbour", cf.neighbour)):
        with open_(name) as f:
            f.write(header("labelList", name, binary, note).encode())
            _list(f, arr, binary, "%d\n", "<i4")
    with open_("boundary") as f:
        f.write(header("polyBoundaryMesh", "boundary", False).encode())
        f.write(f"{len(cf.patches)}\n(\n".encode())
        for p in cf.patches:
            t = FOAM_TYPES[p.type]
            group = f"        inGroups        1({t});\n" if t == "wall" else ""
            f.write((f"    {p.name}\n    {{\n        type            {t};\n{group}"
                     f"        nFaces          {p.count};\n        startFace       {p.start};\n"
                     "    }\n").encode())
        f.write(b")\n")
    with open_("cellZones") as f:
        f.write(header("regIOobject", "cellZones", False).encode())
        f.write(f"{len(cf.cell_zones)}\n(\n".encode())
        for name, ids in cf.cell_zones:
            f.write(f"{name}\n{{\n    type cellZone;\ncellLabels      List<label> ".encode())
            _list(f, ids, False, "%d\n", "<i4")
            f.write(b";\n}\n")
        f.write(b")\n")
    with open_("faceZones") as f:
        f.write(header("regIOobject", "faceZones", False).encode())
        f.write(f"{len(cf.face_zones)}\n(\n".encode())
        for z in cf.face_zones:
            f.write(f"{z.name}\n{{\n    type faceZone;\nfaceLabels      List<label> ".encode())
            _list(f, z.faces, False, "%d\n", "<i4")
            f.write(b";\nflipMap         List<bool> ")
            _list(f, z.flip.astype(np.int32), False, "%d\n", "<i4")
            f.write(b";\n}\n")
        f.write(b")\n")
    return files


def write(mesh, path: Path, options=None) -> list[Path]:
    o = writer_options(mesh, options, check_patches=True)
    case = Path(path)
    if case.exists() and not case.is_dir():
        raise ValueError(f"{case.name} exists and is not a folder (foam writes a case folder)")
    cf = cell_faces(mesh, o["patch_types"])
    constant = case / "constant"
    constant.mkdir(parents=True, exist_ok=True)
    target = constant / "polyMesh"
    with atomic_folder(target) as tmp:  # replace a previous mesh as a whole, never mix two
        files = _write_poly(cf, tmp, binary=not o["ascii"], patch_types=o["patch_types"])
    out = [target / p.name for p in files]
    for name, text in SYSTEM_FILES.items():
        f = case / "system" / name
        if not f.exists():  # never overwrite the user's own case set-up
            f.parent.mkdir(exist_ok=True)
            with atomic_path(f) as t:
                t.write_text(header("dictionary", name, False, location="system") + text)
            out.append(f)
    return out


register_writer("foam", (), write, "OpenFOAM polyMesh case folder (binary, or ASCII with ascii); "
                "cellZones per region, faceZones per interface", folder=True,
                solver="OpenFOAM", command="checkMesh -case CASE; simpleFoam -case CASE")
