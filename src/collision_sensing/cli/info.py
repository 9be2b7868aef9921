"""`cs info LOG`: the channels of a log and which of them fill the roles (F/T, joints, currents,
robot model), with a hint for each missing role."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from ..errors import CollisionSensingError, LogReadError, brief
from .options import (
    ConfigOpt,
    CurrentOpt,
    FtOpt,
    JointOpt,
    LogArg,
    PackagePathOpt,
    RobotOpt,
    UrdfOpt,
    XacroArgOpt,
    text_console,
)

_ROLE_LABEL = {
    "ft": ("F/T sensor", "WrenchStamped", "--ft-topic", True),
    "joints": ("joints", "JointState", "--joint-topic", True),
    "currents": (
        "motor currents",
        "JointState (name containing 'current')",
        "--current-topic",
        False,
    ),
    "robot_description": (
        "robot model",
        "std_msgs/String on /robot_description",
        "--urdf FILE",
        False,
    ),
}


def _fmt_rate(hz: float | None) -> str:
    return "" if hz is None else f"{hz:.1f}" if hz < 1000 else f"{hz:.0f}"


def info(
    log: LogArg,
    ft_topic: FtOpt = None,
    joint_topic: JointOpt = None,
    current_topic: CurrentOpt = None,
    check: Annotated[
        bool,
        typer.Option(
            "--check",
            help="Exit 1 unless the log has the F/T and joint channels cs localize needs; also "
            "estimate the joint and current streams' time offsets against the F/T stamps.",
        ),
    ] = False,
    urdf: UrdfOpt = None,
    robot: RobotOpt = None,
    config: ConfigOpt = None,
    package_path: PackagePathOpt = None,
    xacro_arg: XacroArgOpt = None,
) -> None:
    """List the channels of LOG (type, encoding, count, rate, span) and the roles found."""
    from ..io.open import FORMAT_NAMES, inspect_log

    overrides = {"ft": ft_topic, "joints": joint_topic, "currents": current_topic}
    t_start = time.perf_counter()
    try:
        # Without --check an MCAP is listed from its summary and indexes (no data read); --check
        # streams the whole log (what finds damage an index cannot show) and decodes it.
        li = inspect_log(log, overrides, index=not check, description=urdf is None)
    except CollisionSensingError:
        raise
    except Exception as err:  # whatever a dependency raises on a broken file: one line, exit 1
        raise LogReadError(f"Could not read {log}: {type(err).__name__}: {brief(err)}.") from err

    if not li.channels and li.notes:  # damaged before its first channel: nothing to show
        why = li.notes[0].removeprefix(str(log)).removeprefix(":").strip()
        raise LogReadError(f"{log} has no readable channels: it {why}" if why.startswith("is ")
                           else f"{log} has no readable channels: {why}")  # fmt: skip
    console = text_console(width=160)
    console.print(f"[bold]{li.path}[/bold]  {FORMAT_NAMES.get(li.format, li.format)}", markup=True)
    if len(li.files) > 1 or li.files[0] != str(log):
        console.print("storage: " + ", ".join(Path(f).name for f in li.files), markup=False)
    role_of: dict[str, list[str]] = {}
    for role, topic in li.roles.items():
        if topic:
            role_of.setdefault(topic, []).append(_ROLE_LABEL[role][0])
    table = Table(show_edge=False, pad_edge=False)
    for col, justify in (("topic", "left"), ("type", "left"), ("encoding", "left"),
                         ("messages", "right"), ("rate [Hz]", "right"), ("span s", "right"),
                         ("role", "left")):  # fmt: skip
        table.add_column(col, justify=justify, overflow="fold")  # type: ignore[arg-type]
    ann, ann_error = _annotation(log)
    if ann is not None:
        for t in ann.channels:
            role_of.setdefault(t, []).append("written by cs")
    for c in li.channels:
        table.add_row(
            c.topic, c.ros_type or c.msgtype or "?", c.encoding, str(c.count), _fmt_rate(c.rate_hz),
            f"{c.span_s:.3f}" if c.count else "", ", ".join(role_of.get(c.topic, [])),
        )  # fmt: skip
    if li.channels:
        console.print(table)
    else:
        console.print("no channels", markup=False)
    listing = (
        ", ".join(f"{c.topic} ({c.ros_type or c.msgtype or '?'})" for c in li.channels) or "none"
    )
    present = {c.topic for c in li.channels}
    missing = []
    for role, (label, kind, flag, required) in _ROLE_LABEL.items():
        topic = li.roles.get(role)
        if topic and topic in present:
            console.print(f"{label}: {topic}", markup=False)
            continue
        if required:
            missing.append(role)
        if topic:
            console.print(f"{label}: {topic} is not in the log; check {flag}", markup=False)
        elif required:
            console.print(
                f"{label}: missing: no {kind} channel; the log has {listing}; pass {flag}",
                markup=False,
            )
        else:
            console.print(f"{label}: none (optional; no {kind} channel; pass {flag})", markup=False)
    _print_annotation(console, ann, ann_error)
    # the shared --urdf/--config options are paths; the model loaders take strings
    urdf_s, config_s = (None if p is None else str(p) for p in (urdf, config))
    rd = li.roles.get("robot_description")
    in_log = bool(rd) and rd in present
    unresolved = _print_geometry(console, log, urdf_s, config_s, package_path, xacro_arg,
                                 (li.urdf or "") if in_log else None)  # fmt: skip
    for note in li.notes:
        console.print(f"warning: {note}", markup=False)
    if check:
        from ..io.open import check_roles

        check_roles(str(log), li.channels, li.roles, overrides)
    if check and unresolved:
        from ..errors import ModelError

        raise ModelError(unresolved)
    if check:
        from ..app.options import Options
        from ..app.process import stream_offsets_of

        opts = Options(
            urdf=urdf_s,
            robot=robot,
            config=config_s,
            ft_topic=ft_topic,
            joint_topic=joint_topic,
            current_topic=current_topic,
            package_path=tuple(str(p) for p in package_path or ()),
            xacro_args=tuple(xacro_arg or ()),
        )
        offsets, why = stream_offsets_of(log, opts)
        if why is not None:
            console.print(f"time offsets: not estimated ({why})", markup=False)
        for o in offsets:
            console.print(f"time offset of {o.text()}", markup=False)
        size = sum(Path(f).stat().st_size for f in li.files)
        console.print(
            f"checked: read and decoded the whole log ({size / 1e6:.1f} MB) in "
            f"{time.perf_counter() - t_start:.1f} s (without --check, cs info reads only an "
            "MCAP's summary and indexes)",
            markup=False,
        )


def _print_geometry(
    console: Console,
    log: Path,
    urdf: str | None,
    config: str | None,
    package_path: list[Path] | None,
    xacro_arg: list[str] | None,
    described: str | None,
) -> str:
    """Each link's collision geometry of the robot model (--urdf, else the log's
    /robot_description, `described`): primitives, meshes with their triangle counts and whether they resolved.
    Returns the first unresolved mesh's message ('' when all resolved)."""
    from ..app.config import package_paths_from_toml
    from ..core.urdf import load_urdf
    from ..errors import ModelError
    from ..io.meshes import PackageLookup, mesh_report

    try:
        if urdf is not None:
            if urdf.lower().endswith(".xacro"):
                from ..io.xacro import expand_xacro

                lookup = PackageLookup.from_env(
                    [str(p) for p in package_path or ()], package_paths_from_toml(config), urdf
                )
                text = expand_xacro(urdf, tuple(xacro_arg or ()), lookup)
            else:
                text = Path(urdf).read_text(encoding="utf-8")
            origin = urdf
        elif described is not None:
            text, origin = described, f"{log} /robot_description"
        else:
            return ""
        model = load_urdf(text, origin=origin)
    except (ModelError, OSError, UnicodeDecodeError) as err:
        console.print(f"collision geometry: robot model unusable: {brief(err)}", markup=False)
        return ""
    lookup = PackageLookup.from_env(
        [str(p) for p in package_path or ()], package_paths_from_toml(config), urdf
    )
    rows = mesh_report(model, lookup)
    table = Table(title=f"collision geometry of '{model.name}' ({origin})")
    for col in ("link", "geometry", "what", "status"):
        table.add_column(col, overflow="fold")
    first = ""
    for link, kind, what, status in rows:
        table.add_row(link, kind, what, status)
        if status.startswith("NOT RESOLVED") and not first:
            first = status.removeprefix("NOT RESOLVED: ")
    bare = [ln for ln, link in model.links.items() if not link.collisions]
    console.print(table)
    n_mesh = sum(1 for r in rows if r[1] == "mesh")
    n_bad = sum(1 for r in rows if r[3].startswith("NOT RESOLVED"))
    console.print(
        f"collision geometry: {len(rows)} elements ({n_mesh} meshes, {n_bad} not resolved); "
        f"links without any: {', '.join(bare) if bare else 'none'}",
        markup=False,
    )
    return first


def _annotation(log: Path) -> tuple[Any, str]:
    """The annotation of an MCAP written by cs (None if it is not one), and a read error."""
    from ..io.annotated import read_annotation

    try:
        return read_annotation(log), ""
    except Exception as err:  # the events could not be decoded: say so, the rest stands
        return None, brief(err)


def _print_annotation(console: Console, ann: Any, error: str) -> None:
    """For an annotated MCAP written by cs: its own channels, and the events it holds."""
    from ..app.options import counted
    from .localize import MAX_ROWS, events_table

    if error:
        console.print(f"warning: cs's /collision/events could not be read: {error}", markup=False)
    if ann is None:
        return
    chans = ", ".join(f"{t} ({n})" for t, n in ann.channels.items())
    console.print(f"annotated by cs: {chans}", markup=False)
    n = len(ann.events)
    shown = f" (the first {MAX_ROWS})" if n > MAX_ROWS else ""
    since = "" if ann.t0_ns is None else f", onsets from t = {ann.t0_ns * 1e-9:.3f} s"
    console.print(events_table(ann.events, f"{counted(n, 'collision')}{shown}{since}",
                               MAX_ROWS, t0_ns=ann.t0_ns))  # fmt: skip
