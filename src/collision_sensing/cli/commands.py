"""Imports every command module so that each registers on the app (one line per module)."""

from __future__ import annotations

from . import info  # noqa: F401
from . import simulate  # noqa: F401
from . import evaluate  # noqa: F401
