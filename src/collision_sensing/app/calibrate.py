"""`cs calibrate` without its screen: read the logs, choose the robot model and the settings as
every command does (`Options`), fit (`core.calibration`) and write the file (`io.calibration`)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

from ..core.calibration import DERIVATIVE_WINDOW_S, Calibration, calibrate
from ..errors import DataError
from ..io.calibration import write_calibration
from ..io.open import open_log
from .config import load_arm
from .options import Options


def calibrate_logs(
    logs: Sequence[str | os.PathLike[str]],
    opts: Options,
    out: str | os.PathLike[str],
    *,
    derivative_window_s: float = DERIVATIVE_WINDOW_S,
    progress: Callable[[str], None] | None = None,
) -> Calibration:
    """Calibrate the arm on the contact-free parts of `logs` and write the calibration to `out`.

    The robot model is --urdf, else --robot, else the first log's /robot_description; every log
    must come from the same F/T sensor (DataError otherwise). The wrench sign is applied once, in
    alignment (as `cs localize` does), so the logs are read as logged.
    """
    say = progress or (lambda _p: None)
    if not logs:
        raise DataError("calibration needs at least one log.")
    settings = opts.settings()
    say("reading logs")
    recs = [
        open_log(p, ft_topic=opts.ft_topic, joint_topic=opts.joint_topic,
                 current_topic=opts.current_topic)
        for p in logs
    ]  # fmt: skip
    arm = load_arm(
        urdf_path=opts.urdf,
        robot=opts.robot,
        urdf_text=recs[0].urdf,
        sensor_frame=recs[0].ft_frame,
        origin=str(logs[0]),
        **opts.model_options(),
    )
    for p, rec in zip(logs, recs, strict=True):
        if rec.ft_frame and rec.ft_frame != arm.sensor_link and rec.ft_frame in arm.model.links:
            raise DataError(
                f"{p}: the F/T frame '{rec.ft_frame}' differs from the first log's "
                f"'{arm.sensor_link}'; calibrate logs of one sensor together."
            )
    say("calibrating: detecting contacts and fitting")
    cal = calibrate(recs, arm, settings, derivative_window_s=derivative_window_s)
    write_calibration(Path(out), cal)
    return cal
