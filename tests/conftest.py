"""Shared test fixtures: paths to the shared third-party data and to example-robot-data URDFs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# Hypothesis draws the same examples on every run (CI reproducible, no flaky failures from a lucky
# draw) and keeps no example database between runs. HYPOTHESIS_PROFILE=explore for fresh random
# examples when hunting bugs locally.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path | None:
    """The project's ../shared folder (beside the checkout; in a git worktree, one level further)."""
    for cand in (REPO.parent / "shared", REPO.parent.parent / "shared"):
        if (cand / "data").is_dir():
            return cand
    return None


@pytest.fixture(scope="session")
def third_party() -> Path:
    d = shared_dir()
    if d is None:
        pytest.skip("../shared/data/third_party is not beside this checkout")
    return d / "data" / "third_party"
