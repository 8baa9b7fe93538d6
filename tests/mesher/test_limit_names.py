"""A limit keeps its name from the core to the user: the core's LimitError names it (an option
such as max_tets, or a fixed bound of the core: max_levels, lattice_key_range), the binding
passes name and value to mesher.LimitError, and the CLI's one-line message says it (the HTTP
problem's ``limit`` is tests/service/test_service_jobs.py's)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

import mesher
from mesher import _core, _core_testing
from mesher.domain import CsgDomain

SPHERE = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
          "shape": {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}}
LONG_BAR = {"box": {"min": [0, 0, 0], "max": [1000, 1, 1]},
            "shape": {"sphere": {"center": [500, 0.5, 0.5], "radius": 0.3}}}
# roughness makes h_min the finest size the lattice must reach
CASES = {
    "max_tets": (SPHERE, {"h_max": 0.25, "h_min": 0.02, "max_tets": 2000}, 2000),
    "max_levels": (SPHERE, {"h_max": 0.25, "h_min": 1e-7, "h_surface": 0.25,
                            "roughness": 1.0}, 18),
    "lattice_key_range": (LONG_BAR, {"h_max": 1.0, "h_min": 1 / 1024, "h_surface": 1.0,
                                     "roughness": 1.0}, 1 << 20),
}


@pytest.mark.parametrize("name", CASES)
def test_the_core_error_names_its_limit(name):
    spec, options, value = CASES[name]
    with pytest.raises(mesher.LimitError) as e:
        mesher.generate(CsgDomain(spec), options)
    assert (e.value.limit, e.value.value) == (name, value)
    assert type(e.value.value) is int


def test_the_binding_error_carries_name_and_value():
    ball = _core_testing.SphereIndicator([0.5, 0.5, 0.5], 0.3)
    with pytest.raises(_core.CoreLimitError) as e:
        _core.generate(ball, [0, 0, 0], [1, 1, 1], {"h_max": 0.25, "h_min": 0.1, "max_tets": 10}, None)
    assert (e.value.limit, e.value.value) == ("max_tets", 10)
    assert "max_tets = 10" in str(e.value)


@pytest.mark.parametrize("name", ["max_tets", "max_levels"])
def test_the_cli_message_names_the_limit(tmp_path, name):
    spec, options, _ = CASES[name]
    (tmp_path / "shape.json").write_text(json.dumps(spec))
    flags = [x for k, v in options.items() for x in ("--" + k.replace("_", "-"), str(v))]
    r = subprocess.run([sys.executable, "-m", "mesher.cli", "mesh", "shape.json", "-o", "out.msh",
                        *flags], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].endswith(f"(limit {name})"), r.stderr
    assert not (tmp_path / "out.msh").exists()
