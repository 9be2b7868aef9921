"""Per-channel decoders that turn batches of raw payloads into growing numpy arrays.

A batch is (buf, starts, lengths): payload i is buf[starts[i] : starts[i] + lengths[i]], buf a 1-D
uint8 array (a decompressed MCAP chunk, or payloads joined from a bag). Payloads that match a known
fixed layout are decoded in bulk; the rest go through rosbags one by one.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from . import rosmsg
from .rosmsg import Layout

#: How many distinct layouts one batch may introduce before the rest is decoded one by one.
MAX_NEW_LAYOUTS_PER_BATCH = 16
#: Layouts remembered across batches (most recent first), so each batch tries only a few.
MAX_CACHED_LAYOUTS = 32


def _grow(arr: np.ndarray, rows: int, fill: float | None = None) -> np.ndarray:
    """arr with at least `rows` rows (in place when the allocator allows), new rows = fill."""
    old = arr.shape[0]
    if rows <= old:
        return arr
    if old == 0:  # first allocation: np.empty does not touch the pages (resize would zero them)
        out = np.empty((rows, *arr.shape[1:]), arr.dtype)
    elif arr.flags.owndata and arr.flags.c_contiguous and arr.base is None:
        arr.resize((rows, *arr.shape[1:]), refcheck=False)
        out = arr
    else:
        out = np.empty((rows, *arr.shape[1:]), arr.dtype)
        out[:old] = arr
    if fill is not None:
        out[old:] = fill
    return out


def _trim(arr: np.ndarray, rows: int) -> np.ndarray:
    if arr.shape[0] == rows:
        return arr
    if arr.flags.owndata and arr.flags.c_contiguous and arr.base is None:
        arr.resize((rows, *arr.shape[1:]), refcheck=False)
        return arr
    out: np.ndarray = arr[:rows].copy()
    return out


class Decoder:
    """Base: layout matching and bookkeeping; subclasses store fields."""

    def __init__(self, topic: str, msgtype: str, encoding: str, expected: int = 0) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.encoding = encoding
        self.n = 0
        self.cap = 0
        self.expected = int(expected)
        self.layouts: list[Layout] = []
        self.bad = 0  # messages the generic deserialiser could not read either
        self.n_generic = 0
        self.t_ns = np.empty(0, np.int64)
        self.valid = np.empty(0, bool)
        self._hi = 0

    # -- storage
    def _reserve(self, rows: int) -> None:
        if rows <= self.cap:
            return
        # Preallocate exactly when the count is known (summary, index); else grow geometrically.
        cap = self.expected if self.expected >= rows else max(rows, int(self.cap * 1.5) + 1024)
        self.t_ns = _grow(self.t_ns, cap)
        self.valid = _grow(self.valid, cap)
        self._grow_fields(cap)
        self.cap = cap

    def _grow_fields(self, cap: int) -> None:
        raise NotImplementedError

    # -- decoding
    def add(self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> None:
        """Decode a batch of payloads (appended in the given order)."""
        n = len(starts)
        if n == 0:
            return
        starts = np.asarray(starts, np.int64)
        lengths = np.asarray(lengths, np.int64)
        base = self.n
        self._reserve(base + n)
        self._hi = base + n  # rows up to here may be written by this batch
        self.valid[base : base + n] = True
        pending = np.arange(n, dtype=np.int64)
        for layout in list(self.layouts):
            if not len(pending):
                break
            pending = self._try(layout, buf, starts, lengths, pending, base)
        new = 0
        while len(pending) and new < MAX_NEW_LAYOUTS_PER_BATCH:
            i = int(pending[0])
            payload = buf[starts[i] : starts[i] + lengths[i]].tobytes()
            found = rosmsg.layout_of(payload, self.msgtype, self.encoding)
            if found is None:
                self._generic(payload, base + i)
                pending = pending[1:]
                continue
            new += 1
            self.layouts.insert(0, found)
            del self.layouts[MAX_CACHED_LAYOUTS:]
            before = len(pending)
            pending = self._try(found, buf, starts, lengths, pending, base)
            if len(pending) == before:  # cannot happen for a well-formed template; be safe
                self._generic(payload, base + i)
                pending = pending[1:]
        for i in pending.tolist():
            self._generic(buf[starts[i] : starts[i] + lengths[i]].tobytes(), base + i)
        self.n = base + n

    def _try(
        self,
        layout: Layout,
        buf: np.ndarray,
        starts: np.ndarray,
        lengths: np.ndarray,
        pending: np.ndarray,
        base: int,
    ) -> np.ndarray:
        extra = lengths[pending] - layout.size
        cand = pending[(extra >= 0) & (extra < 8)]
        if not len(cand):
            return pending
        block = rosmsg.rows_view(buf, starts[cand], layout.size)
        ok = rosmsg.block_matches(block, layout)
        if ok.all():
            good = cand
        else:
            good, block = cand[ok], block[ok]
        if not len(good):
            return pending
        self._bulk(layout, block, base + good)
        if len(good) == len(pending):
            return pending[:0]
        keep = np.ones(len(pending), bool)
        keep[np.searchsorted(pending, good)] = False
        return pending[keep]

    def _generic(self, payload: bytes, row: int) -> None:
        self.n_generic += 1
        try:
            msg = rosmsg.generic_decode(payload, self.msgtype, self.encoding)
            self._store_msg(msg, row)
        except (
            Exception
        ):  # rosbags raises many kinds on malformed bytes; count and drop the message
            self.bad += 1
            self.valid[row] = False

    def _bulk(self, layout: Layout, block: np.ndarray, rows: np.ndarray) -> None:
        """Store an (n, size) block of payloads that match `layout` at these rows."""
        raise NotImplementedError

    def _store_msg(self, msg: Any, row: int) -> None:
        raise NotImplementedError

    # -- result
    def _finish_order(self) -> np.ndarray | None:
        """Row selection that drops undecodable rows and sorts by stamp (None: keep as is)."""
        n = self.n
        keep = None if self.valid[:n].all() else np.nonzero(self.valid[:n])[0]
        t = self.t_ns[:n] if keep is None else self.t_ns[keep]
        if len(t) > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind="stable")
            return order if keep is None else keep[order]
        return keep


def _rows_slice(rows: np.ndarray) -> slice | np.ndarray:
    if len(rows) and int(rows[-1]) - int(rows[0]) + 1 == len(rows):
        return slice(int(rows[0]), int(rows[-1]) + 1)
    return rows


class WrenchDecoder(Decoder):
    """geometry_msgs/WrenchStamped -> t_ns (T,), wrench (T, 6), frame id counts."""

    def __init__(self, topic: str, encoding: str, expected: int = 0) -> None:
        super().__init__(topic, rosmsg.WRENCH, encoding, expected)
        self.wrench = np.empty((0, 6), np.float64)
        self.frames: Counter[str] = Counter()

    def _grow_fields(self, cap: int) -> None:
        self.wrench = _grow(self.wrench, cap)

    def _bulk(self, layout: Layout, block: np.ndarray, rows: np.ndarray) -> None:
        r = _rows_slice(rows)
        self.t_ns[r] = rosmsg.block_stamps(block, layout)
        self.wrench[r] = rosmsg.block_field(block, layout, "wrench")
        self.frames[layout.frame_id] += len(rows)

    def _store_msg(self, msg: Any, row: int) -> None:
        f, m = msg.wrench.force, msg.wrench.torque
        self.wrench[row] = (f.x, f.y, f.z, m.x, m.y, m.z)
        self.t_ns[row] = rosmsg.stamp_ns(msg)
        self.frames[str(msg.header.frame_id)] += 1

    def result(self) -> tuple[np.ndarray, np.ndarray, Counter[str]]:
        sel = self._finish_order()
        if sel is None:
            return _trim(self.t_ns, self.n), _trim(self.wrench, self.n), self.frames
        return self.t_ns[sel], self.wrench[sel], self.frames


class JointDecoder(Decoder):
    """sensor_msgs/JointState -> t_ns, names (union, first seen first), position/velocity/effort.

    Columns follow `names`; NaN where a message lacks a joint or a field. velocity/effort stay
    None until some message carries them.
    """

    def __init__(self, topic: str, encoding: str, expected: int = 0) -> None:
        super().__init__(topic, rosmsg.JOINT_STATE, encoding, expected)
        self.names: list[str] = []
        self.col: dict[str, int] = {}
        self.fields: dict[str, np.ndarray | None] = {
            "position": None,
            "velocity": None,
            "effort": None,
        }

    def _grow_fields(self, cap: int) -> None:
        # New rows stay uninitialised: each batch writes every column of its rows or NaN.
        for key, arr in self.fields.items():
            if arr is not None:
                self.fields[key] = _grow(arr, cap)

    def _columns(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        new = [nm for nm in dict.fromkeys(names) if nm not in self.col]
        if new:
            for nm in new:
                self.col[nm] = len(self.names)
                self.names.append(nm)
            for key, arr in self.fields.items():
                if arr is not None:
                    pad = np.full((arr.shape[0], len(new)), np.nan)
                    self.fields[key] = np.concatenate([arr, pad], axis=1)
        return np.fromiter((self.col[nm] for nm in names), np.int64, len(names))

    def _field(self, key: str) -> np.ndarray:
        arr = self.fields[key]
        if arr is None:
            # Rows decoded before this field first appeared lack it: NaN up to this batch's end.
            arr = np.empty((self.cap, len(self.names)))
            arr[: self._hi] = np.nan
            self.fields[key] = arr
        return arr

    def _bulk(self, layout: Layout, block: np.ndarray, rows: np.ndarray) -> None:
        cols = self._columns(layout.names)
        r = _rows_slice(rows)
        self.t_ns[r] = rosmsg.block_stamps(block, layout)
        identity = len(cols) == len(self.names) and bool(np.all(cols == np.arange(len(cols))))
        n_names = len(layout.names)
        for key in ("position", "velocity", "effort"):
            count = layout.fields[key][2]
            if count == 0:
                if self.fields[key] is not None:
                    self.fields[key][r] = np.nan  # type: ignore[index]
                continue
            vals = rosmsg.block_field(block, layout, key)
            k = min(count, n_names)  # arrays longer than the name list carry no name: drop
            arr = self._field(key)
            if identity and k == n_names:
                arr[r] = vals[:, :k]
            else:
                arr[r] = np.nan
                arr[np.asarray(rows)[:, None], cols[None, :k]] = vals[:, :k]

    def _store_msg(self, msg: Any, row: int) -> None:
        names = [str(nm) for nm in msg.name]
        cols = self._columns(names)
        self.t_ns[row] = rosmsg.stamp_ns(msg)
        for key in ("position", "velocity", "effort"):
            vals = np.asarray(getattr(msg, key), np.float64)
            k = min(len(vals), len(cols))
            if k:
                arr = self._field(key)
                arr[row] = np.nan
                arr[row, cols[:k]] = vals[:k]
            elif self.fields[key] is not None:
                self.fields[key][row] = np.nan  # type: ignore[index]

    def result(
        self,
    ) -> tuple[np.ndarray, tuple[str, ...], dict[str, np.ndarray | None]]:
        sel = self._finish_order()
        out: dict[str, np.ndarray | None] = {}
        for key, arr in self.fields.items():
            if arr is None:
                out[key] = None
            else:
                out[key] = _trim(arr, self.n) if sel is None else arr[sel]
        if out["position"] is None:
            out["position"] = np.full(
                (self.n if sel is None else len(sel), len(self.names)), np.nan
            )
        t = _trim(self.t_ns, self.n) if sel is None else self.t_ns[sel]
        return t, tuple(self.names), out


class StringDecoder(Decoder):
    """std_msgs/String: keeps the first message's text (the URDF on /robot_description)."""

    def __init__(self, topic: str, encoding: str, expected: int = 0) -> None:
        super().__init__(topic, rosmsg.STRING, encoding, expected)
        self.text: str | None = None

    def _grow_fields(self, cap: int) -> None:
        pass

    def add(self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> None:
        if self.text is not None or not len(starts):
            self.n += len(starts)
            return
        s, n = int(starts[0]), int(lengths[0])
        payload = buf[s : s + n].tobytes()
        # By hand first: rosbags' typestore costs ~0.3 s to build, for one string.
        self.text = rosmsg.parse_string(payload, self.encoding)
        if self.text is None:
            try:
                msg = rosmsg.generic_decode(payload, self.msgtype, self.encoding)
                self.text = str(msg.data)
            except Exception:  # a malformed description is reported as missing, not fatal
                self.bad += 1
        self.n += len(starts)


def decoder_for(topic: str, msgtype: str, encoding: str, expected: int = 0) -> Decoder | None:
    """The decoder for a channel of this type and encoding ("cdr" or "ros1"), or None."""
    if encoding not in ("cdr", "ros1"):
        return None
    cls = {
        rosmsg.WRENCH: WrenchDecoder,
        rosmsg.JOINT_STATE: JointDecoder,
        rosmsg.STRING: StringDecoder,
    }
    kind = cls.get(rosmsg.normalize_msgtype(msgtype))
    return None if kind is None else kind(topic, encoding, expected)
