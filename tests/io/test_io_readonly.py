"""Reading a log never changes its folder: a WAL-mode rosbag2 sqlite3 file opened read-only would
get -shm/-wal files beside it unless it is opened immutable."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from collision_sensing.errors import MissingChannelError
from collision_sensing.io.open import open_log


def test_wal_mode_sqlite_bag_is_read_without_touching_its_folder(
    tmp_path: Path, third_party: Path
) -> None:
    src = third_party / "rosbag2" / "sqlite3_talker"
    bag = tmp_path / "talker"
    bag.mkdir()
    for f in ("metadata.yaml", "talker.db3"):
        shutil.copy(src / f, bag / f)
    assert (bag / "talker.db3").read_bytes()[18:20] == b"\x02\x02"  # the header says WAL mode
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(MissingChannelError):  # a talker bag has no F/T channel; it was read
        open_log(bag)
    after = {p.name: p.read_bytes() for p in bag.iterdir()}
    assert after == before
