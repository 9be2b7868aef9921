"""The committed sample logs regenerate byte for byte from the commands in sample_logs/README.md."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from collision_sensing.cli.app import main
from collision_sensing.sim import companion_paths

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"


def _commands() -> list[list[str]]:
    text = (SAMPLES / "README.md").read_text(encoding="utf-8")
    return [shlex.split(line)[1:] for line in text.splitlines() if line.startswith("cs simulate ")]


def _files(log: Path) -> list[Path]:
    truth, toml = companion_paths(log)
    logs = sorted(p for p in log.rglob("*") if p.is_file()) if log.is_dir() else [log]
    return [*logs, truth, toml]


def test_readme_lists_every_sample_log() -> None:
    cmds = _commands()
    assert len(cmds) == 6
    outs = {Path(c[1]).name for c in cmds}

    # `cs localize` writes LOG.annotated.mcap beside its input (the README's first command does so
    # here): those are outputs, not sample logs.
    def shipped(p: Path) -> bool:
        return not p.name.endswith(".annotated.mcap")

    on_disk = {p.name for p in SAMPLES.iterdir()
               if shipped(p) and (p.suffix in (".mcap", ".bag") or p.is_dir())}  # fmt: skip
    assert outs == on_disk
    total = sum(p.stat().st_size for p in SAMPLES.rglob("*") if p.is_file() and shipped(p))
    assert total <= 8 * 1024 * 1024


@pytest.mark.parametrize("args", _commands(), ids=lambda a: Path(a[1]).name)
def test_sample_log_regenerates_identically(
    args: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    committed = REPO / args[1]
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code in (0, None)
    fresh = tmp_path / args[1]
    old, new = _files(committed), _files(fresh)
    assert [p.relative_to(REPO) for p in old] == [p.relative_to(tmp_path) for p in new]
    for a, b in zip(old, new, strict=True):
        assert a.read_bytes() == b.read_bytes(), (
            f"{a.relative_to(REPO)} differs from a fresh `cs {shlex.join(args)}`; if the change is "
            "deliberate, regenerate the sample logs as sample_logs/README.md says."
        )


def test_same_bytes_with_other_cpu_kernels(tmp_path: Path) -> None:
    """Forcing numpy's SIMD kernels and OpenBLAS down to baseline changes last bits of sin, cos
    and matrix products; the logged bytes must not change (values are rounded to resolutions)."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy < 2
        from numpy.core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    found = [k for k in __cpu_dispatch__ if __cpu_features__.get(k)]
    args = next(a for a in _commands() if a[1].endswith("paper_moving.mcap"))
    env = {
        **os.environ,
        "NPY_DISABLE_CPU_FEATURES": " ".join(found),
        "OPENBLAS_CORETYPE": "Sandybridge",
        "PYTHONPATH": str(REPO / "src"),
    }
    code = "import sys; from collision_sensing.cli.app import main; main(sys.argv[1:])"
    subprocess.run([sys.executable, "-c", code, *args], cwd=tmp_path, env=env, check=True,
                   capture_output=True)  # fmt: skip
    for a, b in zip(_files(REPO / args[1]), _files(tmp_path / args[1]), strict=True):
        assert a.read_bytes() == b.read_bytes(), f"{a.name} depends on the CPU's kernels"
