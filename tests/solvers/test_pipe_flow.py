"""Laminar pipe flow on our mesh, solved by OpenFOAM's simpleFoam: a CSG cylinder (radius R,
length L) is the fluid, its caps are the channel's inlet and outlet, its side a no-slip wall.
At Re << 1 the flow rate must be Hagen–Poiseuille's Q = pi R^4 dp / (8 nu L): within 2 % on the
finer mesh, and closer than on the coarser one."""
from __future__ import annotations

import math

import pytest

import mesher
from mesher.domain import CsgDomain
from mesher.io.writers import write_mesh

from .flow import iterations_run, patch_flux, stokes_case
from .support import check_mesh, foam, need_openfoam

R, L, DP, NU = 0.3, 1.0, 1.0, 1.0
PIPE = {"box": {"min": [0, -0.35, -0.35], "max": [L, 0.35, 0.35]},
        "shape": {"cylinder": {"p0": [-1, 0, 0], "p1": [L + 1, 0, 0], "radius": R}}}
Q_EXACT = math.pi * R ** 4 * DP / (8 * NU * L)
#: (h_max, h_min) of the two meshes: uniform at R/3, then graded with the surface at R/8
#: (measured: -2.7 % on 3 466 tets, -0.49 % on 37 317 tets; docs/outputs.md has more sizes)
SIZES = [(0.1, 0.1), (0.15, 0.0375)]


def _flow_rate(tmp_path, h_max, h_min):
    mesh = mesher.generate(CsgDomain(PIPE), {"h_max": h_max, "h_min": h_min, "flow_axis": "x"})
    case = tmp_path / f"pipe_{h_min}"
    stokes_case(case, ["inlet", "outlet", "interface"], dp=DP, nu=NU, tol=1e-6)
    write_mesh(mesh, case, "foam")
    cm = check_mesh(case)
    assert cm.ok, cm.summary()
    log = foam(["simpleFoam", "-case", str(case)], case, timeout=900).stdout
    assert iterations_run(log) is not None, "simpleFoam did not converge:\n" + log[-2000:]
    q_in = -patch_flux(case, "inlet")
    q_out = patch_flux(case, "outlet")
    assert q_in == pytest.approx(q_out, rel=1e-4)  # mass is conserved
    return mesh.n_tets, q_out


@pytest.mark.slow
def test_poiseuille_flow_rate(tmp_path):
    need_openfoam()
    results = [_flow_rate(tmp_path, *s) for s in SIZES]
    errors = [abs(q / Q_EXACT - 1) for _, q in results]
    report = ", ".join(f"{n} tets: Q/Q_exact - 1 = {q / Q_EXACT - 1:+.4f}" for n, q in results)
    assert errors[1] < 0.02, report
    assert errors[1] < errors[0], report
