"""The import contracts of the packages (pyproject.toml [tool.importlinter], docs/architecture.md),
checked with import-linter's `lint-imports` on this checkout: service and worker never import each
other, no import cycle among mesher, jobs, service and worker, jobs imports neither service nor
worker, the API and the job layer never import the C++ core. A contract set that is false is
reported broken, so the check can fail."""
from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
CORE_MODULES = ("_core", "_core_testing")


def _lint(config: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([str(LINT_IMPORTS), str(config), "--no-cache"],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)


def _contracts() -> list[dict]:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)["tool"]["importlinter"]["contracts"]


def _verdicts(output: str) -> dict[str, str]:
    """Contract name -> KEPT or BROKEN, from lint-imports' summary."""
    return {m.group(1).strip(): m.group(2)
            for m in re.finditer(r"^(.+?) (KEPT|BROKEN)$", output, re.M)}


def test_every_contract_of_the_project_is_kept():
    r = _lint(ROOT / "pyproject.toml")
    verdicts = _verdicts(r.stdout)
    names = [c["name"] for c in _contracts()]
    assert len(names) == 4
    assert verdicts == dict.fromkeys(names, "KEPT"), r.stdout[-3000:] + r.stderr[-3000:]
    assert r.returncode == 0


def test_a_false_contract_is_reported_broken(tmp_path):
    """The same packages with contracts that the code breaks: the layers upside down (mesher
    would have to import nothing of the layers below it, which it does) and service forbidden to
    import jobs (it does). lint-imports names both broken and exits non-zero."""
    config = tmp_path / "broken.toml"
    config.write_text('''
[tool.importlinter]
root_packages = ["mesher", "jobs", "service", "worker"]

[[tool.importlinter.contracts]]
name = "upside down"
type = "layers"
layers = ["mesher", "jobs", "service | worker"]

[[tool.importlinter.contracts]]
name = "service without jobs"
type = "forbidden"
source_modules = ["service"]
forbidden_modules = ["jobs"]

[[tool.importlinter.contracts]]
name = "jobs imports neither service nor worker"
type = "forbidden"
source_modules = ["jobs"]
forbidden_modules = ["service", "worker"]
''')
    r = _lint(config)
    assert _verdicts(r.stdout) == {"upside down": "BROKEN", "service without jobs": "BROKEN",
                                   "jobs imports neither service nor worker": "KEPT"}, \
        r.stdout[-3000:] + r.stderr[-3000:]
    assert r.returncode == 1
    assert "service is not allowed to import jobs" in r.stdout
    assert "jobs is not allowed to import mesher" in r.stdout


def _modules_importing_the_core() -> set[str]:
    """Every module of mesher that imports mesher._core or mesher._core_testing, at any level
    (a function's own import too), read from the source."""
    found = set()
    for path in (ROOT / "mesher").rglob("*.py"):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        package = parts[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                base = package[:len(package) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                names = [target + "." + a.name for a in node.names] + [target]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            if any(n in (f"mesher.{c}" for c in CORE_MODULES) for n in names):
                found.add(module)
    return found


def test_the_core_contract_forbids_every_module_that_imports_the_core():
    """The compiled core is not in the import graph, so the contract forbids the Python modules
    that import it: that list must be all of them, or a new one would slip through."""
    (contract,) = [c for c in _contracts() if c.get("id") == "no-core"]
    found = _modules_importing_the_core()
    assert "mesher.api" in found and "mesher.domain" in found
    assert set(contract["forbidden_modules"]) == found
