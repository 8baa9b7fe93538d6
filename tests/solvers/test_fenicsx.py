"""FEniCSx reads our XDMF as it is: ``read_mesh`` and ``read_meshtags`` of the cell tags (the
regions, grid ``mesh``) from ``<name>.xdmf``, ``read_meshtags`` of the facet tags (the patches)
from ``<name>_facets.xdmf``, with our counts; and a Poisson solve on a CSG ball with
the Dirichlet condition on the facets tagged ``interface`` matches the analytic answer within
1 %. dolfinx runs under the system Python (Debian's python3-dolfinx, API 0.5), as a subprocess;
skipped with the reason where it is absent."""
from __future__ import annotations

import math

import numpy as np
import pytest

import mesher
from mesher.domain import CsgDomain
from mesher.io.writers import write_mesh

from .support import need_dolfinx, run_dolfinx

READ_TAGS = r"""
import json, sys
import numpy as np
from mpi4py import MPI
import dolfinx
from dolfinx import io
assert dolfinx.__version__.startswith("0.5."), dolfinx.__version__
with io.XDMFFile(MPI.COMM_WORLD, sys.argv[1], "r") as xf:
    mesh = xf.read_mesh(name="mesh")
    tdim = mesh.topology.dim
    cells = xf.read_meshtags(mesh, name="mesh")
mesh.topology.create_connectivity(tdim - 1, tdim)
with io.XDMFFile(MPI.COMM_WORLD, sys.argv[2], "r") as xf:
    facets = xf.read_meshtags(mesh, name="facet_tags")
count = lambda t: {int(v): int(np.count_nonzero(t.values == v)) for v in np.unique(t.values)}
n_cells = mesh.topology.index_map(tdim).size_local
print(json.dumps({"n_cells": n_cells, "n_nodes": mesh.geometry.x.shape[0], "dim": facets.dim,
                  "cells": count(cells), "facets": count(facets)}))
"""

POISSON = r"""
import json, sys
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc
import dolfinx
from dolfinx import fem, io
from dolfinx.fem.petsc import LinearProblem
assert dolfinx.__version__.startswith("0.5."), dolfinx.__version__
path, facets_path, wall = sys.argv[1], sys.argv[2], int(sys.argv[3])
with io.XDMFFile(MPI.COMM_WORLD, path, "r") as xf:
    mesh = xf.read_mesh(name="mesh")
mesh.topology.create_connectivity(2, 3)
with io.XDMFFile(MPI.COMM_WORLD, facets_path, "r") as xf:
    facets = xf.read_meshtags(mesh, name="facet_tags")
V = fem.FunctionSpace(mesh, ("Lagrange", 2))
dofs = fem.locate_dofs_topological(V, 2, facets.indices[facets.values == wall])
bc = fem.dirichletbc(PETSc.ScalarType(0), dofs, V)
u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
a = ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx
L = fem.Constant(mesh, PETSc.ScalarType(1.0)) * v * ufl.dx
uh = LinearProblem(a, L, bcs=[bc], petsc_options={"ksp_type": "cg", "pc_type": "gamg",
                                                   "ksp_rtol": 1e-12}).solve()
integral = fem.assemble_scalar(fem.form(uh * ufl.dx))
print(json.dumps({"integral": float(integral), "n_wall_dofs": int(len(dofs))}))
"""

R = 0.4
BALL = {"box": {"min": [-0.5, -0.5, -0.5], "max": [0.5, 0.5, 0.5]},
        "shape": {"sphere": {"center": [0, 0, 0], "radius": R}}}
TWO_PHASE = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
             "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}


@pytest.fixture(scope="module", autouse=True)
def _dolfinx():
    need_dolfinx()


def test_dolfinx_reads_mesh_cell_and_facet_tags(tmp_path):
    m = mesher.generate(CsgDomain(TWO_PHASE), {"h_max": 0.25, "h_min": 0.06, "material": "both"})
    (xdmf, facets, *_h5) = write_mesh(m, tmp_path / "two.xdmf")
    got = run_dolfinx(READ_TAGS, str(xdmf), str(facets))
    assert got["n_cells"] == m.n_tets and got["n_nodes"] == m.n_points and got["dim"] == 2
    assert got["cells"] == {str(r): int(np.count_nonzero(m.region == r)) for r in m.region_names}
    assert got["facets"] == {str(p): int(np.count_nonzero(m.face_patch == p))
                             for p in m.patch_names if np.any(m.face_patch == p)}


def test_poisson_on_a_ball_matches_the_analytic_integral(tmp_path):
    """-div grad u = 1 in a ball of radius R, u = 0 on its surface: u = (R^2 - r^2) / 6 and
    the integral of u is 4 pi R^5 / 45."""
    m = mesher.generate(CsgDomain(BALL), {"h_max": 0.2, "h_min": 0.05})
    (xdmf, facets, *_h5) = write_mesh(m, tmp_path / "ball.xdmf")
    wall = next(p for p, name in m.patch_names.items() if name == "interface")
    got = run_dolfinx(POISSON, str(xdmf), str(facets), str(wall))
    exact = 4 * math.pi * R ** 5 / 45
    assert got["n_wall_dofs"] > 0
    assert got["integral"] == pytest.approx(exact, rel=0.01), got["integral"] / exact - 1
