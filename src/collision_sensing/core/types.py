"""The vocabulary every layer speaks: a recording's arrays, per-sample contact estimates, events.

Times are int64 nanoseconds on the F/T header-stamp clock (``t_ns``); the CSVs write seconds.
Vectors are in the sensor frame S unless a name says otherwise. Wrench columns: fx, fy, fz [N],
tx, ty, tz [N m].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

#: A float64 array; shapes, frames and units are given where it is used.
Array = NDArray[np.float64]
#: Integer and boolean arrays (indices, masks).
IntArray = np.ndarray
BoolArray = np.ndarray

if TYPE_CHECKING:  # the pipeline's result names the stage types; they import this module
    from .align import Aligned
    from .detect import Detection
    from .model import Arm


@dataclass(frozen=True, eq=False)
class Recording:
    """What a log holds for collision sensing, decoded into arrays (not yet aligned).

    ft_t_ns (T,) int64 ns; wrench (T, 6) N, N m in `ft_frame` (sign as CONTRACT.md: on the sensor).
    joint_t_ns (Tj,) int64 ns; joint_names (n,); joint_position (Tj, n) rad or m; joint_velocity and
    joint_effort (Tj, n) or None when not logged (NaN where a message lacked them).
    current_t_ns (Tc,), current_names (m,), current (Tc, m) A, or None when absent.
    urdf: the /robot_description text if the log has one. source: where it came from (a path).
    topics: role -> topic used ("ft", "joints", "currents", "robot_description").
    notes: warnings raised while reading (truncation, dropped samples), for the user.
    """

    ft_t_ns: IntArray
    wrench: Array
    ft_frame: str
    joint_t_ns: IntArray
    joint_names: tuple[str, ...]
    joint_position: Array
    joint_velocity: Array | None = None
    joint_effort: Array | None = None
    current_t_ns: IntArray | None = None
    current_names: tuple[str, ...] = ()
    current: Array | None = None
    urdf: str | None = None
    source: str = ""
    topics: dict[str, str] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def n_ft(self) -> int:
        """Number of F/T samples."""
        return int(self.ft_t_ns.shape[0])

    @property
    def duration_s(self) -> float:
        """Span of the F/T stamps, s."""
        if self.n_ft < 2:
            return 0.0
        return float(self.ft_t_ns[-1] - self.ft_t_ns[0]) * 1e-9


@dataclass(frozen=True, eq=False)
class ContactEstimate:
    """Localisation of T wrench samples (vectorised; rows with valid False hold NaN).

    link (T,) int index into `Arm.link_names` (-1: none); point, force, normal (T, 3) in S, m, N;
    point_std_mm (T,) 1-sigma position uncertainty; direction_std_deg (T,); residual (T,) the
    noise-normalised misfit; ambiguous (T,) bool (several links explain the data equally well).
    """

    valid: Array
    link: IntArray
    point: Array
    force: Array
    normal: Array
    point_std_mm: Array
    direction_std_deg: Array
    residual: Array
    ambiguous: Array
    # Added by the localisation core (issue 3), optional so that other producers need not fill them.
    #: (T, 3, 3) m² covariance of the point (rank 2, in the tangent plane); NaN for `paper`.
    point_cov: Array | None = None
    #: (T,) N m, |f·τ|/|f|: how far the wrench is from a single point contact (0 for an exact one).
    consistency_nm: Array | None = None
    #: (T, L, 3) m in S: the entry point of the line of action on every link (NaN: none), the
    #: candidates the current-mutation constraint chose among; L = len(Arm.link_names).
    candidate_point: Array | None = None
    #: (T, L) joint-torque misfit (chi-square) of each candidate link; NaN where not scored.
    candidate_score: Array | None = None
    #: (T,) bool: the line of action missed the chosen link; the start was its nearest point.
    near_miss: IntArray | None = None
    #: which solver produced the estimate: "wls" or "paper".
    solver: str = ""


@dataclass(frozen=True)
class Event:
    """One collision, summarised (the fields of the events CSV of CONTRACT.md).

    Times in ns on the F/T clock. point, force, normal in `frame` (S) at t_peak; link_point in the
    link's own frame; point_std_mm 1-sigma; candidates: other links that explain it (when ambiguous).
    """

    event: int
    log: str
    t_onset_ns: int
    t_end_ns: int
    t_peak_ns: int
    link: str
    frame: str
    point: tuple[float, float, float]
    force: tuple[float, float, float]
    normal: tuple[float, float, float]
    link_point: tuple[float, float, float]
    point_std_mm: float
    ambiguous: bool
    direction_std_deg: float = float("nan")
    candidates: tuple[str, ...] = ()

    @property
    def force_norm(self) -> float:
        """|force|, N."""
        return float(np.linalg.norm(self.force))


#: Events CSV columns (CONTRACT.md); extra columns may follow these.
EVENT_COLUMNS: tuple[str, ...] = (
    "event",
    "log",
    "t_onset",
    "t_end",
    "t_peak",
    "link",
    "frame",
    "point_x",
    "point_y",
    "point_z",
    "force_x",
    "force_y",
    "force_z",
    "force_norm",
    "normal_x",
    "normal_y",
    "normal_z",
    "link_point_x",
    "link_point_y",
    "link_point_z",
    "point_std_mm",
    "ambiguous",
)

#: Per-sample CSV columns of `cs export` (CONTRACT.md).
SAMPLE_COLUMNS: tuple[str, ...] = (
    "t",
    "fx",
    "fy",
    "fz",
    "tx",
    "ty",
    "tz",
    "ext_fx",
    "ext_fy",
    "ext_fz",
    "ext_tx",
    "ext_ty",
    "ext_tz",
    "contact",
    "link",
    "point_x",
    "point_y",
    "point_z",
    "force_x",
    "force_y",
    "force_z",
)


@dataclass(frozen=True, eq=False)
class SampleTrack:
    """Per F/T sample localisation (NaN / -1 outside contacts): link (T,), point, force (T, 3) in S."""

    link: np.ndarray
    point: Array
    force: Array


@dataclass(frozen=True)
class StreamOffset:
    """How late a stream's stamps are against the F/T stamps, s (positive: stamped late).

    stream: "joints" or "currents"; std_s: 1-sigma uncertainty (0 when given by the settings);
    how: "estimated", "settings", "too little motion", "not estimated" (the reason in `note`).
    """

    stream: str
    offset_s: float
    std_s: float
    how: str
    note: str = ""

    def text(self) -> str:
        """One line for the notes: 'joints: stamps +8.013 ± 0.041 ms late against F/T (...)'."""
        if self.how == "estimated":
            return (
                f"{self.stream}: stamps {self.offset_s * 1e3:+.3f} ± {self.std_s * 1e3:.3f} ms "
                "late against the F/T stamps (estimated from the log; corrected)"
            )
        if self.how == "settings":
            return (
                f"{self.stream}: stamps {self.offset_s * 1e3:+.3f} ms late against the F/T "
                "stamps (from the settings; corrected)"
            )
        return f"{self.stream}: time offset not estimated ({self.note}); taken as 0"


@dataclass(frozen=True, eq=False)
class Result:
    """Everything the pipeline computed for one recording.

    aligned: the arrays on the F/T stamps; model_wrench (T, 6) w_gravity + w_dynamics; external
    (T, 6) the compensated external wrench (offset removed); detection; events; track (per sample);
    timings: seconds per phase; notes: warnings for the user; offsets: the joint (and current)
    stream's time offset against the F/T stamps, as applied.
    """

    arm: Arm
    aligned: Aligned
    model_wrench: Array
    external: Array
    detection: Detection
    events: list[Event]
    track: SampleTrack
    timings: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    offsets: tuple[StreamOffset, ...] = ()

    @property
    def time_origin_ns(self) -> int:
        """The time origin of the events table and of the plots: the first F/T sample's stamp."""
        return int(self.aligned.t_ns[0]) if self.aligned.t_ns.size else 0
