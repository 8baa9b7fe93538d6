"""The C++ core's layout (docs/architecture.md): the production module holds only what the package
uses, the test entries live in mesher._core_testing and work with the core's types, and the
sources keep to the limits of size (files of at most 600 lines, functions of at most about 100)."""
import re
from pathlib import Path

import numpy as np
import pytest

from mesher import _core, _core_testing

CORE = Path(__file__).resolve().parents[2] / "mesher" / "src" / "core"

# What the package itself calls (mesher/api.py, domain.py, labels.py, csg_materials.py, stats.py,
# io/writers/vtu.py).
PRODUCTION = {"BOX_INSIDE", "BOX_MIXED", "BOX_OUTSIDE", "BOX_UNKNOWN", "CoreCancelled", "CoreInputError",
              "CoreLimitError", "CsgIndicator", "Indicator", "VoxelIndicator", "generate", "generate_labels", "generate_objects",
              "mesh_stats",
              "tet_qualities"}
TESTING = {"PlaneIndicator", "SphereIndicator", "SpheresIndicator", "build_template", "conform_template",
           "roughness", "tet_metrics", "tet_quality", "option_table"}


def public(module):
    return {n for n in dir(module) if not n.startswith("__")}


def test_production_module_holds_only_what_the_package_uses():
    assert public(_core) == PRODUCTION


def test_test_entries_are_in_their_own_module():
    assert TESTING <= public(_core_testing)
    assert not public(_core_testing) & PRODUCTION


def test_test_indicators_mesh_through_the_production_module():
    ball = _core_testing.SphereIndicator([0.5, 0.5, 0.5], 0.3)
    assert isinstance(ball, _core.Indicator)
    assert ball.values(np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 0.9]])).tolist() == pytest.approx([-0.3, 0.1])
    m = _core.generate(ball, [0, 0, 0], [1, 1, 1], {"h_max": 0.25, "h_min": 0.1, "threads": 1})
    assert len(m["tets"]) > 0 and set(np.unique(m["region"]).tolist()) == {0}


def test_test_module_errors_are_the_core_errors():
    with pytest.raises(_core.CoreInputError, match="plane normal"):
        _core_testing.PlaneIndicator([0, 0, 0], [0, 0, 0])
    ball = _core_testing.SphereIndicator([0.5, 0.5, 0.5], 0.3)
    with pytest.raises(_core.CoreLimitError, match="max_tets"):
        _core_testing.build_template(ball, [0, 0, 0], [1, 1, 1], {"h_max": 0.25, "h_min": 0.1,
                                                                   "max_tets": 10})


def core_sources():
    files = sorted(p for p in CORE.rglob("*") if p.suffix in (".cpp", ".hpp"))
    assert len(files) > 40  # the layout's files, not an empty folder
    return files


def test_no_core_file_over_600_lines():
    long = {str(p.relative_to(CORE)): n for p in core_sources() if (n := len(p.read_text().splitlines())) > 600}
    assert long == {}


def long_functions(text, limit=100):
    """(first line, lines) of each function body longer than `limit`: the code blocks directly
    inside namespaces and class bodies, found by matching braces outside comments and literals."""
    stack, found = [], []
    for i, raw in enumerate(text.splitlines(), 1):
        line = re.sub(r"'(\\.|[^'\\])'", "''", re.sub(r'"(\\.|[^"\\])*"', '""', raw)).split("//")[0]
        for k, ch in enumerate(line):
            if ch == "{":
                head = line[:k]
                kind = ("ns" if re.search(r"\bnamespace\b[^()]*$", head) else
                        "type" if re.search(r"\b(class|struct|union|enum)\b[^()]*$", head) else "code")
                stack.append((kind, i))
            elif ch == "}":
                kind, start = stack.pop()
                if kind == "code" and all(k_ != "code" for k_, _ in stack) and i - start + 1 > limit:
                    found.append((start, i - start + 1))
    return found


def test_the_length_check_sees_a_long_function():
    body = "\n".join(["namespace a {", "void f(int a,", "       int b) {"] + ["  if (a) { ++a; }  // {"] * 120 + ["}", "}"])
    assert long_functions(body) == [(3, 122)]
    assert long_functions("struct S {\n  void g() {\n    return;\n  }\n};") == []
    member = "\n".join(["class C {", "  int h() const {"] + ["    ++n;"] * 100 + ["  }", "};"])
    assert long_functions(member) == [(2, 102)]


def test_no_core_function_over_100_lines():
    long = {str(p.relative_to(CORE)): f for p in core_sources() if (f := long_functions(p.read_text()))}
    assert long == {}
