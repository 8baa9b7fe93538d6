"""Permeability of a real scan's pore space by Stokes flow in OpenFOAM on our meshes, at several
mesh sizes, to show the figure converges (the two finest within 5 %).

The pore space (phase below the threshold, ``keep_largest``) is meshed with the channel set-up
along x (``flow_axis x``): the box faces across x are ``inlet`` and ``outlet``, the grain surface
``interface`` and the other box faces ``wall``, all no-slip. simpleFoam (consistent SIMPLE) runs a
pressure drop dp over the length L at Re << 1; Darcy's law gives k = Q nu L / (A dp) with A the
whole cross-section of the sample, in voxels squared.

    .venv/bin/python bench/permeability.py                         # Berea 128³, h_min 4, 3, 2
    .venv/bin/python bench/permeability.py --crop 32 96 32 96 32 96 --h-min 4 2 1.5

Needs OpenFOAM (Debian's ``openfoam``); writes a JSON and a Markdown table to --out.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import mesher  # noqa: E402
from mesher.io import load_domain  # noqa: E402
from mesher.io.writers import write_mesh  # noqa: E402
from tests.solvers.flow import iterations_run, patch_flux, stokes_case  # noqa: E402
from tests.solvers.support import check_mesh, foam  # noqa: E402


def through_flow_part(mesh):
    """The tets connected (through shared faces) to both the inlet and the outlet: a pore
    cluster cut off from them carries no flow and leaves the pressure undetermined there.
    Returns the sub-mesh and how many tets were dropped."""
    import numpy as np
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from mesher.api import Mesh
    from mesher.io.writers._cellfaces import cell_faces

    cf = cell_faces(mesh)
    ni = cf.n_internal
    n = cf.n_cells
    g = coo_matrix((np.ones(ni), (cf.owner[:ni], cf.neighbour)), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    by_name = {p.name: p for p in cf.patches}
    touch = lambda name: set(comp[cf.owner[by_name[name].start:by_name[name].start + by_name[name].count]].tolist())
    keep_comp = touch("inlet") & touch("outlet")
    keep = np.isin(comp, list(keep_comp))
    if keep.all():
        return mesh, 0
    ids = {name: pid for pid, name in mesh.patch_names.items()}
    faces, patch = [], []
    for p in cf.patches:
        sl = slice(p.start, p.start + p.count)
        k = keep[cf.owner[sl]]
        faces.append(cf.faces[sl][k])
        patch.append(np.full(int(k.sum()), ids[p.name]))
    faces = np.concatenate(faces)
    if len(cf.points) != len(mesh.points):  # cell_faces numbers only the points tets use
        used = np.zeros(len(mesh.points), bool)
        used[mesh.tets.ravel()] = True
        faces = np.flatnonzero(used)[faces]
    sub = Mesh(points=mesh.points, tets=mesh.tets[keep], region=mesh.region[keep], faces=faces, face_patch=np.concatenate(patch),
               face_region=np.zeros(len(faces), np.int8), patch_names=dict(mesh.patch_names),
               region_names=dict(mesh.region_names), info=dict(mesh.info))
    return sub, int((~keep).sum())


def run(scan: Path, rule: dict, crop, h_min: float, work: Path, tol: float) -> dict:
    opts = {**rule, "keep_largest": True, "flow_axis": "x", "h_min": h_min}
    if crop:
        opts["crop"] = list(crop)
    t0 = time.perf_counter()
    mesh = mesher.generate(load_domain(scan, opts), opts)
    t_mesh = time.perf_counter() - t0
    n_all = int(mesh.n_tets)
    mesh, dropped = through_flow_part(mesh)
    case = work / f"h{h_min:g}"
    shutil.rmtree(case, ignore_errors=True)
    patches = [n for pid, n in mesh.patch_names.items() if (mesh.face_patch == pid).any()]
    stokes_case(case, patches, dp=1.0, nu=1.0, iterations=5000, tol=tol)
    write_mesh(mesh, case, "foam")
    cm = check_mesh(case)
    t0 = time.perf_counter()
    log = foam(["simpleFoam", "-case", str(case)], case, timeout=24 * 3600).stdout
    t_solve = time.perf_counter() - t0
    q_out, q_in = patch_flux(case, "outlet"), -patch_flux(case, "inlet")
    lo, hi = mesh.info["box"]["min"], mesh.info["box"]["max"]
    length = hi[0] - lo[0]
    area = (hi[1] - lo[1]) * (hi[2] - lo[2])
    k = q_out * 1.0 * length / (area * 1.0)
    return {"h_min": h_min, "n_tets": n_all, "n_tets_cut_off": dropped, "mesh_s": round(t_mesh, 2),
            "solve_s": round(t_solve, 1), "iterations": iterations_run(log),
            "q_outlet": q_out, "q_inlet": q_in, "permeability_voxel2": k,
            "check_mesh": cm.summary()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scan", default=str(ROOT / "tests" / "data" / "ct" / "berea_128.tif"))
    ap.add_argument("--threshold", type=float, default=127)
    ap.add_argument("--crop", type=int, nargs=6, default=None)
    ap.add_argument("--h-min", type=float, nargs="+", default=[4, 3, 2])
    ap.add_argument("--tol", type=float, default=1e-6, help="simpleFoam residual control")
    ap.add_argument("--work", default="/tmp/bccmesh-permeability")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "permeability"))
    a = ap.parse_args()
    work, out = Path(a.work), Path(a.out)
    work.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    rule = {"threshold": a.threshold, "phase": "below"}
    rows = []
    for h in a.h_min:
        r = run(Path(a.scan), rule, a.crop, h, work, a.tol)
        rows.append(r)
        print(json.dumps(r), flush=True)
        (out / "permeability.json").write_text(json.dumps(
            {"scan": Path(a.scan).name, "rule": rule, "crop": a.crop, "rows": rows}, indent=1))
    lines = ["| h_min (voxels) | tets | SIMPLE iterations | solve s | Q in | Q out | k (voxel²) |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['h_min']:g} | {r['n_tets']} | {r['iterations']} | {r['solve_s']} | "
              f"{r['q_inlet']:.6g} | {r['q_outlet']:.6g} | {r['permeability_voxel2']:.5g} |"
              for r in rows]
    if len(rows) >= 2:
        a2, b2 = rows[-2]["permeability_voxel2"], rows[-1]["permeability_voxel2"]
        lines.append(f"\nThe two finest differ by {abs(b2 / a2 - 1) * 100:.2f} %.")
    (out / "permeability.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
