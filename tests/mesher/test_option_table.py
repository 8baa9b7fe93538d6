"""The core options are declared once (mesher/option_table.py) and both sides are made from it:
the pydantic model (mesher.options.MeshOptions) and the C++ core (the generated
options_table.hpp, compiled in). These tests fail when either side drifts from the table: a
field redeclared in MeshOptions, a stale build, a hand-edited header, a bound one side enforces
and the other does not."""
import math
from pathlib import Path

import pytest
from pydantic import ValidationError

from mesher import _core_testing
from mesher.option_table import CORE_OPTIONS, cpp_header
from mesher.options import CoreOptions, MeshOptions, OptionsError, validate_options

ROOT = Path(__file__).resolve().parents[2]
COMPILED = {row["name"]: row for row in _core_testing.option_table()}
SPHERE = _core_testing.SphereIndicator([0.5, 0.5, 0.5], 0.3)
SIZES = {"h_max": 0.25, "h_min": 0.125}


def pydantic_bounds(name: str) -> dict:
    out = {}
    for m in MeshOptions.model_fields[name].metadata:
        for k in ("gt", "ge", "lt", "le"):
            if getattr(m, k, None) is not None:
                out[k] = getattr(m, k)
    return out


def compiled_bounds(row: dict) -> dict:
    out = {}
    if math.isfinite(row["min"]):
        out["gt" if row["min_exclusive"] else "ge"] = row["min"]
    if math.isfinite(row["max"]):
        out["lt" if row["max_exclusive"] else "le"] = row["max"]
    return out


def test_the_core_and_the_model_hold_the_same_options():
    names = [o.name for o in CORE_OPTIONS]
    assert list(COMPILED) == names
    assert set(names) <= set(MeshOptions.model_fields)
    assert list(CoreOptions.model_fields) == names
    assert list(MeshOptions().core_dict()) == names


@pytest.mark.parametrize("option", CORE_OPTIONS, ids=lambda o: o.name)
def test_default_bounds_and_help_agree(option):
    row, field = COMPILED[option.name], MeshOptions.model_fields[option.name]
    # the model's default; None (derived from the input, or off) is the core's 0
    assert field.default == option.default
    assert row["default"] == (0 if option.default is None else option.default)
    assert pydantic_bounds(option.name) == compiled_bounds(row) == {
        k: getattr(option, k) for k in ("gt", "ge", "lt", "le") if getattr(option, k) is not None}
    assert field.description == row["help"] == option.help
    assert row["choices"] == ",".join(option.choices)
    assert row["kind"] == option.kind.upper()


def outside_values(option):
    """Values just beyond each bound, and one inside them."""
    lo = option.gt if option.gt is not None else option.ge
    hi = option.lt if option.lt is not None else option.le
    step = 1 if option.kind in ("int", "count") else 1e-9
    out = []
    if lo is not None:
        out.append(lo if option.gt is not None else lo - step)
    if hi is not None:
        out.append(hi if option.lt is not None else hi + step)
    return out


BOUNDED = [o for o in CORE_OPTIONS if outside_values(o)]


@pytest.mark.parametrize("option", BOUNDED, ids=lambda o: o.name)
def test_both_sides_refuse_a_value_beyond_a_bound(option):
    for bad in outside_values(option):
        with pytest.raises(ValidationError):
            MeshOptions(**{option.name: bad})
        with pytest.raises(ValueError, match=f"option {option.name}: must be"):
            _core_testing.build_template(SPHERE, [0, 0, 0], [1, 1, 1], {**SIZES, option.name: bad})


def test_choices_are_refused_on_both_sides():
    for option in (o for o in CORE_OPTIONS if o.kind == "choice"):
        with pytest.raises(ValidationError):
            MeshOptions(**{option.name: "sideways"})
        with pytest.raises(ValueError, match=f"option {option.name}: 'sideways' is not one of "
                                             + ", ".join(option.choices)):
            _core_testing.build_template(SPHERE, [0, 0, 0], [1, 1, 1], {**SIZES, option.name: "sideways"})


def test_the_built_header_is_the_tables():
    built = sorted(ROOT.glob("build/*/generated/options_table.hpp"))
    if not built:
        pytest.skip("no build folder in this checkout (installed from a wheel)")
    assert all(p.read_text() == cpp_header() for p in built), "stale build: run make venv"


def test_one_validation_names_the_field():
    with pytest.raises(OptionsError) as e:
        validate_options({"h_max": -1})
    assert e.value.field == "h_max" and e.value.source == "options"
    assert str(e.value).startswith("options: h_max: ")
    with pytest.raises(OptionsError) as e:
        validate_options({"h_max": 0.1, "h_min": 0.2})
    assert e.value.field is None and "must not exceed h_max" in str(e.value)
    assert validate_options(None) == MeshOptions()
    o = MeshOptions(grading=2)
    assert validate_options(o) is o
