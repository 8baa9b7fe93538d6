"""Shared fixtures: paths of the real CT scans in ../shared/data/ct."""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CT_DIR = ROOT.parent / "shared" / "data" / "ct"


@pytest.fixture(scope="session")
def ct_dir() -> Path:
    if not CT_DIR.is_dir():
        pytest.fail(f"real CT scans are missing: {CT_DIR}")
    return CT_DIR
