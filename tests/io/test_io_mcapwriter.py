"""McapWriter's fast paths give the same bytes as its plain ones: chunks packed on helper threads
(workers) versus inline, and chunks joined from record runs versus laid out message by message;
and the file reads back with the mcap library, message for message."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.io import mcap_raw
from collision_sensing.io.mcap_raw import McapWriter, Messages


def _groups(seed: int) -> list[Messages]:
    """A fixed-size channel at 1 kHz, a few variable-size messages between its samples (some at
    the same stamps: the stable merge must keep group order), and a second fixed channel."""
    rng = np.random.default_rng(seed)
    n = 20_000
    t = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    fixed = rng.integers(0, 256, (n, 57), dtype=np.uint8)
    k = 37
    t_ev = np.sort(rng.choice(t, k, replace=False))
    ev = [
        rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes() for _ in range(k)
    ]
    t2 = t[::50] + 7
    other = rng.integers(0, 256, (len(t2), 8), dtype=np.uint8)
    return [
        Messages(1, t, fixed),
        Messages(2, t_ev, ev),
        Messages(3, t2, other, sequence=np.arange(len(t2), dtype=np.uint32)),
    ]


def _write(groups: list[Messages], **kw: object) -> bytes:
    f = io.BytesIO()
    w = McapWriter(f, chunk_size=64 * 1024, **kw)  # type: ignore[arg-type]
    sid = w.add_schema("a/msg/A", "ros2msg", b"int32 x")
    for cid in (1, 2, 3):
        w.add_channel(f"/t{cid}", "cdr", sid, {}, cid)
    w.write_messages(groups[:2])
    w.add_metadata("between", {"k": "v"})  # a direct write while chunks may be in flight
    w.add_attachment_body(mcap_raw.attachment_body(5, 6, "a.txt", "text/plain", b"hello"))
    w.write_messages(groups[2:])
    w.finish()
    return f.getvalue()


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_helper_threads_give_the_same_bytes(compression: str) -> None:
    groups = _groups(1)
    inline = _write(groups, compression=compression, workers=0)
    assert _write(groups, compression=compression, workers=2) == inline
    assert _write(groups, compression=compression, workers=1) == inline


def test_record_runs_give_the_same_bytes_as_the_layout_path(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    groups = _groups(2)
    monkeypatch.setattr(mcap_raw, "RUN_MIN_MESSAGES", 1)  # every call joins runs
    runs = _write(groups, compression="none")
    monkeypatch.setattr(mcap_raw, "RUN_MIN_MESSAGES", 10**9)  # never
    laid_out = _write(groups, compression="none")
    assert runs == laid_out


def test_prebuilt_records_give_the_same_bytes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Payloads serialised into message_records (as write_annotated does for the wrench)."""
    groups = _groups(4)
    g = groups[0]
    recs = mcap_raw.message_records(g.channel_id, g.log_time, g.payload.shape[1])
    recs[:, mcap_raw.MESSAGE_HEADER.itemsize :] = g.payload
    view = recs[:, mcap_raw.MESSAGE_HEADER.itemsize :]
    prebuilt = [Messages(g.channel_id, g.log_time, view, records=recs), *groups[1:]]
    plain = _write(groups, compression="none")
    assert _write(prebuilt, compression="none") == plain
    monkeypatch.setattr(mcap_raw, "RUN_MIN_MESSAGES", 10**9)  # the layout path takes the view
    assert _write(prebuilt, compression="none") == plain


def test_written_file_reads_back_in_order() -> None:
    from mcap.reader import make_reader

    groups = _groups(3)
    data = _write(groups, compression="zstd", workers=2, level=1)
    reader = make_reader(io.BytesIO(data))
    got: dict[int, list[tuple[int, int, bytes]]] = {1: [], 2: [], 3: []}
    for _s, ch, m in reader.iter_messages(log_time_order=False):
        got[ch.id].append((m.log_time, m.sequence, bytes(m.data)))
    for g in groups:
        rows = got[g.channel_id]
        assert [r[0] for r in rows] == np.asarray(g.log_time).tolist()
        payloads = (
            [bytes(p) for p in g.payload]
            if not isinstance(g.payload, np.ndarray)
            else [p.tobytes() for p in g.payload]
        )
        assert [r[2] for r in rows] == payloads
        seq = [0] * len(rows) if g.sequence is None else g.sequence.tolist()
        assert [r[1] for r in rows] == seq
    stats = reader.get_summary().statistics
    assert stats.message_count == sum(len(g.log_time) for g in groups)
    assert stats.channel_message_counts == {g.channel_id: len(g.log_time) for g in groups}
    assert stats.metadata_count == 1 and stats.attachment_count == 1


def test_annotated_copy_is_the_same_with_and_without_helper_threads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """One core (no helpers: new messages serialised and chunks packed inline) or several: the
    annotated MCAP is the same file, byte for byte."""
    from collision_sensing.core.types import Event
    from collision_sensing.io import write_annotated, write_log, writer

    n = 6000
    rng = np.random.default_rng(5)
    t = 10**9 + np.arange(n, dtype=np.int64) * 10**6
    src = write_log(
        tmp_path / "in.mcap", "mcap", ft_t_ns=t, wrench=rng.normal(size=(n, 6)),
        ft_frame="ft_sensor", joint_t_ns=t + 7, joint_names=list("abc"),
        joint_position=rng.normal(size=(n, 3)), chunk_size=32 * 1024,
    )  # fmt: skip
    events = [
        Event(
            event=k,
            log="in",
            t_onset_ns=int(t[s]),
            t_end_ns=int(t[s + 50]),
            t_peak_ns=int(t[s + 20]),
            link="b",
            frame="ft_sensor",
            point=(0.1, 0.2, 0.3 + k),
            force=(1.0, -2.0, 3.0),
            normal=(0.0, 0.0, 1.0),
            link_point=(0.0, 0.1, 0.0),
            point_std_mm=1.5,
            ambiguous=bool(k % 2),
            direction_std_deg=0.5,
            candidates=("b", "c") if k % 2 else (),
        )
        for k, s in enumerate(range(100, n - 100, 700))
    ]
    ext = rng.normal(size=(n, 6))

    def annotate(name: str) -> bytes:
        out = tmp_path / name
        write_annotated(src, out, ext_t_ns=t, ext_wrench=ext, frame="ft_sensor", events=events,
                        chunk_size=64 * 1024)  # fmt: skip
        return out.read_bytes()

    threaded = annotate("threads.mcap")
    monkeypatch.setattr(writer, "PACK_THREADS", 0)
    assert annotate("inline.mcap") == threaded
