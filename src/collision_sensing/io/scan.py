"""The reader protocol the storage formats share: the storage format of a file (chosen once, from
its first bytes), the decoder factory, and one `Scan` result filled by one scanner base.

A scan streams a file once: every channel found is registered (its decoder made by the factory),
and every located batch of payloads is counted, timed and handed to the channel's decoder as
(buffer, starts, lengths). `mcap_bulk`, `ros1_bulk` and `bags` (sqlite3) do the format's part.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from ..errors import LogReadError
from . import mcap_raw, ros1_write
from .channels import ChannelInfo
from .decode import Decoder

#: make_decoder(info): the decoder of a channel, or None to count its messages only.
DecoderFactory = Callable[[ChannelInfo], "Decoder | None"]

#: The first bytes of a sqlite3 database file.
SQLITE_MAGIC = b"SQLite format 3\x00"


class Storage(Enum):
    """The storage format of one log file (a ROS 2 bag directory holds MCAP or sqlite3 files)."""

    MCAP = "mcap"
    ROS1 = "ros1"
    SQLITE = "sqlite"

    @classmethod
    def of(cls, path: Path) -> Storage:
        """The format of the file at `path`, from its content; LogReadError when cs cannot read
        it."""
        try:
            with open(path, "rb") as f:
                head = f.read(16)
        except OSError as err:
            raise LogReadError(f"Could not open {path}: {err.strerror or err}.") from err
        if head[:8] == mcap_raw.MAGIC:
            return cls.MCAP
        if head.startswith(ros1_write.MAGIC[:-1]):  # the version line, before its newline
            return cls.ROS1
        if head.startswith(SQLITE_MAGIC):
            return cls.SQLITE
        if not head:
            raise LogReadError(f"{path} is empty.")
        raise LogReadError(
            f"{path} is not a log cs can read: not MCAP, a ROS 1 bag, a ROS 2 bag directory or a "
            f"sqlite3 bag file (it starts with {head[:8]!r})."
        )


@dataclass
class Scan:
    """What a scan of one file found: channels by id (with counts and log-time spans), their
    decoders, notes on damage, chunks and messages read, whether it read to a proper end.

    bytes_used, size: how far an MCAP file was read, of how many bytes; connections: a ROS 1
    bag's connection header fields by connection id.
    """

    path: str
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    decoders: dict[int, Decoder] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    n_chunks: int = 0
    n_messages: int = 0
    complete: bool = False
    bytes_used: int = 0
    size: int = 0
    connections: dict[int, dict[str, bytes]] = field(default_factory=dict)


def span_read(out: Scan) -> str:
    """', the first 4.1 s of messages (t = 12.000 to 16.100 s)': the log time the part read
    spans, or '' when it holds no message."""
    firsts = [c.t_first_ns for c in out.channels.values() if c.t_first_ns is not None]
    lasts = [c.t_last_ns for c in out.channels.values() if c.t_last_ns is not None]
    if not firsts or not lasts:
        return ""
    t0, t1 = min(firsts), max(lasts)
    return (
        f", the first {(t1 - t0) * 1e-9:.1f} s of messages "
        f"(t = {t0 * 1e-9:.3f} to {t1 * 1e-9:.3f} s)"
    )


class Scanner:
    """The part of a scan every format shares: registering channels, counting and delivering
    located payloads. A format's scanner subclasses it and fills `out`."""

    def __init__(self, path: str | os.PathLike[str], make_decoder: DecoderFactory | None) -> None:
        self.path = os.fspath(path)
        self.make_decoder = make_decoder
        self.out = Scan(self.path)

    def add_channel(self, cid: int, info: ChannelInfo) -> Decoder | None:
        """Register a new channel and make its decoder (None: count only)."""
        self.out.channels[cid] = info
        if self.make_decoder is None:
            return None
        dec = self.make_decoder(info)
        if dec is not None:
            self.out.decoders[cid] = dec
        return dec

    def count(self, cid: int, t_ns: np.ndarray) -> None:
        """Listing only: messages of a known channel at log times t_ns (n,), from an index."""
        if len(t_ns):
            self.out.channels[cid].note_times(len(t_ns), int(t_ns.min()), int(t_ns.max()))
        self.out.n_messages += len(t_ns)

    def deliver(
        self, buf: np.ndarray, cid: int, starts: np.ndarray, lens: np.ndarray, t_ns: np.ndarray
    ) -> bool:
        """Payloads buf[starts[i] : starts[i] + lens[i]] of channel cid at log times t_ns, to its
        decoder; False (and only counted) when the channel is unknown or the batch empty."""
        self.out.n_messages += len(starts)
        info = self.out.channels.get(cid)
        if info is None or not len(starts):
            return False  # a message on an undefined channel: nothing can decode it
        info.note_times(len(t_ns), int(t_ns.min()), int(t_ns.max()))
        dec = self.out.decoders.get(cid)
        if dec is not None:
            dec.add(buf, starts, lens)
        return True


def index_gaps(starts: np.ndarray, ends: np.ndarray, n: int) -> list[tuple[int, int]] | None:
    """The byte ranges of a chunk of n bytes not covered by its indexed records [starts, ends)
    (any order): what an index leaves to walk. None when the records overlap or run past n."""
    order = np.argsort(starts, kind="stable")
    starts, ends = starts[order], ends[order]
    if ends[-1] > n or np.any(ends[:-1] > starts[1:]):
        return None
    gap_starts = np.concatenate([[0], ends])
    gap_ends = np.concatenate([starts, [n]])
    return [
        (int(gap_starts[g]), int(gap_ends[g]))
        for g in np.nonzero(gap_ends > gap_starts)[0].tolist()
    ]


__all__ = ["DecoderFactory", "Scan", "Scanner", "Storage", "index_gaps"]
