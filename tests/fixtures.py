"""Where the tests' fixture files are, found in one place: example-robot-data's robot models and
the shared data (``../shared/data`` beside the checkout, as CI has it).

A fixture that is missing fails the test that needs it, with a message saying how to get it; no
test skips for a missing fixture.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: Inside a site-packages folder: where the example-robot-data wheel (a cmeel package) puts them.
_ERD_SUBDIR = Path("cmeel.prefix") / "share" / "example-robot-data" / "robots"


def _find_shared() -> Path | None:
    # beside the checkout; from a git worktree under a folder of worktrees, one level further up
    for cand in (REPO.parent / "shared", REPO.parent.parent / "shared"):
        if (cand / "data").is_dir():
            return cand.resolve()
    return None


def _find_erd() -> Path | None:
    roots = [Path(p) for p in sys.path if p]
    try:
        import pinocchio  # the same wheel family: its site-packages holds cmeel.prefix too

        roots += list(Path(pinocchio.__file__).resolve().parents)
    except ImportError:  # pragma: no cover - pin is a test dependency
        pass
    for root in roots:
        cand = root / _ERD_SUBDIR
        if cand.is_dir():
            return cand
    return None


SHARED: Path | None = _find_shared()
ERD_ROBOTS: Path | None = _find_erd()


def shared_data() -> Path:
    """../shared/data, or the test fails saying where it should be."""
    if SHARED is None:
        pytest.fail(
            f"the shared test data are missing: expected {REPO.parent / 'shared' / 'data'} "
            "(CI clones the shared folder beside the repository)",
            pytrace=False,
        )
    return SHARED / "data"


def third_party() -> Path:
    """The third-party logs (../shared/data/third_party)."""
    d = shared_data() / "third_party"
    if not d.is_dir():
        pytest.fail(f"{d} is missing (the third-party logs of the shared data)", pytrace=False)
    return d


def erd_robots() -> Path:
    """example-robot-data's robots folder, or the test fails saying how to install it."""
    if ERD_ROBOTS is None:
        pytest.fail(
            "example-robot-data is not installed: pip install '.[test]' (looked for "
            f"{_ERD_SUBDIR} in site-packages)",
            pytrace=False,
        )
    return ERD_ROBOTS


def erd_urdf(rel: str) -> Path:
    """One URDF of example-robot-data, e.g. 'ur_description/urdf/ur5_robot.urdf'."""
    p = erd_robots() / rel
    if not p.is_file():
        pytest.fail(f"{p} is missing from example-robot-data", pytrace=False)
    return p


UR5 = "ur_description/urdf/ur5_robot.urdf"
PANDA = "panda_description/urdf/panda.urdf"
