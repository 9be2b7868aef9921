"""URDF text to an immutable RobotModel, parsed with defusedxml; every error names the element.

cs reads two optional attributes that other URDF tools ignore: ``<cylinder caps="false">`` (the flat
ends are not contact surface) and ``<sphere hemisphere="true">`` (only the half z >= 0 of the
collision frame is surface).
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Container
from typing import cast

import defusedxml.ElementTree as SafeET
import numpy as np
from defusedxml import DefusedXmlException

from ..errors import ModelError
from .model import Inertial, Joint, JointType, Link, Primitive, RobotModel
from .transforms import transform_from_xyz_rpy
from .types import Array

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
#: URDF joint types that exist but are not serial one-dof joints; cs cannot follow them.
UNSUPPORTED_JOINT_TYPES = ("floating", "planar")
#: Largest URDF text accepted (a real model is a few hundred kB; meshes are separate files).
MAX_URDF_BYTES = 20_000_000
#: Longest mesh file name accepted (a real one is well under a kilobyte).
MAX_URI_CHARS = 4096
#: Relative tolerance on the inertia checks (eigenvalues, triangle inequality).
INERTIA_TOL = 1e-9


class ModelWarning(UserWarning):
    """Something in the URDF is unusual but usable (e.g. a link without <inertial>)."""


#: Deepest element nesting accepted; a URDF needs about 5 (robot/link/visual/geometry/box).
MAX_XML_DEPTH = 64


class _Stop(Exception):
    pass


def _check_depth(source: str, origin: str) -> None:
    """Refuse absurd nesting before building a tree of it (a million levels take seconds).

    Entity declarations stop this scan at once: the defused parser then refuses them.
    """
    from xml.parsers import expat

    p = expat.ParserCreate()
    depth = 0

    def start(_name: str, _attrs: object) -> None:
        nonlocal depth
        depth += 1
        if depth > MAX_XML_DEPTH:
            raise _Stop("deep")

    def end(_name: str) -> None:
        nonlocal depth
        depth -= 1

    def entity(*_args: object) -> None:
        raise _Stop("entity")

    p.StartElementHandler = start
    p.EndElementHandler = end
    p.EntityDeclHandler = entity
    p.ExternalEntityRefHandler = entity  # type: ignore[assignment]
    try:
        p.Parse(source, True)
    except _Stop as why:
        if str(why) == "deep":
            raise ModelError(
                f"{origin}: URDF nests elements more than {MAX_XML_DEPTH} deep; a robot model "
                "needs a handful of levels."
            ) from None
    except expat.ExpatError:
        pass  # the parser below reports it


def load_urdf(source: str, *, origin: str = "URDF") -> RobotModel:
    """Parse URDF XML text into a RobotModel.

    `origin` names where the text came from (a file path, a log topic) for error messages.
    """
    if len(source) > MAX_URDF_BYTES:
        raise ModelError(f"{origin}: URDF is {len(source)} bytes, over the {MAX_URDF_BYTES} limit.")
    _check_depth(source, origin)
    try:
        root = SafeET.fromstring(
            source, forbid_dtd=False, forbid_entities=True, forbid_external=True
        )
    except DefusedXmlException as err:
        raise ModelError(
            f"{origin}: URDF refused: it declares XML entities or external references ({err}); "
            "a URDF needs neither."
        ) from None
    except ET.ParseError as err:
        raise ModelError(f"{origin}: URDF is not well-formed XML: {err}.") from None
    except RecursionError:
        raise ModelError(f"{origin}: URDF nesting is too deep to be a robot model.") from None
    return _parse_robot(cast(ET.Element, root), origin)


def load_urdf_file(path: str) -> RobotModel:
    """Read and parse a URDF file."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read(MAX_URDF_BYTES + 1)
    except (OSError, UnicodeDecodeError) as err:
        raise ModelError(f"{path}: cannot read URDF: {err}.") from None
    return load_urdf(text, origin=path)


def _floats(text: str | None, n: int, where: str, default: tuple[float, ...] | None) -> Array:
    if text is None:
        if default is None:
            raise ModelError(f"{where} is missing.")
        return np.array(default, dtype=float)
    parts = text.split()
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ModelError(f"{where} = '{text}' is not numeric.") from None
    if len(vals) != n:
        raise ModelError(f"{where} = '{text}' needs {n} numbers, has {len(vals)}.")
    if not all(math.isfinite(v) for v in vals):
        raise ModelError(f"{where} = '{text}' is not finite.")
    return np.array(vals, dtype=float)


def _float(el: ET.Element, attr: str, where: str, default: float | None = None) -> float:
    return float(
        _floats(
            el.get(attr), 1, f"{where} attribute '{attr}'", None if default is None else (default,)
        )[0]
    )


def _origin(parent: ET.Element, where: str) -> Array:
    el = parent.find("origin")
    if el is None:
        return np.eye(4)
    xyz = _floats(el.get("xyz"), 3, f"{where} <origin xyz>", (0.0, 0.0, 0.0))
    rpy = _floats(el.get("rpy"), 3, f"{where} <origin rpy>", (0.0, 0.0, 0.0))
    return transform_from_xyz_rpy(xyz, rpy)


def _bool(text: str | None, where: str) -> bool:
    if text is None:
        return False
    if text.lower() in ("true", "1", "yes"):
        return True
    if text.lower() in ("false", "0", "no"):
        return False
    raise ModelError(f"{where} = '{text}' is not true or false.")


def _parse_inertial(el: ET.Element, where: str) -> Inertial:
    mass_el = el.find("mass")
    if mass_el is None:
        raise ModelError(f"{where} <inertial> has no <mass>.")
    mass = _float(mass_el, "value", f"{where} <mass>")
    if mass < 0:
        raise ModelError(f"{where} <mass value='{mass_el.get('value')}'> is negative.")
    T = _origin(el, f"{where} <inertial>")
    inertia_el = el.find("inertia")
    if inertia_el is None:
        raise ModelError(f"{where} <inertial> has no <inertia>.")
    w = f"{where} <inertia>"
    ixx, ixy, ixz, iyy, iyz, izz = (
        _float(inertia_el, a, w) for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    )
    I_inertial = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    ev = np.linalg.eigvalsh(I_inertial)
    scale = max(float(np.abs(ev).max()), 1e-12)
    tol = INERTIA_TOL * scale
    if ev[0] < -tol or ev[0] + ev[1] < ev[2] - tol:
        raise ModelError(
            f"{where} <inertia> is not a physical inertia (principal moments "
            f"{', '.join(f'{v:.4g}' for v in ev)} kg m²): it must be positive definite and satisfy "
            "the triangle inequality."
        )
    if mass == 0 and ev[2] > tol:
        raise ModelError(f"{where} has zero mass but non-zero inertia.")
    R = T[:3, :3]
    return Inertial(mass=mass, com=T[:3, 3].copy(), inertia=R @ I_inertial @ R.T)


def _parse_collision(el: ET.Element, link: str, k: int, where: str) -> list[Primitive]:
    name = el.get("name") or f"{link}_collision_{k}"
    w = f"{where} <collision '{name}'>"
    T = _origin(el, w)
    geo = el.find("geometry")
    if geo is None or len(geo) == 0:
        raise ModelError(f"{w} has no <geometry>.")
    g = geo[0]
    if g.tag == "sphere":
        r = _float(g, "radius", f"{w} <sphere>")
        if r <= 0:
            raise ModelError(f"{w} <sphere radius='{r}'> must be positive.")
        hemi = _bool(g.get("hemisphere"), f"{w} <sphere hemisphere>")
        return [Primitive("sphere", link, name, T, radius=r, hemisphere=hemi)]
    if g.tag == "cylinder":
        r = _float(g, "radius", f"{w} <cylinder>")
        length = _float(g, "length", f"{w} <cylinder>")
        if r <= 0 or length <= 0:
            raise ModelError(f"{w} <cylinder> radius and length must be positive.")
        caps = g.get("caps")
        return [
            Primitive(
                "cylinder",
                link,
                name,
                T,
                radius=r,
                length=length,
                caps=True if caps is None else _bool(caps, f"{w} <cylinder caps>"),
            )
        ]
    if g.tag == "box":
        size = _floats(g.get("size"), 3, f"{w} <box size>", None)
        if (size <= 0).any():
            raise ModelError(f"{w} <box size='{g.get('size')}'> must be positive.")
        return [Primitive("box", link, name, T, size=size)]
    if g.tag == "capsule":  # an extension some tools write: a cylinder between two spheres
        r = _float(g, "radius", f"{w} <capsule>")
        length = _float(g, "length", f"{w} <capsule>")
        if r <= 0 or length <= 0:
            raise ModelError(f"{w} <capsule> radius and length must be positive.")
        prims = [Primitive("cylinder", link, name, T, radius=r, length=length, caps=False)]
        for sign in (1.0, -1.0):
            Tz = np.eye(4)
            Tz[2, 3] = sign * length / 2
            prims.append(Primitive("sphere", link, f"{name}_end{int(sign):+d}", T @ Tz, radius=r))
        return prims
    if g.tag == "mesh":
        uri = (g.get("filename") or "").strip()
        if not uri:
            raise ModelError(f"{w} <mesh> has no filename.")
        if len(uri) > MAX_URI_CHARS:
            raise ModelError(
                f"{w} <mesh filename> is {len(uri)} characters long, over the {MAX_URI_CHARS} "
                "limit for a file name."
            )
        text = g.get("scale")
        if text is not None and len(text.split()) == 1:
            scale = np.full(3, _floats(text, 1, f"{w} <mesh scale>", None)[0])
        else:
            scale = _floats(text, 3, f"{w} <mesh scale>", (1.0, 1.0, 1.0))
        if (scale <= 0).any():
            raise ModelError(
                f"{w} <mesh scale='{text}'> must be positive in every axis (a zero or negative "
                "scale flattens or mirrors the mesh)."
            )
        return [Primitive("mesh", link, name, T, uri=uri, scale=scale)]
    raise ModelError(
        f"{w} has unknown geometry <{g.tag}> (expected sphere, cylinder, box, capsule or mesh)."
    )


def _unique_name(el: ET.Element, taken: Container[str], origin: str) -> str:
    """The name of a <link> or <joint>; ModelError when it has none or it is taken already."""
    name = el.get("name")
    if not name:
        raise ModelError(f"{origin}: a <{el.tag}> has no name.")
    if name in taken:
        raise ModelError(f"{origin}: <{el.tag} '{name}'> is defined twice.")
    return name


def _parse_robot(root: ET.Element, origin: str) -> RobotModel:
    if root.tag != "robot":
        raise ModelError(f"{origin}: the root element is <{root.tag}>, not <robot>.")
    name = root.get("name") or "robot"
    notes: list[str] = []
    links: dict[str, Link] = {}
    for el in root.findall("link"):
        lname = _unique_name(el, links, origin)
        where = f"{origin}: <link '{lname}'>"
        inertial_el = el.find("inertial")
        inertial = None if inertial_el is None else _parse_inertial(inertial_el, where)
        prims: list[Primitive] = []
        for k, c in enumerate(el.findall("collision")):
            prims.extend(_parse_collision(c, lname, k, where))
        links[lname] = Link(lname, inertial, tuple(prims))
    if not links:
        raise ModelError(f"{origin}: URDF '{name}' has no <link>.")

    joints: list[Joint] = []
    seen: set[str] = set()
    child_of: dict[str, str] = {}
    for el in root.findall("joint"):
        jname = _unique_name(el, seen, origin)
        seen.add(jname)
        where = f"{origin}: <joint '{jname}'>"
        jtype = el.get("type")
        if jtype is None:
            raise ModelError(
                f"{where} has no type attribute (expected one of {', '.join(JOINT_TYPES)})."
            )
        if jtype in UNSUPPORTED_JOINT_TYPES:
            raise ModelError(f"{where} has type '{jtype}', which cs does not support.")
        if jtype not in JOINT_TYPES:
            raise ModelError(
                f"{where} has unknown type '{jtype}' (expected one of {', '.join(JOINT_TYPES)})."
            )
        p_el, c_el = el.find("parent"), el.find("child")
        if p_el is None or not p_el.get("link"):
            raise ModelError(f"{where} has no <parent link>.")
        if c_el is None or not c_el.get("link"):
            raise ModelError(f"{where} has no <child link>.")
        parent, child = str(p_el.get("link")), str(c_el.get("link"))
        for role, lk in (("parent", parent), ("child", child)):
            if lk not in links:
                raise ModelError(f"{where} names {role} link '{lk}', which is not defined.")
        if child in child_of:
            raise ModelError(
                f"{where}: link '{child}' already has parent joint '{child_of[child]}' "
                "(a link has one parent; this closes a loop)."
            )
        child_of[child] = jname
        T = _origin(el, where)
        axis_el = el.find("axis")
        axis = _floats(
            None if axis_el is None else axis_el.get("xyz"),
            3,
            f"{where} <axis xyz>",
            (1.0, 0.0, 0.0),
        )
        n = float(np.linalg.norm(axis))
        if jtype != "fixed" and n < 1e-12:
            raise ModelError(f"{where} <axis xyz> is zero.")
        axis = axis / n if n > 0 else axis
        lower, upper = -np.inf, np.inf
        lim = el.find("limit")
        if jtype in ("revolute", "prismatic") and lim is not None:
            lower = _float(lim, "lower", f"{where} <limit>", default=-np.inf)
            upper = _float(lim, "upper", f"{where} <limit>", default=np.inf)
        mimic, mult, off = None, 1.0, 0.0
        mim = el.find("mimic")
        if mim is not None and jtype != "fixed":
            mimic = mim.get("joint")
            if not mimic:
                raise ModelError(f"{where} <mimic> has no joint attribute.")
            mult = _float(mim, "multiplier", f"{where} <mimic>", default=1.0)
            off = _float(mim, "offset", f"{where} <mimic>", default=0.0)
        joints.append(
            Joint(
                jname,
                cast(JointType, jtype),
                parent,
                child,
                T,
                axis,
                lower,
                upper,
                mimic,
                mult,
                off,
            )
        )

    roots = [ln for ln in links if ln not in child_of]
    if not roots:
        raise ModelError(f"{origin}: URDF '{name}' has no root link: its joints form a cycle.")
    if len(roots) > 1:
        raise ModelError(
            f"{origin}: URDF '{name}' has {len(roots)} root links ({', '.join(roots[:6])}); "
            "every link but one needs a parent joint."
        )
    # Every link must hang from the root: anything else is a cycle detached from the tree.
    by_parent: dict[str, list[str]] = {}
    for j in joints:
        by_parent.setdefault(j.parent, []).append(j.child)
    reached = {roots[0]}
    stack = [roots[0]]
    while stack:
        for child_name in by_parent.get(stack.pop(), []):
            if child_name not in reached:
                reached.add(child_name)
                stack.append(child_name)
    unreached = [ln for ln in links if ln not in reached]
    if unreached:
        raise ModelError(
            f"{origin}: URDF '{name}' has a cycle: links {', '.join(unreached[:6])} are not "
            f"reachable from the root '{roots[0]}'."
        )
    movable_children = {j.child for j in joints if j.type != "fixed"}
    for ln, link in links.items():
        # A bare frame on a fixed joint (tool0, a sensor frame) is massless by intent; a moving
        # link without mass is more likely a model missing its inertials.
        if link.inertial is None and ln in movable_children:
            msg = f"{origin}: <link '{ln}'> has no <inertial>; it is taken as massless."
            notes.append(msg)
    model = RobotModel(name, links, tuple(joints), roots[0], tuple(notes))
    for msg in notes:
        warnings.warn(msg, ModelWarning, stacklevel=2)
    return model


__all__ = ["ModelWarning", "load_urdf", "load_urdf_file"]
