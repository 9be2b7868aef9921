"""Imports every command module so that each registers on the app, in --help order."""

from __future__ import annotations

from . import (  # noqa: F401
    info,
    simulate,
    evaluate,
    paper,
)
from . import calibrate  # noqa: F401
