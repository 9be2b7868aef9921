"""The immutable robot model: links, joints, inertials and collision primitives, and the arm above the sensor.

`RobotModel` is what a URDF says. `Arm` is the part of it that the base F/T sensor measures (the subtree
distal to the sensor link), with every constant the vectorised kinematics and dynamics need precomputed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from ..errors import ModelError
from .transforms import invert_transform, transform
from .types import Array

JointType = Literal["revolute", "continuous", "prismatic", "fixed"]
PrimitiveKind = Literal["sphere", "cylinder", "box", "mesh"]
MOVABLE: tuple[str, ...] = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True, eq=False)
class Inertial:
    """Rigid-body inertia of one link.

    mass: kg. com: (3,) centre of mass in the link frame, m. inertia: (3, 3) about the CoM, axes of the
    link frame, kg m².
    """

    mass: float
    com: Array
    inertia: Array


@dataclass(frozen=True, eq=False)
class MeshData:
    """A triangle mesh as plain arrays: vertices (n, 3) m in the mesh's own frame (the URDF scale
    applied), faces (m, 3) vertex indices. `source` names where it came from (for messages)."""

    vertices: Array
    faces: np.ndarray
    source: str = ""

    @property
    def n_triangles(self) -> int:
        """Number of triangles."""
        return int(self.faces.shape[0])


@dataclass(frozen=True, eq=False)
class Primitive:
    """One collision primitive of a link, in its own frame ``T_link_prim`` (4, 4).

    sphere: `radius`, centred at the origin; with `hemisphere` only the half z >= 0 is surface.
    cylinder: `radius`, `length` along z, centred at the origin; `caps` False leaves the flat ends out
    of the contact surface (the lateral surface only, as the paper's equations 29-31).
    box: full edge lengths `size` (3,), centred at the origin.
    mesh: the URDF `<mesh filename>` as `uri` and its `scale` (3,); `mesh` holds the triangles once
    they are loaded (None until then: core never reads files, io.meshes resolves and loads them).
    """

    kind: PrimitiveKind
    link: str
    name: str
    T_link_prim: Array
    radius: float = 0.0
    length: float = 0.0
    size: Array = field(default_factory=lambda: np.zeros(3))
    caps: bool = True
    hemisphere: bool = False
    uri: str = ""
    scale: Array = field(default_factory=lambda: np.ones(3))
    mesh: MeshData | None = None


@dataclass(frozen=True, eq=False)
class Link:
    """A URDF link: its inertial (None for a massless link) and its collision primitives."""

    name: str
    inertial: Inertial | None
    collisions: tuple[Primitive, ...] = ()


@dataclass(frozen=True, eq=False)
class Joint:
    """A URDF joint. ``T_parent_joint`` (4, 4) is its ``<origin>``; ``axis`` (3,) unit, joint frame."""

    name: str
    type: JointType
    parent: str
    child: str
    T_parent_joint: Array
    axis: Array
    lower: float = -np.inf
    upper: float = np.inf
    #: URDF ``<mimic joint multiplier offset>``: this joint follows `mimic` (None: independent),
    #: q = multiplier * q_mimic + offset.
    mimic: str | None = None
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A whole URDF: links by name, joints in file order, the root link."""

    name: str
    links: dict[str, Link]
    joints: tuple[Joint, ...]
    root: str
    warnings: tuple[str, ...] = ()

    def mesh_primitives(self) -> list[Primitive]:
        """Every mesh collision element of the model, in link order."""
        return [p for link in self.links.values() for p in link.collisions if p.kind == "mesh"]

    def unloaded_meshes(self) -> list[Primitive]:
        """Mesh collision elements whose triangles are not loaded yet."""
        return [p for p in self.mesh_primitives() if p.mesh is None]

    def with_meshes(self, meshes: dict[int, MeshData]) -> RobotModel:
        """A copy with mesh data filled in, keyed by id() of the mesh primitives of this model."""
        links = {
            name: replace(
                link,
                collisions=tuple(
                    replace(p, mesh=meshes[id(p)]) if id(p) in meshes else p
                    for p in link.collisions
                ),
            )
            for name, link in self.links.items()
        }
        return replace(self, links=links)

    def joint_to_child(self) -> dict[str, Joint]:
        """The joint whose child each non-root link is."""
        return {j.child: j for j in self.joints}

    def path_from_root(self, link: str) -> list[Joint]:
        """Joints from the root to `link`, root first."""
        by_child = self.joint_to_child()
        path: list[Joint] = []
        while link != self.root:
            j = by_child[link]
            path.append(j)
            link = j.parent
        return path[::-1]

    def T_root_link(self, link: str) -> Array:
        """Pose of `link` in the root frame with every movable joint at zero (4, 4)."""
        T = np.eye(4)
        for j in self.path_from_root(link):
            T = T @ j.T_parent_joint
        return T


@dataclass(frozen=True, eq=False)
class Arm:
    """The robot above the sensor: the subtree distal to `sensor_link`, in topological order.

    Link index 0 is the sensor link itself (the frame S, fixed to the ground, not moving); its own
    inertial is not part of the measured load. For link i > 0: ``parent[i]`` < i, ``T_parent_link[i]``
    the joint origin (4, 4), ``joint_index[i]`` the column of q that moves it (-1 for a fixed joint),
    ``joint_type[i]``, ``axis[i]`` (3,) in link i's frame.
    Bodies: links rigidly attached to one another (fixed joints) are merged for the dynamics; body b
    has ``body_link[b]`` (its frame's link index), ``body_mass[b]`` kg, ``body_com[b]`` (3,) m and
    ``body_inertia[b]`` (3, 3) kg m² about the CoM, both in that link's frame.
    """

    model: RobotModel
    sensor_link: str
    R_root_sensor: Array
    p_root_sensor: Array
    link_names: tuple[str, ...]
    parent: tuple[int, ...]
    T_parent_link: tuple[Array, ...]
    joint_index: tuple[int, ...]
    joint_type: tuple[str, ...]
    axis: tuple[Array, ...]
    joint_names: tuple[str, ...]
    joint_lower: Array
    joint_upper: Array
    body_link: tuple[int, ...]
    body_mass: Array
    body_com: Array
    body_inertia: Array
    joint_link: tuple[int, ...]
    #: Per column of q: the column of the joint it mimics (-1: independent), its multiplier and
    #: offset (q_k = multiplier_k q_leader + offset_k; a chain of mimics is resolved to its root).
    mimic_leader: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    mimic_multiplier: Array = field(default_factory=lambda: np.zeros(0))
    mimic_offset: Array = field(default_factory=lambda: np.zeros(0))

    @property
    def has_mimic(self) -> bool:
        """Whether some joint above the sensor follows another (URDF <mimic>)."""
        return bool((self.mimic_leader >= 0).any())

    @property
    def n_joints(self) -> int:
        """Number of movable joints above the sensor (columns of q)."""
        return len(self.joint_names)

    @property
    def total_mass(self) -> float:
        """Mass measured by the sensor, kg."""
        return float(self.body_mass.sum())

    def link_index(self, name: str) -> int:
        """Index of a link above the sensor; ModelError naming the link when it is not there."""
        try:
            return self.link_names.index(name)
        except ValueError:
            raise ModelError(
                f"URDF link '{name}' is not above the sensor link '{self.sensor_link}'."
            ) from None

    def gravity_in_sensor(self, gravity_root: Array) -> Array:
        """Gravity (3,) m/s² given in the URDF root frame, expressed in the sensor frame."""
        return np.asarray(self.R_root_sensor.T @ np.asarray(gravity_root, dtype=float))

    def ancestors(self, i: int) -> list[int]:
        """Link indices from link i back to the sensor (i first, 0 last)."""
        out = [i]
        while i > 0:
            i = self.parent[i]
            out.append(i)
        return out

    def joints_supporting(self, i: int) -> list[int]:
        """Columns of q on the path from the sensor to link i: the joints a force on link i loads."""
        return sorted(self.joint_index[k] for k in self.ancestors(i) if self.joint_index[k] >= 0)


def build_arm(model: RobotModel, sensor_link: str) -> Arm:
    """The subtree of `model` distal to `sensor_link`, ready for vectorised kinematics and dynamics.

    The sensor must be mounted on the ground: every joint between the URDF root and the sensor link
    must be fixed, since S is the inertial frame of the measurement model.
    """
    if sensor_link not in model.links:
        known = ", ".join(sorted(model.links)[:12])
        raise ModelError(
            f"the sensor frame '{sensor_link}' is not a link of URDF '{model.name}' "
            f"(links: {known}); pass the right --urdf or fix the WrenchStamped frame_id."
        )
    for j in model.path_from_root(sensor_link):
        if j.type != "fixed":
            raise ModelError(
                f"URDF joint '{j.name}' ({j.type}) moves the sensor link '{sensor_link}'; "
                "cs needs a sensor mounted under the arm, fixed to the ground."
            )
    T_root_sensor = model.T_root_link(sensor_link)

    children: dict[str, list[Joint]] = {}
    for j in model.joints:
        children.setdefault(j.parent, []).append(j)

    names: list[str] = [sensor_link]
    parent: list[int] = [-1]
    T_pl: list[Array] = [np.eye(4)]
    jidx: list[int] = [-1]
    jtype: list[str] = ["fixed"]
    axes: list[Array] = [np.zeros(3)]
    jnames: list[str] = []
    lower: list[float] = []
    upper: list[float] = []
    joint_link: list[int] = []
    queue = [0]
    while queue:  # breadth-first: parents before children
        i = queue.pop(0)
        for j in children.get(names[i], []):
            k = len(names)
            names.append(j.child)
            parent.append(i)
            T_pl.append(j.T_parent_joint)
            jtype.append(j.type)
            axes.append(j.axis)
            if j.type in MOVABLE:
                jidx.append(len(jnames))
                jnames.append(j.name)
                lower.append(j.lower)
                upper.append(j.upper)
                joint_link.append(k)
            else:
                jidx.append(-1)
            queue.append(k)

    # Merge rigidly attached links into bodies for the dynamics.
    body_of: list[int] = [-1] * len(names)
    T_body_link: list[Array] = [np.eye(4)] * len(names)
    body_link: list[int] = []
    for i in range(1, len(names)):
        if jtype[i] == "fixed" and parent[i] > 0:
            body_of[i] = body_of[parent[i]]
            T_body_link[i] = T_body_link[parent[i]] @ T_pl[i]
        elif jtype[i] == "fixed":  # rigidly on the sensor link: a body fixed in S
            body_of[i] = len(body_link)
            body_link.append(i)
            T_body_link[i] = np.eye(4)
        else:
            body_of[i] = len(body_link)
            body_link.append(i)
            T_body_link[i] = np.eye(4)
    nb = len(body_link)
    mass = np.zeros(nb)
    first = np.zeros((nb, 3))
    second = np.zeros((nb, 3, 3))  # inertia about the body frame origin
    for i in range(1, len(names)):
        inert = model.links[names[i]].inertial
        if inert is None or (inert.mass == 0.0 and not inert.inertia.any()):
            continue
        b = body_of[i]
        R = T_body_link[i][:3, :3]
        c = T_body_link[i][:3, :3] @ inert.com + T_body_link[i][:3, 3]
        Ic = R @ inert.inertia @ R.T
        mass[b] += inert.mass
        first[b] += inert.mass * c
        second[b] += Ic + inert.mass * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    com = np.zeros((nb, 3))
    inertia = np.zeros((nb, 3, 3))
    for b in range(nb):
        if mass[b] > 0:
            com[b] = first[b] / mass[b]
            c = com[b]
            inertia[b] = second[b] - mass[b] * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
        else:
            inertia[b] = second[b]

    return Arm(
        model=model,
        sensor_link=sensor_link,
        R_root_sensor=T_root_sensor[:3, :3].copy(),
        p_root_sensor=T_root_sensor[:3, 3].copy(),
        link_names=tuple(names),
        parent=tuple(parent),
        T_parent_link=tuple(T_pl),
        joint_index=tuple(jidx),
        joint_type=tuple(jtype),
        axis=tuple(axes),
        joint_names=tuple(jnames),
        joint_lower=np.array(lower),
        joint_upper=np.array(upper),
        body_link=tuple(body_link),
        body_mass=mass,
        body_com=com,
        body_inertia=inertia,
        joint_link=tuple(joint_link),
        **_mimic_columns(model, tuple(jnames)),
    )


def _mimic_columns(model: RobotModel, jnames: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Arm's mimic fields for the columns jnames: each mimic joint's leader column (followed to
    the root of a chain), multiplier and offset; ModelError naming a leader that is not there."""
    by_name = {j.name: j for j in model.joints}
    col = {n: k for k, n in enumerate(jnames)}
    leader = -np.ones(len(jnames), dtype=np.int64)
    mult, off = np.ones(len(jnames)), np.zeros(len(jnames))
    for k, n in enumerate(jnames):
        j, a, b, seen = by_name[n], 1.0, 0.0, {n}
        while j.mimic is not None:
            if j.mimic in seen:
                raise ModelError(f"URDF joint '{n}': its <mimic> chain loops back to '{j.mimic}'.")
            lead = by_name.get(j.mimic)
            if lead is None or lead.type not in MOVABLE or lead.name not in col:
                raise ModelError(
                    f"URDF joint '{j.name}' <mimic joint='{j.mimic}'>: no such moving joint "
                    f"above the sensor link."
                )
            a, b = a * j.multiplier, a * j.offset + b
            seen.add(lead.name)
            j = lead
        if j.name != n:
            leader[k], mult[k], off[k] = col[j.name], a, b
    return {"mimic_leader": leader, "mimic_multiplier": mult, "mimic_offset": off}


def follow_mimic(
    arm: Arm, q: Array, qd: Array | None = None, qdd: Array | None = None
) -> tuple[Array, Array | None, Array | None]:
    """q, qd, qdd (T, n) with every mimic joint's column set from its leader's (copies; the
    inputs unchanged): q = multiplier q_leader + offset, its rates the multiplier times the
    leader's."""
    m = np.flatnonzero(arm.mimic_leader >= 0)
    if m.size == 0:
        return q, qd, qdd
    lead, a = arm.mimic_leader[m], arm.mimic_multiplier[m]
    out: list[Array | None] = []
    for x, b in ((q, arm.mimic_offset[m]), (qd, 0.0), (qdd, 0.0)):
        if x is None:
            out.append(None)
            continue
        y = np.array(x, dtype=float, copy=True)
        y[..., m] = y[..., lead] * a + b
        out.append(y)
    return out[0], out[1], out[2]  # type: ignore[return-value]


def fold_mimic(arm: Arm, x: Array, axis: int = -1) -> Array:
    """Per-joint quantities x (..., n, ...) along `axis` (torques, Jacobian rows, a support mask)
    for the joints as they are driven: a mimic joint's entry goes to its leader, times the
    multiplier (virtual work: dq_mimic = multiplier dq_leader), and its own entry becomes 0 (it
    has no actuator of its own). Boolean x: the leader's entry is the OR of both. A copy."""
    m = np.flatnonzero(arm.mimic_leader >= 0)
    if m.size == 0:
        return x
    y = np.moveaxis(np.array(x, copy=True), axis, 0)
    for k in m:  # a handful of joints, each a whole array operation
        lead = int(arm.mimic_leader[k])
        if y.dtype == bool:
            y[lead] |= y[k]
            y[k] = False
        else:
            y[lead] += arm.mimic_multiplier[k] * y[k]
            y[k] = 0.0
    return np.moveaxis(y, 0, axis)


__all__ = [
    "MOVABLE",
    "Arm",
    "Inertial",
    "Joint",
    "Link",
    "MeshData",
    "Primitive",
    "RobotModel",
    "build_arm",
    "fold_mimic",
    "follow_mimic",
    "invert_transform",
    "transform",
]
