"""The published JSON Schema of CSG specs (openapi/csg.schema.json) is generated from the models:
this test fails when they drift apart. Regenerate with
``python -m mesher.csg > openapi/csg.schema.json``."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from mesher.csg import NODE_KINDS, json_schema

SCHEMA = Path(__file__).resolve().parents[2] / "openapi" / "csg.schema.json"


def test_checked_in_schema_matches_the_models():
    assert SCHEMA.is_file(), "openapi/csg.schema.json is missing: python -m mesher.csg > openapi/csg.schema.json"
    assert json.loads(SCHEMA.read_text()) == json_schema(), (
        "openapi/csg.schema.json is stale: python -m mesher.csg > openapi/csg.schema.json")


def test_schema_names_every_node_kind():
    text = json.dumps(json_schema())
    for kind in NODE_KINDS:
        assert f'"{kind}"' in text


def test_schema_accepts_the_design_example_and_refuses_an_unknown_node():
    jsonschema = pytest.importorskip("jsonschema")
    schema = json_schema()
    ok = {"box": {"min": [0, 0, 0], "max": [1, 1, 1]},
          "shape": {"difference": [{"box": {"min": [0.1, 0.1, 0.1], "max": [0.9, 0.9, 0.9]}},
                                   {"sphere": {"center": [0.5, 0.5, 0.5], "radius": 0.3}}]}}
    jsonschema.validate(ok, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"box": ok["box"], "shape": {"blob": {}}}, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"box": ok["box"], "shape": {"sphere": {"center": [0, 0, 0], "radius": -1}}}, schema)
