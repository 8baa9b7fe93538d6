"""Running the solvers people use on our files: Debian's OpenFOAM (``openfoam`` package, its
utilities after ``source /usr/share/openfoam/etc/bashrc``) and FEniCSx (``python3-dolfinx`` for
the system Python, run as a subprocess of /usr/bin/python3, not of the test's venv). Each is
looked up, and tests that need one are skipped with the reason when it is absent."""
from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import pytest

FOAM_BASHRC = Path(os.environ.get("BCCMESH_FOAM_BASHRC", "/usr/share/openfoam/etc/bashrc"))
SYSTEM_PYTHON = os.environ.get("BCCMESH_DOLFINX_PYTHON", "/usr/bin/python3")
#: the dolfinx API our scripts are written for
DOLFINX_API = "0.5"


def need_openfoam() -> None:
    if not FOAM_BASHRC.is_file():
        pytest.skip(f"OpenFOAM is not installed ({FOAM_BASHRC} missing; Debian: apt-get install openfoam)")
    p = foam(["checkMesh", "-help"], Path("/"), check=False)
    if p.returncode != 0:
        pytest.skip(f"OpenFOAM's checkMesh does not run: {p.stdout[-200:]}{p.stderr[-200:]}")


def foam(args: list[str], case: Path, timeout: float = 600, check: bool = True
         ) -> subprocess.CompletedProcess:
    """An OpenFOAM utility in its environment (the bashrc's own complaints go to /dev/null)."""
    cmd = f"source {shlex.quote(str(FOAM_BASHRC))} >/dev/null 2>&1; " + shlex.join(args)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("WM_", "FOAM_"))}
    env["OMP_NUM_THREADS"] = "1"
    p = subprocess.run(["bash", "-c", cmd], cwd=case, capture_output=True, text=True,
                       timeout=timeout, env=env)
    if check and p.returncode != 0:
        raise AssertionError(f"{args[0]} failed ({p.returncode}):\n{p.stdout[-3000:]}\n{p.stderr[-2000:]}")
    return p


def empty_case(case: Path) -> Path:
    """A case folder with the system files the converters and checkMesh need."""
    from mesher.io.writers.foam import SYSTEM_FILES, header

    (case / "system").mkdir(parents=True, exist_ok=True)
    for name, text in SYSTEM_FILES.items():
        (case / "system" / name).write_text(header("dictionary", name, False, location="system") + text)
    return case


@dataclass
class CheckMesh:
    text: str
    ok: bool
    failed: int
    regions: int | None
    non_orthogonality_max: float | None
    skewness_max: float | None
    failures: list[str] = field(default_factory=list)

    def summary(self) -> str:
        return (f"Mesh OK: {self.ok}, failed checks {self.failed}, regions {self.regions}, "
                f"non-orthogonality max {self.non_orthogonality_max}, skewness max "
                f"{self.skewness_max}; " + " | ".join(self.failures))


def check_mesh(case: Path) -> CheckMesh:
    p = foam(["checkMesh", "-case", str(case)], case, check=False)
    out = p.stdout + p.stderr

    def number(pattern):
        m = re.search(pattern, out)
        return float(m.group(1)) if m else None

    failed = re.search(r"Failed (\d+) mesh checks", out)
    regions = re.search(r"Number of regions: (\d+)", out)
    return CheckMesh(
        text=out, ok="Mesh OK." in out, failed=int(failed.group(1)) if failed else 0,
        regions=int(regions.group(1)) if regions else None,
        non_orthogonality_max=number(r"Mesh non-orthogonality Max: ([-+\d.eE]+)"),
        skewness_max=number(r"Max skewness = ([-+\d.eE]+)"),
        failures=[line.strip() for line in out.splitlines() if line.strip().startswith("***")])


def foam_patches(case: Path) -> dict[str, tuple[str, int]]:
    """name -> (type, nFaces) from constant/polyMesh/boundary."""
    text = (case / "constant" / "polyMesh" / "boundary").read_text()
    found = re.findall(r"(\w+)\s*\{\s*type\s+(\w+);[^}]*?nFaces\s+(\d+);", text)
    return {name: (kind, int(n)) for name, kind, n in found}


def need_dolfinx() -> None:
    if not Path(SYSTEM_PYTHON).is_file():
        pytest.skip(f"{SYSTEM_PYTHON} not found (FEniCSx runs under the system Python)")
    p = subprocess.run([SYSTEM_PYTHON, "-c", "import dolfinx; print(dolfinx.__version__)"],
                       capture_output=True, text=True, timeout=120)
    if p.returncode != 0:
        pytest.skip(f"dolfinx is not importable by {SYSTEM_PYTHON} (Debian: apt-get install "
                    f"python3-dolfinx): {p.stderr.strip().splitlines()[-1:]}")
    version = p.stdout.strip()
    if not version.startswith(DOLFINX_API + "."):
        pytest.skip(f"dolfinx {version} found; these scripts use the {DOLFINX_API} API")


def run_dolfinx(script: str, *args: str, timeout: float = 300) -> dict:
    """Runs a dolfinx script under the system Python; its last stdout line is JSON."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    p = subprocess.run([SYSTEM_PYTHON, "-c", script, *args], capture_output=True, text=True,
                       timeout=timeout, env=env, cwd="/")
    if p.returncode != 0:
        raise AssertionError(f"dolfinx script failed ({p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def which(name: str) -> str | None:
    return shutil.which(name)
