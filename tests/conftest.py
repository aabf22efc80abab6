"""Shared fixtures: where the real data lives, and small generated meshes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hiercorr import Mesh
from hiercorr.conformance import icosphere  # the one test sphere

DATA = Path(os.environ.get("HIERCORR_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def data_path(*parts: str) -> Path:
    """A file of the shared data set; skips the test with a clear message when it is absent."""
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared data not found at {path} (set HIERCORR_DATA to the data folder)")
    return path


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not DATA.exists():
        pytest.skip(f"shared data not found at {DATA} (set HIERCORR_DATA to the data folder)")
    return DATA


@pytest.fixture(scope="session")
def sphere() -> Mesh:
    return icosphere(3)
