"""ROS 2 bags: metadata.yaml, and sqlite3 storage listed and fed to decoders in batches.

sqlite3 rows are fetched a few thousand at a time and joined into one buffer per batch, so the
fixed-layout decoders work on them as on an MCAP chunk. (ROS 1 bags: `ros1_bulk`.)
"""

from __future__ import annotations

import sqlite3
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogReadError, brief
from .channels import ChannelInfo
from .decode import Decoder
from .scan import DecoderFactory, Scan, Scanner

BATCH = 8192


def _join(payloads: list[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lens = np.fromiter((len(p) for p in payloads), np.int64, len(payloads))
    starts = np.zeros(len(lens), np.int64)
    if len(lens) > 1:
        starts[1:] = np.cumsum(lens)[:-1]
    return np.frombuffer(b"".join(payloads), np.uint8), starts, lens


# --------------------------------------------------------------------------- sqlite3


def _text(raw: bytes) -> str:
    # A damaged page can hold bytes that are not UTF-8 in a text column (topic, type names).
    return raw.decode("utf-8", "replace")


def connect_sqlite(db: Path) -> sqlite3.Connection:
    """A read-only connection to a rosbag2 sqlite3 file; LogReadError when it is not one."""
    try:
        # immutable: a WAL-mode bag opened read-only would otherwise get -shm/-wal files beside it
        # (the input folder modified); a recorded bag does not change under us.
        con = sqlite3.connect(f"{db.resolve().as_uri()}?mode=ro&immutable=1", uri=True)
        con.text_factory = _text
        con.execute("SELECT name FROM sqlite_master LIMIT 1").fetchall()
    except sqlite3.Error as err:
        raise LogReadError(f"Could not open {db} as a ROS 2 sqlite3 bag: {brief(err)}.") from err
    return con


def sqlite_channels(db: Path) -> list[ChannelInfo]:
    """Topics of a rosbag2 sqlite3 file, with counts and time spans (received times)."""
    con = connect_sqlite(db)
    try:
        topics = con.execute("SELECT id, name, type, serialization_format FROM topics").fetchall()
        stats = {
            r[0]: r[1:]
            for r in con.execute(
                "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages "
                "GROUP BY topic_id"
            )
        }
    except sqlite3.Error as err:
        raise LogReadError(f"{db} is not a readable ROS 2 sqlite3 bag: {brief(err)}.") from err
    finally:
        con.close()
    out = []
    for tid, name, msgtype, fmt in topics:
        info = ChannelInfo(str(name), str(msgtype), str(fmt or "cdr"), "", ids={int(tid)})
        if tid in stats:
            n, lo, hi = stats[tid]
            info.note_times(int(n), int(lo), int(hi))
        out.append(info)
    return out


def sqlite_decode(
    db: Path,
    decoders: Mapping[str, Decoder],
    compression: str = "",
) -> list[str]:
    """Feed every message of the decoders' topics to them; returns notes on damage."""
    notes: list[str] = []
    con = connect_sqlite(db)
    decompress = None
    if compression == "zstd":
        import zstandard

        dctx = zstandard.ZstdDecompressor()

        def decompress(b: bytes) -> bytes:
            return dctx.decompress(b, max_output_size=1 << 30)

    try:
        ids = {str(r[1]): int(r[0]) for r in con.execute("SELECT id, name FROM topics")}
        for topic, dec in decoders.items():
            if topic not in ids:
                continue
            cur = con.execute(
                "SELECT data FROM messages WHERE topic_id = ? ORDER BY timestamp, id", (ids[topic],)
            )
            n = 0
            try:
                while rows := cur.fetchmany(BATCH):
                    payloads = [r[0] for r in rows]
                    if decompress is not None:
                        payloads = [decompress(p) for p in payloads]
                    dec.add(*_join(payloads))
                    n += len(rows)
            except sqlite3.DatabaseError as err:
                notes.append(
                    f"{db}: {topic} is damaged after {n} messages ({brief(err)}); used those."
                )
    except sqlite3.Error as err:
        raise LogReadError(f"{db} is not a readable ROS 2 sqlite3 bag: {brief(err)}.") from err
    except Exception as err:  # zstandard errors on damaged per-message compression
        raise LogReadError(f"Could not read {db}: {brief(err)}.") from err
    finally:
        con.close()
    return notes


# --------------------------------------------------------------------------- ROS 2 bag directory


def bag2_metadata(bag: Path) -> dict[str, Any]:
    """The rosbag2_bagfile_information mapping of `bag/metadata.yaml`."""
    import yaml

    meta = bag / "metadata.yaml"
    try:
        doc = yaml.safe_load(meta.read_text())
        info = doc["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
        raise LogReadError(f"Could not read {meta}: {brief(err)}.") from err
    if not isinstance(info, dict):
        raise LogReadError(f"{meta} has no rosbag2_bagfile_information mapping.")
    return info


def bag2_files(bag: Path) -> tuple[list[Path], str, str]:
    """(storage files in order, storage id, per-message compression or "") of a ROS 2 bag dir."""
    info = bag2_metadata(bag)
    rel = info.get("relative_file_paths") or []
    files = [bag / str(r) for r in rel]
    if info.get("compression_mode", "") == "FILE" and info.get("compression_format"):
        raise LogReadError(
            f"{bag} is compressed per file ({info['compression_format']}); decompress it first "
            "(ros2 bag convert)."
        )
    comp = (
        str(info.get("compression_format") or "")
        if info.get("compression_mode") == "MESSAGE"
        else ""
    )
    if not files:
        files = sorted(bag.glob("*.db3")) or sorted(bag.glob("*.mcap"))
    missing = [str(f.name) for f in files if not f.exists()]
    if missing:
        raise LogReadError(
            f"{bag}: storage file(s) listed in metadata.yaml are missing: {', '.join(missing)}."
        )
    return files, str(info.get("storage_identifier", "")), comp


def scan_sqlite(
    db: Path,
    make_decoder: DecoderFactory | None = None,
    *,
    compression: str = "",
    channels: list[ChannelInfo] | None = None,
) -> Scan:
    """List a rosbag2 sqlite3 file (or take its `channels` listed before) and feed the messages of
    every channel make_decoder gives a decoder to it; compression: the bag's per-message
    compression ("" or "zstd")."""
    sc = Scanner(db, make_decoder)
    mine: dict[str, Decoder] = {}
    for info in sqlite_channels(db) if channels is None else channels:
        dec = sc.add_channel(min(info.ids), info)
        if dec is not None:
            dec.expected += info.count
            mine[info.topic] = dec
    if make_decoder is not None:
        sc.out.notes.extend(sqlite_decode(db, mine, compression))
    sc.out.complete = True
    return sc.out
