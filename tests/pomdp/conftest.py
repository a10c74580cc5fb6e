"""Shared fixtures for the POMDP tests."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_POMDP_DIR = Path(__file__).resolve().parents[2] / "data" / "pomdp"
"""The benchmark ``.POMDP`` files shipped with the repository (provenance in its
``SOURCES.md``)."""


@pytest.fixture(scope="session")
def shared_pomdp_dir() -> Path:
    """The folder of benchmark files; a missing folder fails the test, never skips it."""
    if not SHARED_POMDP_DIR.is_dir():
        pytest.fail(
            f"the POMDP data folder {SHARED_POMDP_DIR} is missing from this checkout "
            "(data/pomdp holds the benchmark files)"
        )
    return SHARED_POMDP_DIR
