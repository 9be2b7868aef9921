"""Fixtures for the io tests (helpers live in iohelpers.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from iohelpers import third_party_dir


@pytest.fixture(scope="session")
def third_party() -> Path:
    d = third_party_dir()
    if d is None:
        pytest.skip("../shared/data/third_party not found beside the repository")
    return d
