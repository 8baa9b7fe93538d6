"""Laminar pipe flow on our mesh, solved by OpenFOAM's simpleFoam: a CSG cylinder (radius R,
length L) is the fluid, its caps are the channel's inlet and outlet, its side a no-slip wall.
At Re << 1 the flow rate must be Hagen–Poiseuille's Q = pi R^4 dp / (8 nu L). The meshes are
uniform (h_max = h_min = h) and each is finer everywhere than the one before; along that
sequence the error must shrink, and be within 2 % on the finest. The gradient scheme is the
convergent one (flow.CONVERGENT_GRADIENT): with ``Gauss linear`` the error on our tets changes
sign and grows again under refinement (docs/outputs.md has the measurements and the reasons)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import mesher
from mesher.domain import CsgDomain
from mesher.io.writers import write_mesh

from .flow import CONVERGENT_GRADIENT, iterations_run, patch_flux, stokes_case
from .support import check_mesh, foam, need_openfoam

R, L, DP, NU = 0.3, 1.0, 1.0, 1.0
PIPE = {"box": {"min": [0, -0.35, -0.35], "max": [L, 0.35, 0.35]},
        "shape": {"cylinder": {"p0": [-1, 0, 0], "p1": [L + 1, 0, 0], "radius": R}}}
Q_EXACT = math.pi * R ** 4 * DP / (8 * NU * L)
#: the uniform sizes h = R/6, R/8.6, R/12 (measured: -2.60 % on 27 792 tets, -2.12 % on 80 564,
#: and on 219 008 tets the figure in docs/outputs.md)
SIZES = [0.05, 0.035, 0.025]


def _cap_area(mesh, patch: str) -> float:
    pid = next(i for i, n in mesh.patch_names.items() if n == patch)
    p = mesh.points[mesh.faces[mesh.face_patch == pid]]
    return float(0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


def _flow_rate(tmp_path, h):
    mesh = mesher.generate(CsgDomain(PIPE), {"h_max": h, "h_min": h, "flow_axis": "x"})
    case = tmp_path / f"pipe_{h}"
    stokes_case(case, ["inlet", "outlet", "interface"], dp=DP, nu=NU, tol=1e-6,
                grad=CONVERGENT_GRADIENT)
    write_mesh(mesh, case, "foam")
    cm = check_mesh(case)
    assert cm.ok, cm.summary()
    log = foam(["simpleFoam", "-case", str(case)], case, timeout=1800).stdout
    assert iterations_run(log) is not None, "simpleFoam did not converge:\n" + log[-2000:]
    q_in = -patch_flux(case, "inlet")
    q_out = patch_flux(case, "outlet")
    assert q_in == pytest.approx(q_out, rel=1e-4)  # mass is conserved
    return mesh.n_tets, q_out, _cap_area(mesh, "outlet") / (math.pi * R * R) - 1


@pytest.mark.slow
@pytest.mark.timeout(2400)  # the 219 008-tet solve: 737 iterations, minutes on two shared cores
def test_poiseuille_flow_rate_converges(tmp_path):
    need_openfoam()
    results = [_flow_rate(tmp_path, h) for h in SIZES]
    report = ", ".join(f"h {h}: {n} tets, Q/Q_exact - 1 = {q / Q_EXACT - 1:+.4f}, cap area "
                       f"{a:+.4f}" for h, (n, q, a) in zip(SIZES, results))
    errors = [abs(q / Q_EXACT - 1) for _, q, _ in results]
    cap = [abs(a) for _, _, a in results]
    # the polygonal cross-section converges to the circle (the geometric part of the error)
    assert cap[0] > cap[1] > cap[2], report
    assert errors[0] > errors[1] > errors[2], report
    assert errors[2] < 0.02, report
