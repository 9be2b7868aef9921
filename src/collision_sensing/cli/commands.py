"""Imports every command module so that each registers on the app, in --help order."""

from __future__ import annotations

from . import info, localize, simulate, evaluate, paper, calibrate, batch  # noqa: F401  isort: skip
