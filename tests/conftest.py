"""Shared pytest fixtures; where the fixture files are is tests/fixtures.py."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

from . import fixtures

# Hypothesis draws the same examples on every run (CI reproducible, no flaky failures from a lucky
# draw) and keeps no example database between runs. HYPOTHESIS_PROFILE=explore for fresh random
# examples when hunting bugs locally.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def third_party() -> Path:
    """../shared/data/third_party (the test fails when it is missing: tests/fixtures.py)."""
    return fixtures.third_party()
