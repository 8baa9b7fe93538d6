"""Shared fixtures: the real scans kept in tests/data (README and licences there), and the
whole Berea 400³ volume, which is too large to keep and is looked up in BCCMESH_LARGE_DATA."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA_DIR = ROOT / "tests" / "data"
CT_DIR = DATA_DIR / "ct"
MRI_DIR = DATA_DIR / "mri"
#: a folder holding berea_400.zip (the scan's source is in tests/data/ct/README.md)
LARGE_DATA_ENV = "BCCMESH_LARGE_DATA"


@pytest.fixture(scope="session")
def ct_dir() -> Path:
    return CT_DIR


@pytest.fixture(scope="session")
def mri_dir() -> Path:
    return MRI_DIR


@pytest.fixture(scope="session")
def berea_400_zip() -> Path:
    folder = os.environ.get(LARGE_DATA_ENV)
    path = Path(folder) / "berea_400.zip" if folder else None
    if path is None or not path.is_file():
        pytest.skip(f"the whole Berea 400³ scan is not here: set {LARGE_DATA_ENV} to a folder "
                    "holding berea_400.zip (64 MB unzipped; see tests/data/ct/README.md)")
    return path
