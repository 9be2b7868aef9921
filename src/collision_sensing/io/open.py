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
from . import bags, mcap_bulk, ros1_bulk, rosmsg
from .channels import ROLE_TYPES, ChannelInfo, merge_channels, resolve_roles
from .decode import Decoder, JointDecoder, StringDecoder, WrenchDecoder, decoder_for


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


def _head(path: Path, n: int = 16) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError as err:
        raise LogReadError(f"Could not open {path}: {err.strerror or err}.") from err


def _kind(path: Path) -> str:
    head = _head(path)
    if mcap_bulk.is_mcap(head):
        return "mcap"
    if bags.is_ros1(head):
        return "ros1"
    if bags.is_sqlite(head):
        return "sqlite"
    if not head:
        raise LogReadError(f"{path} is empty.")
    raise LogReadError(
        f"{path} is not a log cs can read: not MCAP, a ROS 1 bag, a ROS 2 bag directory or a "
        f"sqlite3 bag file (it starts with {head[:8]!r})."
    )


def detect(path: str | os.PathLike[str]) -> tuple[str, list[tuple[str, Path]], str]:
    """(format, [(kind, storage file)], per-message compression) of a log, from its content."""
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
        return "ros2", [(_kind(f), f) for f in files], comp
    kind = _kind(p)
    return kind, [(kind, p)], ""


def _scan_infos(kind: str, f: Path, notes: list[str]) -> list[ChannelInfo]:
    if kind == "mcap":
        sc = mcap_bulk.scan_mcap(f, None, decode=False)
        notes.extend(sc.notes)
        return list(sc.channels.values())
    if kind == "sqlite":
        return bags.sqlite_channels(f)
    sc1, _conns = ros1_bulk.scan_ros1(f)
    notes.extend(sc1.notes)
    return list(sc1.channels.values())


def _wrap(path: Path, err: Exception) -> LogReadError:
    return LogReadError(f"Could not read {path}: {type(err).__name__}: {brief(err)}.")


def inspect_log(
    path: str | os.PathLike[str], overrides: Mapping[str, str | None] | None = None
) -> LogInfo:
    """Format, channels (topic, type, encoding, count, rate, span) and roles of a log."""
    fmt, sources, _comp = detect(path)
    notes: list[str] = []
    infos: list[ChannelInfo] = []
    for kind, f in sources:
        try:
            infos.extend(_scan_infos(kind, f, notes))
        except CollisionSensingError:
            raise
        except Exception as err:  # any dependency's error on a damaged file: one line
            raise _wrap(f, err) from err
    channels = merge_channels(infos)
    return LogInfo(
        str(path),
        fmt,
        [str(f) for _, f in sources],
        channels,
        resolve_roles(channels, overrides),
        notes,
    )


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
    return MissingChannelError(
        f"no {_TYPE_SHORT[role]} channel ({_ROLE_NAME[role]}) in {path}; it has: "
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


def open_log(
    path: str | os.PathLike[str],
    *,
    ft_topic: str | None = None,
    joint_topic: str | None = None,
    current_topic: str | None = None,
    wrench_sign: float = 1.0,
) -> Recording:
    """Read a log (MCAP, ROS 1 bag, ROS 2 bag directory, bare .db3) into a `Recording`.

    Roles follow CONTRACT.md: the flag, else the default topic, else the only channel of the type.
    F/T and joints are required (MissingChannelError); currents and the URDF are optional. A log
    damaged at the end is read up to the damage with a LogWarning and a note in the Recording.
    wrench_sign multiplies the wrench (-1 for sensors publishing the opposite sign).
    """
    src = str(path)
    _fmt, sources, comp = detect(path)
    if comp and any(kind == "mcap" for kind, _ in sources):
        raise LogReadError(
            f"{src} stores {comp}-compressed messages in MCAP files; decompress it first "
            "(ros2 bag convert)."
        )
    overrides = {"ft": ft_topic, "joints": joint_topic, "currents": current_topic}
    notes: list[str] = []

    # Roles first when the channel list is cheap (bag indexes, MCAP summaries); otherwise decode
    # every candidate channel in one pass and choose afterwards.
    pre: list[ChannelInfo] = []
    summaries: dict[Path, mcap_bulk.McapSummary | None] = {}
    sqlite_infos: dict[Path, list[ChannelInfo]] = {}
    known = True
    for kind, f in sources:
        try:
            if kind == "mcap":
                with open(f, "rb") as fh:
                    summ = mcap_bulk.read_summary(fh, os.fstat(fh.fileno()).st_size)
                summaries[f] = summ
                if summ is None or not summ.channels:
                    known = False
                else:
                    pre.extend(
                        mcap_bulk.channel_info(c, summ.schemas.get(c.schema_id))
                        for c in summ.channels.values()
                    )
            elif kind == "sqlite":
                sqlite_infos[f] = bags.sqlite_channels(f)
                pre.extend(sqlite_infos[f])
            else:
                known = False  # one streaming pass decodes every candidate channel
        except CollisionSensingError:
            raise
        except Exception as err:  # any dependency's error on a damaged file: one line
            raise _wrap(f, err) from err
    wanted = (
        {t for t in resolve_roles(merge_channels(pre), overrides).values() if t} if known else None
    )

    decoders: dict[str, Decoder] = {}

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

    infos: list[ChannelInfo] = []
    for kind, f in sources:
        try:
            if kind == "mcap":
                sc = mcap_bulk.scan_mcap(f, make, preload=summaries.get(f))
                notes.extend(sc.notes)
                infos.extend(sc.channels.values())
            elif kind == "ros1":
                sc1, _conns = ros1_bulk.scan_ros1(f, make)
                notes.extend(sc1.notes)
                infos.extend(sc1.channels.values())
            else:
                chans = sqlite_infos[f]
                infos.extend(chans)
                mine: dict[str, Decoder] = {}
                for c in chans:
                    dec = make(c)
                    if dec is not None:
                        dec.expected += c.count
                        mine[c.topic] = dec
                notes.extend(bags.sqlite_decode(f, mine, comp))
        except CollisionSensingError:
            raise
        except Exception as err:  # any dependency's error on a damaged file: one line
            raise _wrap(f, err) from err

    # Damage notes first, so that they are seen even when a role error follows.
    for note in notes:
        warnings.warn(note, LogWarning, stacklevel=2)
    n_early = len(notes)
    channels = merge_channels(infos)
    roles = resolve_roles(channels, overrides)
    for role in ("ft", "joints"):
        topic = roles[role]
        if topic is None or not any(c.topic == topic for c in channels):
            raise role_error(role, src, channels, overrides.get(role))
        _check_type(role, topic, src, channels)
    if roles["currents"] and current_topic:
        _check_type("currents", roles["currents"], src, channels)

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

    for note in notes[n_early:]:
        warnings.warn(note, LogWarning, stacklevel=2)
    topics = {
        k: v for k, v in roles.items() if v and (k != "robot_description" or urdf is not None)
    }
    if current is None:
        topics.pop("currents", None)
    sign = float(wrench_sign)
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
