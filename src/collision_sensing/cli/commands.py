"""Imports every command module so that each registers on the app (one line per module)."""

from __future__ import annotations

from . import paper  # noqa: F401
