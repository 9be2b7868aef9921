"""The one exception tree: every error the tool raises on purpose derives from CollisionSensingError.

Messages name the file, channel or URDF element, say what is wrong and what to do.
The CLI turns these into one-line messages and exit status 1.
"""

from __future__ import annotations


class CollisionSensingError(Exception):
    """Root of every error `cs` raises on purpose."""


class ModelError(CollisionSensingError):
    """The robot model (URDF) is malformed or unsuitable."""


class LogReadError(CollisionSensingError):
    """A log cannot be read (unreadable, corrupt, unknown format)."""


class MissingChannelError(LogReadError):
    """A role the command needs (F/T, joints) has no channel in the log."""


class DataError(CollisionSensingError):
    """The data in a log are unusable (shapes, names, stamps)."""


class LocalizationError(CollisionSensingError):
    """A localisation request cannot be answered (bad input to the solver)."""


class ConfigError(CollisionSensingError):
    """A settings or calibration file is malformed."""


class OutputError(CollisionSensingError):
    """An output cannot be written (refused path, full disk, permissions)."""
