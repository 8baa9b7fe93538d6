"""A steady laminar (Stokes, Re << 1) pressure-driven flow case for simpleFoam on one of our
polyMesh cases: fixed pressures on ``inlet`` and ``outlet`` with zero-gradient velocity there
(which the fully developed flow of a straight duct satisfies exactly), no slip on every other
patch; the flow rate is the sum of the face fluxes through ``outlet``. Used by the pipe-flow test
and by bench/permeability.py."""
from __future__ import annotations

import re
from pathlib import Path

from mesher.io.writers.foam import CONTROL_DICT, header

FV_SCHEMES = """\
ddtSchemes { default steadyState; }
gradSchemes { default %(grad)s; }
divSchemes
{
    default none;
    div(phi,U) bounded Gauss linear;
    div((nuEff*dev2(T(grad(U))))) Gauss linear;
}
laplacianSchemes { default Gauss linear corrected; }
interpolationSchemes { default linear; }
snGradSchemes { default corrected; }
"""

FV_SOLUTION = """\
solvers
{
    p { solver GAMG; smoother GaussSeidel; tolerance 1e-12; relTol 0.02; }
    U { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-14; relTol 0.02; }
}
SIMPLE
{
    consistent yes;
    nNonOrthogonalCorrectors 1;
    residualControl { p %(tol)g; U %(tol)g; }
}
relaxationFactors { equations { U 0.95; } fields { p 1; } }
"""


def _field(name: str, cls: str, dims: str, internal: str, patches: dict[str, str]) -> str:
    body = "".join(f"    {p}\n    {{\n        {bc}\n    }}\n" for p, bc in patches.items())
    return (header(cls, name, False, location="0") + f"dimensions      {dims};\n"
            f"internalField   {internal};\nboundaryField\n{{\n{body}}}\n")


#: the cell gradients: ``Gauss linear`` interpolates face values without a skewness correction,
#: which on our tets (skewness 0.6-0.8 at every size, the lattice's shapes) leaves an error that
#: does not vanish under refinement; ``leastSquares`` is exact for linear fields on any cells,
#: so the solution converges (the pipe flow of test_pipe_flow.py, docs/outputs.md)
CONVERGENT_GRADIENT = "leastSquares"


def stokes_case(case: Path, patches: list[str], dp: float = 1.0, nu: float = 1.0,
                iterations: int = 3000, tol: float = 1e-8, grad: str = "Gauss linear") -> None:
    """Writes system/, constant/ (but not the mesh) and 0/ of the flow case into ``case``;
    ``grad`` is the gradient scheme (CONVERGENT_GRADIENT for a convergence study)."""
    for d in ("system", "constant", "0"):
        (case / d).mkdir(parents=True, exist_ok=True)
    control = CONTROL_DICT.replace("endTime         1000;", f"endTime         {iterations};") \
                          .replace("writeInterval   1000;", f"writeInterval   {iterations};")
    (case / "system" / "controlDict").write_text(
        header("dictionary", "controlDict", False, location="system") + control)
    (case / "system" / "fvSchemes").write_text(
        header("dictionary", "fvSchemes", False, location="system") + FV_SCHEMES % {"grad": grad})
    (case / "system" / "fvSolution").write_text(
        header("dictionary", "fvSolution", False, location="system") + FV_SOLUTION % {"tol": tol})
    (case / "constant" / "transportProperties").write_text(
        header("dictionary", "transportProperties", False, location="constant")
        + f"transportModel  Newtonian;\nnu              {nu:.17g};\n")
    (case / "constant" / "turbulenceProperties").write_text(
        header("dictionary", "turbulenceProperties", False, location="constant")
        + "simulationType  laminar;\n")
    u = {p: "type zeroGradient;" if p in ("inlet", "outlet") else "type noSlip;" for p in patches}
    p = {q: "type zeroGradient;" for q in patches}
    p["inlet"] = f"type fixedValue; value uniform {dp:.17g};"
    p["outlet"] = "type fixedValue; value uniform 0;"
    (case / "0" / "U").write_text(_field("U", "volVectorField", "[0 1 -1 0 0 0 0]",
                                         "uniform (0 0 0)", u))
    (case / "0" / "p").write_text(_field("p", "volScalarField", "[0 2 -2 0 0 0 0]",
                                         "uniform 0", p))


def last_time(case: Path) -> Path:
    times = [d for d in case.iterdir() if d.is_dir() and re.fullmatch(r"[0-9.eE+-]+", d.name)
             and float(d.name) > 0]
    if not times:
        raise AssertionError(f"no solution written in {case}")
    return max(times, key=lambda d: float(d.name))


def patch_flux(case: Path, patch: str) -> float:
    """Sum of phi over a patch in the last written time (volumetric flux, out of the domain)."""
    text = (last_time(case) / "phi").read_text()
    m = re.search(rf"\n\s*{patch}\s*\{{(.*?)\}}", text, re.S)
    if m is None:
        raise AssertionError(f"no patch {patch} in phi")
    block = m.group(1)
    u = re.search(r"value\s+uniform\s+([-+\d.eE]+)", block)
    if u:
        raise AssertionError("a uniform flux: one face only?")
    lst = re.search(r"value\s+nonuniform\s+List<scalar>\s*(\d+)\s*\((.*?)\)", block, re.S)
    values = [float(x) for x in lst.group(2).split()]
    assert len(values) == int(lst.group(1))
    return float(sum(values))


def iterations_run(log: str) -> int | None:
    m = re.search(r"SIMPLE solution converged in (\d+) iterations", log)
    return int(m.group(1)) if m else None
