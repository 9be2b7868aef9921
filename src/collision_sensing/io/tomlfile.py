"""Reading a TOML file (the settings file, the calibration file) with one clear error."""

from __future__ import annotations

import os
import sys
from typing import Any

from ..errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def read_toml(path: str | os.PathLike[str], what: str = "settings file") -> dict[str, Any]:
    """The parsed file; ConfigError naming the file (and `what` it was read as) when it cannot be
    read or is not valid TOML."""
    try:
        with open(path, "rb") as fh:
            data: dict[str, Any] = tomllib.load(fh)
            return data
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the {what}: {err.strerror}.") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}.") from None
