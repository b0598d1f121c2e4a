"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Third-party reference data (see ../shared/data/README.md); CI has it at the same place.
DATA = ROOT.parent / "shared" / "data"
LOGS = ROOT / "logs"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.fail(f"reference data not found at {DATA}")
    return DATA


@pytest.fixture(scope="session")
def logs_dir() -> Path:
    return LOGS
