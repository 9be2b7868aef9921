"""`--urdf robot.urdf.xacro`: expanded with the PyPI `xacro` package, confined.

- ``$(find pkg)`` is resolved by cs's package lookup (io.meshes.PackageLookup); PyPI xacro would
  ask ament_index_python, which is not on PyPI.
- Every file xacro reads (``xacro:include``, ``load_yaml``) must lie under the URDF's folder or a
  package-lookup root; XML entity declarations are refused; includes nest at most MAX_DEPTH deep
  (a file including itself stops there).
- xacro's own expression evaluator runs without builtins (no ``__import__``, no ``open``); cs keeps
  it that way (tests/test_xacro.py pins it).
- Any failure is one ModelError line naming the file (and the line, when the XML is at fault).
"""

from __future__ import annotations

import os
import re
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ..errors import ModelError, brief
from .meshes import PackageLookup

#: Deepest xacro:include nesting accepted.
MAX_DEPTH = 16
#: Largest file xacro may read, bytes.
MAX_FILE_BYTES = 20_000_000
_LOCK = threading.Lock()


def _allowed(path: Path, roots: list[Path]) -> bool:
    p = path.resolve()
    return any(p == r or r in p.parents for r in (x.resolve() for x in roots))


@contextmanager
def _confined(lookup: PackageLookup, roots: list[Path]) -> Iterator[Any]:
    """xacro with our $(find), file reads checked against roots, include depth bounded."""
    import xacro
    from xacro import substitution_args as sa

    orig_parse, orig_find, orig_yaml = xacro.parse, sa._eval_find, xacro.load_yaml

    def find(pkg: str) -> str:
        dirs = lookup.package_dirs(pkg)
        if not dirs:
            raise xacro.XacroException(
                f"$(find {pkg}): package '{pkg}' is in none of: {lookup.describe(pkg)}; "
                f"pass --package-path DIR (DIR holding the folder '{pkg}')"
            )
        return str(dirs[0])

    def check(filename: str) -> Path:
        path = Path(os.path.join(xacro.root_dir if hasattr(xacro, "root_dir") else "", filename))
        if not _allowed(path, roots):
            raise xacro.XacroException(
                f"refused to read {path}: outside the URDF's folder and the package path "
                "(pass --package-path DIR to allow a package)"
            )
        if path.is_file() and path.stat().st_size > MAX_FILE_BYTES:
            raise xacro.XacroException(f"refused to read {path}: over {MAX_FILE_BYTES} bytes")
        return path

    def parse(inp: Any, filename: str | None = None) -> Any:
        if len(xacro.filestack) > MAX_DEPTH:
            raise xacro.XacroException(
                f"includes nest more than {MAX_DEPTH} deep (a file including itself?)"
            )
        if inp is None and filename is not None:
            path = check(filename)
            try:
                text = path.read_text(encoding="utf-8")
            except OSError as err:
                raise xacro.XacroException(f"cannot read {path}: {brief(err)}") from None
            inp = text
        if isinstance(inp, str) and re.search(r"<!ENTITY|<!DOCTYPE[^>]*\[", inp):
            raise xacro.XacroException("XML entity declarations are refused")
        return orig_parse(inp, filename)

    def load_yaml(filename: str) -> Any:
        check(xacro.abs_filename_spec(filename))
        return orig_yaml(filename)

    with _LOCK:
        xacro.parse = parse
        xacro.load_yaml = load_yaml
        sa._eval_find = find
        sa._eval_dict["find"] = find
        saved_sym = xacro._global_symbols.get("load_yaml")
        if "load_yaml" in xacro._global_symbols:
            dict.__setitem__(xacro._global_symbols, "load_yaml", load_yaml)
        try:
            yield xacro
        finally:
            xacro.parse, xacro.load_yaml = orig_parse, orig_yaml
            sa._eval_find = orig_find
            sa._eval_dict["find"] = orig_find
            if saved_sym is not None:
                dict.__setitem__(xacro._global_symbols, "load_yaml", saved_sym)


def expand_xacro(path: str | os.PathLike[str], args: tuple[str, ...], lookup: PackageLookup) -> str:
    """The URDF text of a xacro file; ModelError (one line, naming the file) on any failure."""
    p = Path(path)
    mappings: dict[str, str] = {}
    for a in args:
        name, sep, value = a.partition(":=")
        if not sep or not name:
            raise ModelError(f"--xacro-arg '{a}' must be name:=value.")
        mappings[name] = value
    if not p.is_file():
        raise ModelError(f"{p}: xacro file not found.")
    roots = [p.resolve().parent, *lookup.allowed_dirs()]
    from xml.parsers.expat import ExpatError

    with _confined(lookup, roots) as xacro:
        try:
            doc = xacro.process_file(str(p), mappings=mappings)
            return str(doc.toprettyxml(indent="  "))
        except ExpatError as err:
            where = xacro.filestack[-1] if xacro.filestack and xacro.filestack[-1] else p
            raise ModelError(
                f"{where}: line {err.lineno}: xacro: not well-formed XML ({brief(err)})."
            ) from None
        except RecursionError:
            raise ModelError(f"{p}: xacro: nesting too deep (a file including itself?).") from None
        except Exception as err:  # XacroException, NameError from an expression, ...
            stack = [f for f in (xacro.filestack or []) if f]
            where = stack[-1] if stack else p
            msg = brief(err)
            raise ModelError(f"{where}: xacro: {msg}.") from None


__all__ = ["MAX_DEPTH", "expand_xacro"]
