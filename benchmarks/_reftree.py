"""The reference source tree a benchmark compares against: a folder holding the package, or a
git revision of this repository extracted to a temporary folder (no machine-specific paths)."""

from __future__ import annotations

import subprocess
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def reference_src(spec: str) -> str:
    """'' -> '' (no reference); an existing folder -> itself; otherwise a git revision of this
    repository, whose src/ is extracted into a temporary folder, and that folder's src/."""
    if not spec:
        return ""
    if Path(spec).is_dir():
        return str(Path(spec).resolve())
    tar = subprocess.run(
        ["git", "-C", str(REPO), "archive", spec, "src"], capture_output=True, check=True
    ).stdout
    out = Path(tempfile.mkdtemp(prefix="bench_ref_"))
    with tarfile.open(fileobj=BytesIO(tar)) as t:
        t.extractall(out, filter="data")
    return str(out / "src")
