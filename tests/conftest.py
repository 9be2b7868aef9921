"""Shared pytest fixtures; where the fixture files are is tests/fixtures.py."""

from __future__ import annotations

from pathlib import Path

import pytest

from . import fixtures


@pytest.fixture(scope="session")
def third_party() -> Path:
    """../shared/data/third_party (the test fails when it is missing: tests/fixtures.py)."""
    return fixtures.third_party()
