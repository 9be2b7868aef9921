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


class MissingJointError(DataError):
    """A moving joint of the model has no data in the log (and the settings do not fix it)."""


class LocalizationError(CollisionSensingError):
    """A localisation request cannot be answered (bad input to the solver)."""


class ConfigError(CollisionSensingError):
    """A settings or calibration file is malformed."""


class OutputError(CollisionSensingError):
    """An output cannot be written (refused path, full disk, permissions)."""


def brief(err: BaseException, limit: int = 160) -> str:
    """A dependency's error as one short line, for wrapping it with context.

    Messages of sqlite3, struct or the decompressors can quote damaged bytes, newlines included;
    the user needs what went wrong, not the bytes.
    """
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."
