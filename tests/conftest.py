"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Third-party reference data, copied into the repository with its licences
#: (see tests/data/README.md).
DATA = ROOT / "tests" / "data"
LOGS = ROOT / "logs"

#: Set to 1 (``.ci/run`` does) to make a missing optional tool FAIL its tests instead of
#: skipping them.
REQUIRE_ALL = os.environ.get("IDENT_REQUIRE_ALL", "") == "1"


def require(available: bool, reason: str) -> None:
    """Skip the calling test when an optional tool is missing (fail under IDENT_REQUIRE_ALL=1).

    Parameters
    ----------
    available : bool
        Whether the tool the test needs is present.
    reason : str
        What is missing and how to enable it; the skip (or failure) message.
    """
    if available:
        return
    if REQUIRE_ALL:
        pytest.fail(f"{reason} [IDENT_REQUIRE_ALL=1: a missing tool fails]")
    pytest.skip(f"{reason} (set IDENT_REQUIRE_ALL=1 to make this a failure)")


@pytest.fixture(scope="session")
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.fail(f"reference data not found at {DATA}")
    return DATA


@pytest.fixture(scope="session")
def logs_dir() -> Path:
    return LOGS
