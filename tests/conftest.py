"""Shared fixtures. Real-data tests read ../shared/data and skip with a reason when it is absent."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
NAVVIS = SHARED / "data" / "navvis-indoor"
TUM_LSI_SCAN = "2015-08-16_15.34.11"
ONE_LOCATION_SCAN = "2015-12-23_10.45.18"


@pytest.fixture(scope="session")
def navvis_root() -> Path:
    if not (NAVVIS / "geo-reference.xml").is_file():
        pytest.skip(f"real NavVis Indoor data not found at {NAVVIS}")
    return NAVVIS


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--fuzz-long", action="store_true", default=False,
                     help="run the parser fuzz tests (tests/fuzz) with 20x the examples: thousands per parser")
