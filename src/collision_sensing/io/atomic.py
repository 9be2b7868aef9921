"""Atomic output: every file `cs` writes appears complete or not at all.

`atomic_write` opens a temporary file with a unique name beside the target, hands it to the caller,
then flushes it to disk, gives it the mode a plain ``open()`` would (``0666 & ~umask``: 0644 under
umask 022, where ``mkstemp`` alone leaves 0600) and renames it onto the target. On any error or
interrupt the temporary file is removed and the target is left as it was. Temporary names are
unique per call, so two runs writing into one folder never collide. `atomic_directory` does the same
for an output that is a folder (a ROS 2 bag).
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager, suppress
from pathlib import Path
from typing import IO, Any, BinaryIO, Literal, TextIO, overload

from ..errors import OutputError

#: Temporary files and folders: ``.<target name>.<random>.tmp`` beside the target.
TMP_SUFFIX = ".tmp"


def umask() -> int:
    """The process's umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fail(path: Path, err: OSError) -> OutputError:
    return OutputError(f"Could not write {path}: {err.strerror or err}.")


@overload
def atomic_write(
    path: str | os.PathLike[str], mode: Literal["wb", "w+b"] = "wb"
) -> AbstractContextManager[BinaryIO]: ...


@overload
def atomic_write(
    path: str | os.PathLike[str],
    mode: Literal["w"],
    *,
    encoding: str = "utf-8",
    newline: str | None = "",
) -> AbstractContextManager[TextIO]: ...


def atomic_write(
    path: str | os.PathLike[str],
    mode: str = "wb",
    *,
    encoding: str = "utf-8",
    newline: str | None = "",
) -> AbstractContextManager[IO[Any]]:
    """``with atomic_write(path) as f: f.write(...)`` writes `path` atomically (see the module).

    mode: "wb" or "w+b" (binary) or "w" (text, `encoding`, `newline` as for open()). The folder is
    created if missing. OS errors become OutputError naming `path`; other errors pass through;
    either way nothing is left behind.
    """
    if mode not in ("wb", "w+b", "w"):
        raise ValueError(f"atomic_write: mode {mode!r} (wb, w+b or w)")
    return _atomic_write(Path(path), mode, encoding, newline)


@contextmanager
def _atomic_write(target: Path, mode: str, encoding: str, newline: str | None) -> Iterator[IO[Any]]:
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=TMP_SUFFIX, dir=target.parent)
    except OSError as err:
        raise _fail(target, err) from err
    try:
        if mode == "w":
            f: IO[Any] = os.fdopen(fd, "w", encoding=encoding, newline=newline)
        else:
            f = os.fdopen(fd, mode)
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~umask())
        os.replace(tmp, target)
    except BaseException as err:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(err, OSError):
            raise _fail(target, err) from err
        raise


@contextmanager
def atomic_directory(path: str | os.PathLike[str]) -> Iterator[Path]:
    """``with atomic_directory(out) as d:`` create and fill the folder `d` (it does not exist yet:
    a writer that insists on making its folder can); it has `out`'s name, inside a unique temporary
    folder beside `out`. On success `d` replaces `out` (whatever was there is removed first), with
    the mode a plain mkdir gives; on any error nothing is left behind."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        work = Path(
            tempfile.mkdtemp(prefix=f".{target.name}.", suffix=TMP_SUFFIX, dir=target.parent)
        )
    except OSError as err:
        raise _fail(target, err) from err
    inner = work / target.name
    try:
        yield inner
        inner.mkdir(exist_ok=True)
        for f in inner.rglob("*"):
            if f.is_file() and not f.is_symlink():
                with open(f, "rb") as fh:
                    os.fsync(fh.fileno())
        os.chmod(inner, 0o777 & ~umask())
        _replace_directory(inner, target, work / ".old")
    except BaseException as err:
        if isinstance(err, OSError):
            raise _fail(target, err) from err
        raise
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _replace_directory(new: Path, target: Path, aside: Path) -> None:
    """Put the folder `new` at `target`: a folder can not be renamed over a non-empty one, so
    whatever is at target moves aside first (retried while another writer races for the name)."""
    for _ in range(1000):
        with suppress(FileNotFoundError):
            os.rename(target, aside)
        try:
            os.rename(new, target)
            return
        except OSError as err:
            if err.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
                raise
        finally:
            if aside.is_dir() and not aside.is_symlink():
                shutil.rmtree(aside, ignore_errors=True)
            elif aside.exists() or aside.is_symlink():
                aside.unlink()
    raise OSError(errno.EBUSY, "another writer keeps replacing it")


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write a whole text file (UTF-8, newlines as given) atomically; returns the path."""
    with atomic_write(path, "w") as f:
        f.write(text)
    return Path(path)


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write a whole binary file atomically; returns the path."""
    with atomic_write(path, "wb") as f:
        f.write(data)
    return Path(path)
