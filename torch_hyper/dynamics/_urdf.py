"""URDF -> rigid-body tree for inverse dynamics: joints, frames and link inertias, in float64.

The XML is read as the kinematics loaders read it (:mod:`torch_hyper._xml`). Only what
dynamics needs is interpreted: every ``<link>``'s ``<inertial>`` (mass, centre-of-mass
``<origin xyz rpy>``, the full inertia tensor about the centre of mass in the frame that origin
defines) and every ``<joint>``'s type, parent, child, ``<origin>``, ``<axis>`` and
``<dynamics damping friction>``. Fixed joints are merged: the links they attach become part of the
moving body above them (their inertias are added in that body's frame), as Pinocchio does.

Bodies (one per movable joint) are numbered in the order of pytorch-kinematics'
``get_joint_parameter_names()``: a depth-first walk from the root link that visits the joints
whose parent is the current link in file order.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import torch

from .._xml import element_tree, read_xml

__all__ = ["BodyTree", "inertia_defect", "parse_urdf"]

Mat3 = list[list[float]]
Vec3 = list[float]

_MOVABLE = {"revolute": True, "continuous": True, "prismatic": False}


@dataclass
class BodyTree:
    """Rigid-body tree in float64 Python numbers (see :func:`parse_urdf`).

    Attributes (per body i, bodies in joint order):
        joint_names: movable joint names.
        link_names: the child link of each movable joint.
        parent: parent body (-1: the fixed base).
        revolute: True for revolute/continuous joints, False for prismatic ones.
        rot_tree, pos_tree: pose of the joint frame in the parent body frame (fixed joints
            between them folded in).
        axis: unit joint axis in the body frame.
        mass, first_moment, inertia: mass [kg], ``m c`` [kg m] and rotational inertia about
            the body origin [kg m^2], all links rigidly attached to the body included.
        damping: ``<dynamics damping>`` of each joint (0 when absent).
        friction: ``<dynamics friction>`` of each joint (0 when absent; Coulomb friction, which
            the model does not use: :func:`~torch_hyper.dynamics.from_urdf` warns about it).
        nonphysical: the links whose ``<inertial>`` is no rigid body's, each with why
            (see :func:`inertia_defect`), in file order.
        base_link: the root link's name.
        link_place: every link's body (-1: the base) and the pose of the link frame in it.
    """

    joint_names: list[str] = field(default_factory=list)
    link_names: list[str] = field(default_factory=list)
    parent: list[int] = field(default_factory=list)
    revolute: list[bool] = field(default_factory=list)
    rot_tree: list[Mat3] = field(default_factory=list)
    pos_tree: list[Vec3] = field(default_factory=list)
    axis: list[Vec3] = field(default_factory=list)
    mass: list[float] = field(default_factory=list)
    first_moment: list[Vec3] = field(default_factory=list)
    inertia: list[Mat3] = field(default_factory=list)
    damping: list[float] = field(default_factory=list)
    friction: list[float] = field(default_factory=list)
    nonphysical: list[str] = field(default_factory=list)
    base_link: str = ""
    link_place: dict[str, tuple[int, Mat3, Vec3]] = field(default_factory=dict)


# ------------------------------------------------------------------------------ 3x3 helpers
def _rpy(rpy: Vec3) -> Mat3:
    """URDF fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def _mm(a: Mat3, b: Mat3) -> Mat3:
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _mv(a: Mat3, x: Vec3) -> Vec3:
    return [sum(a[i][k] * x[k] for k in range(3)) for i in range(3)]


def _mt(a: Mat3) -> Mat3:
    return [[a[j][i] for j in range(3)] for i in range(3)]


def _eye() -> Mat3:
    return [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]


def add_rigid_inertia(
    tree: BodyTree, body: int, mass: float, rot: Mat3, pos: Vec3, com: Vec3, ic: Mat3
) -> None:
    """Add a rigid mass to a body: ``com`` and ``ic`` (about the centre of mass) are given in a
    frame whose pose in the body frame is ``(rot, pos)``; parallel-axis theorem to the origin."""
    c = [pos[k] + v for k, v in enumerate(_mv(rot, com))]
    ib = _mm(_mm(rot, ic), _mt(rot))
    cc = sum(x * x for x in c)
    for r in range(3):
        tree.first_moment[body][r] += mass * c[r]
        for s in range(3):
            tree.inertia[body][r][s] += ib[r][s] + mass * ((cc if r == s else 0.0) - c[r] * c[s])
    tree.mass[body] += mass


def inertia_defect(ic: Mat3) -> str | None:
    """Why a symmetric inertia tensor about the centre of mass is no rigid body's, or None.

    A rigid body's principal moments ``A <= B <= C`` satisfy ``A + B >= C`` (the triangle
    inequality; it implies ``A >= 0``). Equality is the limit of a point mass, a slender rod or
    a flat plate, which passes, as does a violation within ``1e-9`` of the largest moment
    (rounding in CAD exports). MuJoCo refuses the model beyond these; Pinocchio accepts it.

    Args:
        ic: (3, 3) symmetric inertia about the centre of mass [kg m^2].

    Returns:
        None for a physical tensor, else a short reason naming the principal moments.
    """
    a, b, c = torch.linalg.eigvalsh(torch.tensor(ic, dtype=torch.float64)).tolist()
    tol = 1e-9 * max(abs(a), abs(c))
    moments = f"principal moments {a:.6g}, {b:.6g}, {c:.6g}"
    if a < -tol:
        return f"{moments}: one is negative"
    if a + b - c < -tol:
        return f"{moments} violate A + B >= C"
    return None


# ----------------------------------------------------------------------------------- parsing
def _root_element(data: str | bytes | os.PathLike[str]) -> ET.Element:
    """The ``<robot>`` element, read as the kinematics loaders read it (:mod:`torch_hyper._xml`:
    byte-order marks and declared encodings, leading whitespace, undeclared namespace prefixes
    such as ``<sensor:camera>`` in ``<gazebo>``, which urdfdom accepts)."""
    text, _ = read_xml(data, "URDF")
    root, _ = element_tree(text, "URDF")
    if root.tag != "robot":
        raise ValueError(f"URDF root element must be <robot>, got <{root.tag}>")
    return root


def _floats(el: ET.Element | None, attr: str, n: int, default: float, what: str) -> list[float]:
    if el is None or el.get(attr) is None:
        return [default] * n
    text = el.get(attr, "")
    try:
        vals = [float(v) for v in text.split()]
    except ValueError:
        raise ValueError(f"{what}: {attr}={text!r} is not a list of numbers") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{what}: {attr}={text!r} must be {n} finite numbers")
    return vals


def _origin(el: ET.Element, what: str) -> tuple[Mat3, Vec3]:
    o = el.find("origin")
    return _rpy(_floats(o, "rpy", 3, 0.0, what)), _floats(o, "xyz", 3, 0.0, what)


def _check_link_origin(link: ET.Element, name: str) -> None:
    """Refuse a non-zero ``<origin>`` directly in a ``<link>``, as the kinematics loader does.

    It is not part of URDF: urdfdom and Pinocchio ignore it, pytorch-kinematics applies it to the
    link frame, so the file means two different robots. An identity one (motoman sia10d) is read.
    """
    o = link.find("origin")
    if o is None:
        return
    what = f"link {name!r} <origin>"
    if any(v != 0.0 for v in _floats(o, "xyz", 3, 0.0, what) + _floats(o, "rpy", 3, 0.0, what)):
        raise ValueError(
            f"link {name!r} has a non-zero <origin>, which is not part of URDF (urdfdom and "
            "Pinocchio ignore it, pytorch-kinematics applies it); put it on the joint"
        )


def _link_inertial(link: ET.Element) -> tuple[float, Vec3, Mat3] | None:
    """(mass, centre of mass, inertia about it in the link frame) or None without <inertial>."""
    el = link.find("inertial")
    if el is None:
        return None
    what = f"link {link.get('name')!r} <inertial>"
    mass_el = el.find("mass")
    if mass_el is None or mass_el.get("value") is None:
        raise ValueError(f"{what} has no <mass value=...>")
    (mass,) = _floats(mass_el, "value", 1, 0.0, what)
    if mass < 0:
        raise ValueError(f"{what}: mass {mass} is negative")
    rot, com = _origin(el, what)
    ie = el.find("inertia")
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    # all six are required (as urdfdom, Pinocchio's parser, requires them): a missing or
    # misspelt attribute must not silently read as zero inertia
    if ie is None:
        raise ValueError(f"{what} has no <inertia ixx=... izz=...>")
    missing = [k for k in names if ie.get(k) is None]
    if missing:
        raise ValueError(f"{what} <inertia> lacks {', '.join(missing)} (all six are required)")
    v = {k: _floats(ie, k, 1, 0.0, what)[0] for k in names}
    ic = [
        [v["ixx"], v["ixy"], v["ixz"]],
        [v["ixy"], v["iyy"], v["iyz"]],
        [v["ixz"], v["iyz"], v["izz"]],
    ]
    return mass, com, _mm(_mm(rot, ic), _mt(rot))


def _nonphysical(
    inertials: dict[str, tuple[float, Vec3, Mat3] | None], place: dict[str, tuple[int, Mat3, Vec3]]
) -> list[str]:
    """``'link' (reason)`` for every moving link whose inertia tensor is no rigid body's (the
    inertias of links fixed to the base enter no torque)."""
    out = []
    for name, inert in inertials.items():
        why = None if inert is None or place[name][0] < 0 else inertia_defect(inert[2])
        if why is not None:
            out.append(f"{name!r} ({why})")
    return out


def parse_urdf(data: str | bytes | os.PathLike[str]) -> BodyTree:
    """Parse a URDF into a :class:`BodyTree` (float64, fixed joints merged).

    Args:
        data: URDF text (with or without an XML declaration), bytes, or a file path.

    Returns:
        The tree, bodies in pytorch-kinematics' joint order.

    Raises:
        ValueError: malformed XML, a root element other than ``<robot>``, no ``<link>``, a
            non-zero ``<origin>`` directly in a ``<link>`` (pytorch-kinematics applies it,
            urdfdom ignores it), a joint type other than revolute / continuous / prismatic /
            fixed, a movable joint without ``<axis>`` or with a zero axis, a movable mimic
            joint (a fixed joint's ``<mimic>`` is ignored), no or several root links, a link
            that is the child of two joints, a cycle, two links or two joints of one name, a
            negative mass, an ``<inertial>`` without ``<inertia>`` or with one of its six
            attributes missing, a pose, axis or inertia value that is not the right count of
            finite numbers, or a movable joint that moves no link with an ``<inertial>`` (its
            torque would be identically zero: the URDF lacks the inertias that dynamics needs).
    """
    root = _root_element(data)
    links = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise ValueError("a <link> has no name")
        if name in links:  # the later one would silently replace the first's inertial
            raise ValueError(f"link {name!r} is defined twice")
        _check_link_origin(el, name)
        links[name] = el
    if not links:  # else reported as "no root link (a cycle)" or as an unknown link
        robot = f"robot {root.get('name')!r}" if root.get("name") else "<robot>"
        raise ValueError(f"{robot} has no <link>; a URDF needs one")
    inertials = {name: _link_inertial(el) for name, el in links.items()}  # all validated
    joints = root.findall("joint")
    children: dict[str, list[ET.Element]] = {}
    child_of: dict[str, str] = {}
    joint_names: set[str] = set()
    for j in joints:
        jname = j.get("name", "")
        if not jname:
            raise ValueError("a <joint> has no name")
        if jname in joint_names:
            raise ValueError(f"joint {jname!r} is defined twice")
        joint_names.add(jname)
        pe, ce = j.find("parent"), j.find("child")
        parent = pe.get("link") if pe is not None else None
        child = ce.get("link") if ce is not None else None
        if parent is None or child is None:
            raise ValueError(f"joint {jname!r} needs <parent link=...> and <child link=...>")
        for ln in (parent, child):
            if ln not in links:
                raise ValueError(f"joint {jname!r} refers to an unknown link {ln!r}")
        if child in child_of:
            raise ValueError(
                f"link {child!r} is the child of joints {child_of[child]!r} and {jname!r}"
            )
        child_of[child] = jname
        children.setdefault(parent, []).append(j)
    roots = [ln for ln in links if ln not in child_of]
    if len(roots) != 1:
        raise ValueError(f"URDF must have exactly one root link, found {roots or 'none (a cycle)'}")
    tree = BodyTree(base_link=roots[0])
    # per link: (body it belongs to, rotation and position of the link frame in that body)
    place: dict[str, tuple[int, Mat3, Vec3]] = {roots[0]: (-1, _eye(), [0.0, 0.0, 0.0])}
    has_inertial: list[bool] = []
    moved_by: list[list[int]] = []  # bodies whose joint moves each body (ancestors + itself)

    def add_inertia(body: int, link: str, rot: Mat3, pos: Vec3) -> None:
        inert = inertials[link]
        if inert is None or body < 0:
            return
        m, com, ic = inert
        add_rigid_inertia(tree, body, m, rot, pos, com, ic)
        for b in moved_by[body]:
            has_inertial[b] = True

    visited: set[str] = set()

    def walk(link_name: str) -> None:
        visited.add(link_name)
        body, rot_l, pos_l = place[link_name]
        for j in children.get(link_name, []):
            jname = j.get("name", "?")
            jtype = j.get("type")
            child = str(j.find("child").get("link"))  # type: ignore[union-attr]
            rot_o, pos_o = _origin(j, f"joint {jname!r} <origin>")
            rot_j = _mm(rot_l, rot_o)
            pos_j = [pos_l[k] + v for k, v in enumerate(_mv(rot_l, pos_o))]
            if jtype == "fixed":
                place[child] = (body, rot_j, pos_j)
            elif jtype in _MOVABLE:
                # a fixed joint's <mimic> (talos' gripper) moves nothing: it is ignored above,
                # as the kinematics loader and urdfdom ignore a fixed joint's <axis> and <limit>
                if j.find("mimic") is not None:
                    raise ValueError(
                        f"joint {jname!r} is a mimic joint, which dynamics does not support"
                    )
                ax_el = j.find("axis")
                if ax_el is not None and ax_el.get("xyz") is None:
                    raise ValueError(
                        f"joint {jname!r} has an <axis> without xyz (URDF requires it; leave out "
                        "<axis> to turn about x)"
                    )
                # no <axis>: URDF's default x, as urdfdom, pinocchio and the kinematics loader
                ax = (
                    [1.0, 0.0, 0.0]
                    if ax_el is None
                    else _floats(ax_el, "xyz", 3, 0.0, f"joint {jname!r} <axis>")
                )
                norm = math.sqrt(sum(v * v for v in ax))
                if norm < 1e-12:
                    raise ValueError(f"joint {jname!r} has a zero-length axis")
                dyn = j.find("dynamics")
                (damping,) = _floats(dyn, "damping", 1, 0.0, f"joint {jname!r} <dynamics>")
                (friction,) = _floats(dyn, "friction", 1, 0.0, f"joint {jname!r} <dynamics>")
                i = len(tree.joint_names)
                tree.joint_names.append(jname)
                tree.link_names.append(child)
                tree.parent.append(body)
                tree.revolute.append(_MOVABLE[jtype])
                tree.rot_tree.append(rot_j)
                tree.pos_tree.append(pos_j)
                tree.axis.append([v / norm for v in ax])
                tree.mass.append(0.0)
                tree.first_moment.append([0.0, 0.0, 0.0])
                tree.inertia.append([[0.0] * 3 for _ in range(3)])
                tree.damping.append(damping)
                tree.friction.append(friction)
                has_inertial.append(False)
                moved_by.append(([*moved_by[body]] if body >= 0 else []) + [i])
                place[child] = (i, _eye(), [0.0, 0.0, 0.0])
            else:
                raise ValueError(
                    f"joint {jname!r} has type {jtype!r}; dynamics supports revolute, "
                    "continuous, prismatic and fixed joints"
                )
            b, r, p = place[child]
            add_inertia(b, child, r, p)
            walk(child)

    walk(roots[0])
    tree.link_place = place
    detached = sorted(set(links) - visited)
    if detached:
        raise ValueError(f"links {detached} are not connected to the root (a cycle of joints)")
    if not tree.joint_names:
        raise ValueError("URDF has no movable joint")
    for i, ok in enumerate(has_inertial):
        if not ok:
            raise ValueError(
                f"joint {tree.joint_names[i]!r} moves no link with an <inertial> (link "
                f"{tree.link_names[i]!r} and below): inverse dynamics needs their masses and "
                "inertias"
            )
    tree.nonphysical = _nonphysical(inertials, place)
    return tree
