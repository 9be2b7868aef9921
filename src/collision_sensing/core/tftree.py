"""The robot's transform tree over time, as robot_state_publisher would publish it: one transform
per URDF joint (parent link -> child link), fixed joints once, movable ones per sample.

Every link of the URDF is in the tree (it is a tree rooted at the URDF root, and the sensor link
is one of its links). The poses come from `kinematics.forward_kinematics` of the whole URDF (an
`Arm` rooted at the URDF root), each joint's transform then being parent⁻¹·child.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import _tf_kernel
from .align import Aligned
from .kinematics import forward_kinematics
from .model import MOVABLE, Arm, RobotModel, build_arm
from .transforms import Array
from .types import Event


@dataclass(frozen=True, eq=False)
class RobotTf:
    """The transform tree of a robot.

    static: per fixed joint (parent, child, translation (3,) m, rotation (4,) quaternion x y z w).
    parent, child: per movable joint (J,) the link names; t_ns (N,) int64 stamps on the F/T clock;
    translation (N, J, 3) m and rotation (N, J, 4) (x, y, z, w): child's pose in parent's frame.
    root: the URDF root link; notes: what the tree could not show faithfully, for the user.
    """

    root: str
    static: tuple[tuple[str, str, Array, Array], ...]
    parent: tuple[str, ...]
    child: tuple[str, ...]
    t_ns: np.ndarray
    translation: Array
    rotation: Array
    notes: tuple[str, ...] = ()

    @property
    def frames(self) -> set[str]:
        """Every frame (link) of the tree."""
        out = {self.root}
        out.update(c for _p, c, _t, _r in self.static)
        out.update(self.child)
        return out

    def only(self, children: set[str]) -> RobotTf:
        """The tree restricted to the transforms whose child frame is in `children`."""
        keep = [k for k, c in enumerate(self.child) if c in children]
        return RobotTf(
            self.root,
            tuple(s for s in self.static if s[1] in children),
            tuple(self.parent[k] for k in keep),
            tuple(self.child[k] for k in keep),
            self.t_ns if keep else self.t_ns[:0],
            self.translation[:, keep] if keep else self.translation[:0, :0],
            self.rotation[:, keep] if keep else self.rotation[:0, :0],
            self.notes,
        )


def _quaternion_rows(m: Array) -> Array:
    """Quaternions (4, M) as rows x, y, z, w (w >= 0) of rotations given as rows (9, M) of their
    entries m00, m01, ..., m22 (Shepperd's method: from the largest of w², x², y², z², so
    never from a tiny divisor). Row layout: every operation runs on contiguous rows."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    tr = m00 + m11 + m22
    cand = np.stack([tr, m00, m11, m22])
    k = np.argmax(cand, axis=0)
    big = np.take_along_axis(cand, k[None], 0)[0]
    s = 2.0 * np.sqrt(np.maximum(1.0 + 2.0 * big - tr, 1e-300))  # 4·the largest component
    d21, d02, d10 = m21 - m12, m02 - m20, m10 - m01
    s21, s02, s10 = m21 + m12, m02 + m20, m10 + m01
    q = np.empty((4, m.shape[1]))
    # k = 0: w largest; 1: x; 2: y; 3: z. Each column from its own case.
    cases = (
        (d21, d02, d10, None),
        (None, s10, s02, d21),
        (s10, None, s21, d02),
        (s02, s21, None, d10),
    )
    for i, case in enumerate(cases):
        sel = np.flatnonzero(k == i)
        if sel.size == 0:
            continue
        si = s[sel]
        for j, num in enumerate(case):
            q[j, sel] = 0.25 * si if num is None else num[sel] / si
    q *= np.where(q[3] < 0, -1.0, 1.0)
    q /= np.sqrt((q * q).sum(axis=0))
    return q


def quaternion_from_matrix(R: Array) -> Array:
    """Unit quaternions (..., 4) as (x, y, z, w), w >= 0, of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, float)
    rows = np.ascontiguousarray(R.reshape(-1, 9).T)
    out: Array = _quaternion_rows(rows).T.reshape((*R.shape[:-2], 4))
    return out


@lru_cache(maxsize=8)
def _whole(model: RobotModel) -> Arm:
    """The whole URDF as one Arm rooted at the URDF root (for its kinematics only)."""
    return build_arm(model, model.root)


def tf_samples(t_ns: np.ndarray, ok: np.ndarray, rate_hz: float, keep_ns: np.ndarray) -> np.ndarray:
    """Indices into t_ns (sorted) of the /tf samples: the first usable sample of every 1/rate_hz
    slot, plus the samples at the stamps `keep_ns` (event onsets, peaks and ends)."""
    t = np.asarray(t_ns, np.int64)
    use = np.flatnonzero(ok)
    if use.size == 0:
        return use
    if rate_hz > 0 and np.isfinite(rate_hz):
        slot = (t[use] - t[use[0]]) // max(round(1e9 / rate_hz), 1)
        first = np.ones(use.size, bool)
        first[1:] = slot[1:] != slot[:-1]
        picked = use[first]
    else:
        picked = use
    kn = np.asarray(keep_ns, np.int64).reshape(-1)
    pos = np.searchsorted(t, kn)
    inside = pos < t.size
    pos, kn = pos[inside], kn[inside]
    keep = pos[t[pos] == kn]
    out = np.concatenate([picked, keep])
    out.sort(kind="stable")
    first = np.ones(out.size, bool)
    first[1:] = out[1:] != out[:-1]
    return out[first]


def robot_tf(arm: Arm, t_ns: np.ndarray, q: Array) -> RobotTf:
    """The transform tree of arm's URDF at stamps t_ns (N,) for the arm's joint positions q (N, n).

    Movable joints of the URDF that are not above the sensor (the arm's q lacks them) are held at
    zero, and a note says so."""
    model = arm.model
    whole = _whole(model)
    col = {name: k for k, name in enumerate(arm.joint_names)}
    n = int(np.asarray(t_ns).shape[0])
    qw = np.zeros((n, whole.n_joints))
    missing = []
    for k, name in enumerate(whole.joint_names):
        if name in col:
            qw[:, k] = q[:, col[name]]
        else:
            missing.append(name)
    notes = []
    if missing:
        notes.append(
            f"/tf: joint(s) {', '.join(missing)} are not above the sensor and are drawn at 0."
        )
    # One transform per URDF joint, in the file's order; movable ones from the kinematics.
    static = []
    for j in model.joints:
        if j.type not in MOVABLE:
            T = j.T_parent_joint
            static.append((j.parent, j.child, T[:3, 3].copy(), quaternion_from_matrix(T[:3, :3])))
    moving = [j for j in model.joints if j.type in MOVABLE]
    index = {name: i for i, name in enumerate(whole.link_names)}
    par = np.array([index[j.parent] for j in moving], np.int64)
    chi = np.array([index[j.child] for j in moving], np.int64)
    if moving and n:
        poses = forward_kinematics(whole, qw)
        if _tf_kernel.relative_kernel is not None:
            p_rel = np.empty((n, len(moving), 3))
            rot = np.empty((n, len(moving), 4))
            _tf_kernel.relative_kernel(poses.R, poses.p, par, chi, p_rel, rot)
        else:
            p_rel, rot = _relative_numpy(poses.R, poses.p, par, chi)
    else:
        p_rel = np.zeros((n, len(moving), 3))
        rot = np.zeros((n, len(moving), 4))
    return RobotTf(
        model.root,
        tuple(static),
        tuple(j.parent for j in moving),
        tuple(j.child for j in moving),
        np.asarray(t_ns, np.int64),
        p_rel,
        rot,
        tuple(notes),
    )


def _relative_numpy(R: Array, p: Array, par: np.ndarray, chi: np.ndarray) -> tuple[Array, Array]:
    """`_tf_kernel.relative_kernel` without numba: (T, J, 3) translations, (T, J, 4) quaternions."""
    n, nj = R.shape[0], par.size
    # Row layout (entry, sample·joint): contiguous rows for every operation below.
    Rp = np.ascontiguousarray(R[:, par].reshape(-1, 9).T)
    Rc = np.ascontiguousarray(R[:, chi].reshape(-1, 9).T)
    dp = np.ascontiguousarray((p[:, chi] - p[:, par]).reshape(-1, 3).T)
    rel = np.empty_like(Rp)  # Rp^T Rc
    for i in range(3):
        for j in range(3):
            rel[3 * i + j] = Rp[i] * Rc[j] + Rp[3 + i] * Rc[3 + j] + Rp[6 + i] * Rc[6 + j]
    p_rows = np.stack([Rp[i] * dp[0] + Rp[3 + i] * dp[1] + Rp[6 + i] * dp[2] for i in range(3)])
    return p_rows.T.reshape(n, nj, 3), _quaternion_rows(rel).T.reshape(n, nj, 4)


def annotation_tree(
    arm: Arm, al: Aligned, events: Sequence[Event], rate_hz: float = 100.0
) -> RobotTf:
    """The robot's transform tree for the annotated MCAP, on the F/T clock, from the aligned
    joint positions the pipeline used: at the joint rate, at most rate_hz, where joint data
    cover the sample; and at every event's onset, peak and end, so that a lookup there is
    exact."""
    rate = al.joint_rate_hz
    if rate_hz > 0 and (not np.isfinite(rate) or rate > rate_hz):
        rate = rate_hz
    ok = al.valid & np.isfinite(al.q).all(axis=1)
    keep = np.array(
        [t for ev in events for t in (ev.t_onset_ns, ev.t_peak_ns, ev.t_end_ns)], np.int64
    )
    idx = tf_samples(al.t_ns, ok, rate, keep)
    return robot_tf(arm, al.t_ns[idx], al.q[idx])


def marker_geometry(
    arm: Arm, al: Aligned, events: Sequence[Event]
) -> list[tuple[str, Array, Array]]:
    """Per event (link, contact point (3,) m, force (3,) N) in the link's own frame at t_peak,
    for the markers."""
    geometry: list[tuple[str, Array, Array]] = []
    if events:
        peak = np.searchsorted(al.t_ns, [ev.t_peak_ns for ev in events])
        peak = np.clip(peak, 0, al.t_ns.size - 1)
        poses = forward_kinematics(arm, al.q[peak])
        for k, ev in enumerate(events):
            i = arm.link_index(ev.link)
            f_link = poses.R[k, i].T @ np.asarray(ev.force, float)
            geometry.append((ev.link, np.asarray(ev.link_point, float), f_link))
    return geometry


def annotation_tf(
    arm: Arm, al: Aligned, events: Sequence[Event], rate_hz: float = 100.0
) -> tuple[RobotTf, list[tuple[str, Array, Array]]]:
    """`annotation_tree` and `marker_geometry`."""
    return annotation_tree(arm, al, events, rate_hz), marker_geometry(arm, al, events)


@dataclass(frozen=True, eq=False)
class TfSource:
    """What `annotation_tree` and `marker_geometry` need, for a writer to compute them where it
    suits it, e.g. on helper threads while it copies the input."""

    arm: Arm
    aligned: Aligned
    events: tuple[Event, ...]
    rate_hz: float = 100.0

    def frames(self) -> set[str]:
        """The child frame of every transform the tree will have (every non-root link)."""
        return {j.child for j in self.arm.model.joints}

    def tree(self) -> RobotTf:
        return annotation_tree(self.arm, self.aligned, self.events, self.rate_hz)

    def geometry(self) -> list[tuple[str, Array, Array]]:
        return marker_geometry(self.arm, self.aligned, self.events)
