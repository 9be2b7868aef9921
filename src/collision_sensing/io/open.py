"""The one entry point for reading logs: detect the format from the content, list the channels,
fill the roles of CONTRACT.md and decode them into a `Recording`.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.types import Recording
from ..errors import CollisionSensingError, LogReadError, MissingChannelError, brief
from . import bags, mcap_bulk, mcap_index, ros1_bulk, rosmsg
from .channels import ROLE_TYPES, ChannelInfo, merge_channels, resolve_roles, shared_roles
from .decode import Decoder, JointDecoder, StringDecoder, WrenchDecoder, decoder_for
from .scan import DecoderFactory, Scan, Storage


class LogWarning(UserWarning):
    """Something in a log was damaged or odd but reading went on (truncation, bad messages)."""


FORMAT_NAMES = {
    "mcap": "MCAP",
    "ros1": "ROS 1 bag",
    "sqlite": "ROS 2 sqlite3 storage",
    "ros2": "ROS 2 bag directory",
}

_FLAGS = {"ft": "--ft-topic", "joints": "--joint-topic", "currents": "--current-topic"}
_TYPE_SHORT = {"ft": "WrenchStamped", "joints": "JointState", "currents": "JointState"}
_ROLE_NAME = {"ft": "F/T sensor", "joints": "joint states", "currents": "motor currents"}


@dataclass
class LogInfo:
    """What `cs info` shows: format, storage files, channels, roles, notes."""

    path: str
    format: str
    files: list[str]
    channels: list[ChannelInfo]
    roles: dict[str, str | None]
    notes: list[str] = field(default_factory=list)
    #: The robot description's text (inspect_log(description=True)), None without one.
    urdf: str | None = None
    #: Listed from the MCAP summaries and indexes alone (no data read).
    from_index: bool = False


#: A log's storage files, each with its format.
Sources = list[tuple[Storage, Path]]


def detect(path: str | os.PathLike[str]) -> tuple[str, Sources, str]:
    """(format, [(storage format, file)], per-message compression) of a log, from its content;
    format is a `FORMAT_NAMES` key ("ros2" for a bag directory, else the file's storage)."""
    p = Path(path)
    if not p.exists():
        raise LogReadError(f"{p} does not exist.")
    if p.is_file() and p.name == "metadata.yaml":
        p = p.parent
    if p.is_dir():
        if not (p / "metadata.yaml").exists():
            raise LogReadError(
                f"{p} is a directory without metadata.yaml, so not a ROS 2 bag; pass the log file."
            )
        files, _storage, comp = bags.bag2_files(p)
        return "ros2", [(Storage.of(f), f) for f in files], comp
    storage = Storage.of(p)
    return storage.value, [(storage, p)], ""


def scan(
    storage: Storage,
    path: Path,
    make_decoder: DecoderFactory | None = None,
    *,
    decode: bool = True,
    preload: mcap_bulk.McapSummary | None = None,
    compression: str = "",
    channels: list[ChannelInfo] | None = None,
    log_time: tuple[int, int] | None = None,
) -> Scan:
    """One storage file read by its format's scanner (make_decoder None: list the channels only).

    decode=False, preload (a summary read before) and log_time (only the chunks logged then):
    MCAP only; compression (per message) and channels (listed before): sqlite3 only.
    """
    if storage is Storage.MCAP:
        return mcap_bulk.scan_mcap(
            path, make_decoder, decode=decode, preload=preload, log_time=log_time
        )
    if storage is Storage.ROS1:
        return ros1_bulk.scan_ros1(path, make_decoder)
    return bags.scan_sqlite(path, make_decoder, compression=compression, channels=channels)


def _wrap(path: Path, err: Exception) -> LogReadError:
    return LogReadError(f"Could not read {path}: {type(err).__name__}: {brief(err)}.")


def inspect_log(
    path: str | os.PathLike[str],
    overrides: Mapping[str, str | None] | None = None,
    *,
    index: bool = True,
    description: bool = False,
) -> LogInfo:
    """Format, channels (topic, type, encoding, count, rate, span) and roles of a log.

    index: an MCAP file with a summary and chunk indexes, a ROS 1 bag with its index section, is
    listed from them without reading its data (`mcap_index`, `ros1_bulk.scan_ros1_indexed`); a
    ROS 2 sqlite3 file is listed by SQL; False streams every file (what finds damage no index
    shows).
    description: also decode the robot description (LogInfo.urdf), from the chunks that hold it.
    """
    fmt, sources, _comp = detect(path)
    notes: list[str] = []
    infos: list[ChannelInfo] = []
    decoders: dict[str, Decoder] = {}
    make = _description_factory(decoders) if description else None
    from_index = True
    for storage, f in sources:
        try:
            sc = None
            if index and storage is Storage.MCAP:
                sc = mcap_index.scan_indexed(f, make)
            elif index and storage is Storage.ROS1:
                sc = ros1_bulk.scan_ros1_indexed(f, make)
            if sc is None:
                from_index = False
                sc = scan(storage, f, make, decode=make is not None)
            notes.extend(sc.notes)
            infos.extend(sc.channels.values())
        except CollisionSensingError:
            raise
        except Exception as err:  # any dependency's error on a damaged file: one line
            raise _wrap(f, err) from err
    channels = merge_channels(infos)
    roles = resolve_roles(channels, overrides)
    rd = decoders.get(roles["robot_description"] or "")
    return LogInfo(
        str(path),
        fmt,
        [str(f) for _, f in sources],
        channels,
        roles,
        notes,
        urdf=rd.text if isinstance(rd, StringDecoder) else None,
        from_index=from_index,
    )


def _description_factory(decoders: dict[str, Decoder]) -> DecoderFactory:
    """Decoders for the string channels the robot description role may take, only."""

    def make(info: ChannelInfo) -> Decoder | None:
        if info.ros_type != rosmsg.STRING or not info.topic.rstrip("/").endswith(
            "robot_description"
        ):
            return None
        if info.topic not in decoders:
            dec = decoder_for(info.topic, info.msgtype, info.encoding)
            if dec is None:
                return None
            decoders[info.topic] = dec
        return decoders[info.topic]

    return make


def list_channels(path: str | os.PathLike[str]) -> list[ChannelInfo]:
    """The channels of a log: topic, type, encoding, count, rate, log-time span."""
    return inspect_log(path).channels


def _listing(channels: list[ChannelInfo]) -> str:
    if not channels:
        return "no channels"
    return ", ".join(f"{c.topic} ({c.ros_type or c.msgtype or '?'})" for c in channels)


def role_error(
    role: str, path: str, channels: list[ChannelInfo], flag: str | None
) -> MissingChannelError:
    opt = _FLAGS[role]
    if flag:
        return MissingChannelError(
            f"no channel {flag} in {path}; it has: {_listing(channels)}; check {opt}."
        )
    why = ""
    if role == "joints":
        named = [c.topic for c in channels if c.ros_type == ROLE_TYPES[role]]
        if named:
            why = f" ({', '.join(named)} named like motor currents, not taken for the joints)"
    return MissingChannelError(
        f"no {_TYPE_SHORT[role]} channel ({_ROLE_NAME[role]}) in {path}{why}; it has: "
        f"{_listing(channels)}; pass {opt}."
    )


def _check_type(role: str, topic: str, path: str, channels: list[ChannelInfo]) -> None:
    found = [c for c in channels if c.topic == topic]
    if not found:
        return
    want = ROLE_TYPES[role]
    if not any(c.ros_type == want for c in found):
        raise MissingChannelError(
            f"channel {topic} in {path} is {found[0].ros_type or found[0].msgtype}, not "
            f"{want}; pass {_FLAGS.get(role, 'another topic')}."
        )
    if not any(c.encoding in ("cdr", "ros1") for c in found):
        raise LogReadError(
            f"channel {topic} in {path} uses message encoding {found[0].encoding!r}; cs reads "
            "ROS 2 CDR and ROS 1 messages."
        )


def check_roles(
    src: str,
    channels: list[ChannelInfo],
    roles: Mapping[str, str | None],
    overrides: Mapping[str, str | None],
) -> None:
    """The one check of the roles (cs localize, cs info --check, every reader): F/T and joints
    present, every topic a flag names present and of the role's type, no channel in two roles;
    MissingChannelError listing what the log has otherwise."""
    for role in ("ft", "joints", "currents"):
        topic, flag = roles.get(role), overrides.get(role)
        if role == "currents" and not flag:
            continue  # optional, and found by name only
        if topic is None or not any(c.topic == topic for c in channels):
            raise role_error(role, src, channels, flag)
        _check_type(role, topic, src, channels)
    twice = shared_roles({k: v for k, v in roles.items() if k in _FLAGS})
    if twice is not None:
        raise MissingChannelError(
            f"channel {twice} in {src} is given for two roles "
            f"({', '.join(_FLAGS[k] for k, v in roles.items() if v == twice and k in _FLAGS)}); "
            "one channel fills one role: pass another topic."
        )


def open_log(
    path: str | os.PathLike[str],
    *,
    ft_topic: str | None = None,
    joint_topic: str | None = None,
    current_topic: str | None = None,
    wrench_sign: float = 1.0,
    log_time: tuple[int, int] | None = None,
) -> Recording:
    """Read a log (MCAP, ROS 1 bag, ROS 2 bag directory, bare .db3) into a `Recording`.

    log_time (lo, hi) ns: of an indexed MCAP, only the chunks with messages logged then (a window
    of the log; see `log_reader`); other formats are read whole.

    Roles follow CONTRACT.md: the flag, else the default topic, else the only channel of the type.
    F/T and joints are required (MissingChannelError); currents and the URDF are optional. A log
    damaged at the end is read up to the damage with a LogWarning and a note in the Recording.
    wrench_sign multiplies the wrench (-1 for sensors publishing the opposite sign).
    """
    src = str(path)
    _fmt, sources, comp = detect(path)
    if comp and any(storage is Storage.MCAP for storage, _ in sources):
        raise LogReadError(
            f"{src} stores {comp}-compressed messages in MCAP files; decompress it first "
            "(ros2 bag convert)."
        )
    overrides = {"ft": ft_topic, "joints": joint_topic, "currents": current_topic}
    listed = _listed(sources)
    wanted = (
        None
        if listed.channels is None
        else {t for t in resolve_roles(merge_channels(listed.channels), overrides).values() if t}
    )
    decoders: dict[str, Decoder] = {}
    infos: list[ChannelInfo] = []
    notes: list[str] = []
    make = _decoder_factory(wanted, decoders)
    for storage, f in sources:
        try:
            sc = scan(
                storage,
                f,
                make,
                preload=listed.summaries.get(f),
                compression=comp,
                channels=listed.sqlite.get(f),
                log_time=log_time,
            )
        except CollisionSensingError:
            raise
        except Exception as err:  # any dependency's error on a damaged file: one line
            raise _wrap(f, err) from err
        notes.extend(sc.notes)
        infos.extend(sc.channels.values())

    # Damage notes first, so that they are seen even when a role error follows.
    for note in notes:
        warnings.warn(note, LogWarning, stacklevel=2)
    n_early = len(notes)
    channels = merge_channels(infos)
    roles = resolve_roles(channels, overrides)
    check_roles(src, channels, roles, overrides)
    rec = _recording(src, decoders, roles, notes, float(wrench_sign))
    for note in notes[n_early:]:
        warnings.warn(note, LogWarning, stacklevel=2)
    return rec


def log_span(
    path: str | os.PathLike[str], max_gap_s: float | None = None
) -> tuple[int, int] | None:
    """The log time span (ns) of an MCAP log from its chunk indexes, without reading the data;
    None when the log is not a single indexed MCAP (then it cannot be read by window), or when
    max_gap_s is given and the chunk index leaves a longer stretch of log time unresolved (one
    chunk that long, or a gap between chunks: a clock jump, a pause or a low-rate log; the
    whole-log reader's rules for jumps and gaps then apply, not windows)."""
    _fmt, sources, comp = detect(path)
    if comp or len(sources) != 1 or sources[0][0] is not Storage.MCAP:
        return None
    with open(sources[0][1], "rb") as fh:
        summ = mcap_bulk.read_summary(fh, os.fstat(fh.fileno()).st_size)
    if summ is None or not summ.channels:
        return None
    if max_gap_s is not None and summ.coarsest_ns() > max_gap_s * 1e9:
        return None
    return summ.log_span()


@dataclass
class _Listed:
    """Channels known before decoding (bag indexes, MCAP summaries; None when a file has no such
    list), the MCAP summaries by file and the sqlite3 listings by file."""

    channels: list[ChannelInfo] | None
    summaries: dict[Path, mcap_bulk.McapSummary | None]
    sqlite: dict[Path, list[ChannelInfo]]


def _listed(sources: Sources) -> _Listed:
    """Roles first when the channel list is cheap (bag indexes, MCAP summaries); otherwise every
    candidate channel is decoded in the one pass and the roles chosen afterwards."""
    pre: list[ChannelInfo] = []
    out = _Listed(pre, {}, {})
    for storage, f in sources:
        try:
            if storage is Storage.MCAP:
                with open(f, "rb") as fh:
                    summ = mcap_bulk.read_summary(fh, os.fstat(fh.fileno()).st_size)
                out.summaries[f] = summ
                if summ is None or not summ.channels:
                    out.channels = None
                else:
                    pre.extend(
                        mcap_bulk.channel_info(c, summ.schemas.get(c.schema_id))
                        for c in summ.channels.values()
                    )
            elif storage is Storage.SQLITE:
                out.sqlite[f] = bags.sqlite_channels(f)
                pre.extend(out.sqlite[f])
            else:
                out.channels = None  # one streaming pass decodes every candidate channel
        except CollisionSensingError:
            raise
        except Exception as err:  # any dependency's error on a damaged file: one line
            raise _wrap(f, err) from err
    return out


def _decoder_factory(wanted: set[str] | None, decoders: dict[str, Decoder]) -> DecoderFactory:
    """The decoders of the wanted topics (None: of every channel a role may take, and the robot
    description), one per topic, kept in `decoders` by topic."""

    def make(info: ChannelInfo) -> Decoder | None:
        if wanted is not None and info.topic not in wanted:
            return None
        if wanted is None:
            t = info.ros_type
            if t == rosmsg.STRING and not info.topic.rstrip("/").endswith("robot_description"):
                return None
        if info.topic in decoders:
            return decoders[info.topic]
        dec = decoder_for(info.topic, info.msgtype, info.encoding)
        if dec is not None:
            decoders[info.topic] = dec
        return dec

    return make


def _recording(
    src: str,
    decoders: dict[str, Decoder],
    roles: Mapping[str, str | None],
    notes: list[str],
    sign: float,
) -> Recording:
    """The `Recording` from the decoders of the resolved roles; notes on what was odd appended."""
    ft = decoders.get(roles["ft"] or "")
    jd = decoders.get(roles["joints"] or "")
    if not isinstance(ft, WrenchDecoder) or not isinstance(jd, JointDecoder):
        raise LogReadError(f"{src}: the F/T or joint channel could not be decoded.")
    ft_t, wrench, frames = ft.result()
    if len(ft_t) == 0:
        raise MissingChannelError(
            f"channel {ft.topic} in {src} has no readable messages; pass --ft-topic."
        )
    j_t, j_names, jf = jd.result()
    if len(j_t) == 0:
        raise MissingChannelError(
            f"channel {jd.topic} in {src} has no readable messages; pass --joint-topic."
        )
    ft_frame = frames.most_common(1)[0][0] if frames else ""
    if len(frames) > 1:
        counts = ", ".join(f"{k!r}: {v}" for k, v in frames.items())
        notes.append(f"{src}: {ft.topic} changes frame_id ({counts}); using {ft_frame!r}.")
    for dec in (ft, jd):
        if dec.bad:
            notes.append(
                f"{src}: {dec.bad} message(s) on {dec.topic} could not be decoded and were dropped."
            )

    current_t = current = None
    current_names: tuple[str, ...] = ()
    cd = decoders.get(roles["currents"] or "")
    if isinstance(cd, JointDecoder) and cd is not jd and cd.n:
        current_t, current_names, cf = cd.result()
        current = cf["effort"]
        if current is None:
            notes.append(f"{src}: {cd.topic} has no effort values, so no motor currents were read.")
            current_t, current_names = None, ()
    urdf = None
    rd = decoders.get(roles["robot_description"] or "")
    if isinstance(rd, StringDecoder):
        urdf = rd.text

    topics = {
        k: v for k, v in roles.items() if v and (k != "robot_description" or urdf is not None)
    }
    if current is None:
        topics.pop("currents", None)
    return Recording(
        ft_t_ns=ft_t,
        wrench=wrench if sign == 1.0 else wrench * sign,
        ft_frame=ft_frame,
        joint_t_ns=j_t,
        joint_names=j_names,
        joint_position=np.asarray(jf["position"]),
        joint_velocity=jf["velocity"],
        joint_effort=jf["effort"],
        current_t_ns=current_t,
        current_names=current_names,
        current=current,
        urdf=urdf,
        source=src,
        topics=topics,
        notes=tuple(notes),
    )
