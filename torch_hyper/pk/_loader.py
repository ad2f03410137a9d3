"""pytorch-kinematics chains whose geometry is exact in the requested dtype.

pytorch-kinematics (pk) 0.10 builds every frame offset in float32, whatever dtype the chain is
later moved to: its URDF reader turns ``rpy`` into a float32 tensor before computing the rotation,
its MJCF reader wraps MuJoCo's float64 ``pos``/``quat`` in float32 ``Transform3d`` objects, and
joint axes are normalised in float32. A float64 pk chain therefore carries a relative geometry
error of about 1e-7, and no derivative computed from it can be more exact than that.

The URDF builders here keep pk's frame tree, names, joint order, limits and conventions, but
compute every joint offset and joint axis in float64 from the parsed numbers and round it once
to the requested dtype, then build an ordinary :class:`pytorch_kinematics.Chain` (or
``SerialChain``) from that tree. They take what pk takes: text (str or bytes, with or without an
``<?xml ...?>`` declaration) or a path. They read what urdfdom reads (a moving joint without
``<axis>`` turns about x; fixed joints ignore their axis), also files whose non-kinematic
elements pk's parser refuses, and refuse by name, in one line, what is not one tree of
one-axis joints (urdfdom refuses it too; pk silently kept a part of it) or not three finite
numbers where a pose or an axis is read. MJCF (:mod:`._mjcf`, MuJoCo's own
kinematics) and SDF (:mod:`._sdf`, the SDFormat specification) build their trees themselves.
"""

from __future__ import annotations

import contextlib
import logging
import math
import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator

import pytorch_kinematics as pk
import torch
from pytorch_kinematics import frame as pk_frame
from pytorch_kinematics.transforms import Transform3d
from pytorch_kinematics.urdf_parser_py.urdf import URDF
from pytorch_kinematics.urdf_parser_py.xml_reflection import core as _xmlr_core

from ._mjcf import build_chain_from_mjcf as build_chain_from_mjcf
from ._mjcf import build_serial_chain_from_mjcf as build_serial_chain_from_mjcf
from ._serial import serial_chain
from ._xml import (
    check_dtype,
    element_tree,
    matrix_to_transform,
    read_xml,
    rpy_xyz_matrix,
    unit_axis,
)

__all__ = [
    "build_chain_from_mjcf",
    "build_chain_from_urdf",
    "build_serial_chain_from_mjcf",
    "build_serial_chain_from_urdf",
]


def _cast_visuals(link: pk_frame.Link, dtype: torch.dtype) -> None:
    # Visual offsets play no part in kinematics; cast them so the whole tree has one dtype.
    for v in link.visuals:
        if v.offset is not None:
            v.offset = v.offset.to("cpu", dtype=dtype)


# --------------------------------------------------------------------------------------------
# URDF
# --------------------------------------------------------------------------------------------


def _origin_transform(origin, dtype: torch.dtype) -> Transform3d:
    if origin is None:
        return Transform3d(dtype=dtype)
    rpy = origin.rpy if origin.rpy is not None else (0.0, 0.0, 0.0)
    xyz = origin.xyz if origin.xyz is not None else (0.0, 0.0, 0.0)
    return matrix_to_transform(rpy_xyz_matrix(rpy, xyz), dtype)


#: URDF joint types with one degree of freedom or none: what pk's chains represent
_URDF_TYPES = ("revolute", "continuous", "prismatic", "fixed")

#: the axis of a moving joint without ``<axis>``: the URDF specification's (and urdfdom's,
#: pinocchio's) default; pk's own reader takes +z
_URDF_DEFAULT_AXIS = (1.0, 0.0, 0.0)


def _urdf_root(robot: URDF) -> tuple[str, dict[str, object]]:
    """The root link of a URDF that is one tree, and each child link's joint.

    Raises:
        ValueError: naming the element: a link or joint defined twice, a joint type with
            several degrees of freedom (or unknown), a joint naming an undefined link, a link
            with two parent joints, a non-zero link ``<origin>`` (not URDF), several root
            links, or links not connected to the root (a cycle).
    """
    for kind, items in (("link", robot.links), ("joint", robot.joints)):
        seen: set[str] = set()
        for item in items:
            if item.name in seen:
                raise ValueError(f"{kind} {item.name!r} is defined twice; names must be unique")
            seen.add(item.name)
    links = robot.link_map
    for link in robot.links:
        origin = getattr(link, "origin", None)
        # an identity <origin> (motoman sia10d, drake's allegro hand) means the same either way
        if origin is not None and any(v != 0.0 for v in [*(origin.xyz or ()), *(origin.rpy or ())]):
            raise ValueError(
                f"link {link.name!r} has a non-zero <origin>, which is not part of URDF "
                "(urdfdom and pinocchio ignore it, pytorch-kinematics applies it); put it on "
                "the joint"
            )
    joint_by_child: dict[str, object] = {}
    for j in robot.joints:
        if j.type not in _URDF_TYPES:
            raise ValueError(
                f"joint {j.name!r} has type {j.type!r}; supported: {', '.join(_URDF_TYPES)} "
                "(model a floating or planar joint as a chain of one-axis joints)"
            )
        for end in (j.parent, j.child):
            if end not in links:
                raise ValueError(f"joint {j.name!r} names link {end!r}, which is not defined")
        if j.child in joint_by_child:
            other = joint_by_child[j.child].name  # type: ignore[attr-defined]
            raise ValueError(
                f"link {j.child!r} is the child of two joints ({other!r} and {j.name!r}); a "
                "URDF must be a tree"
            )
        joint_by_child[j.child] = j
    roots = [link.name for link in robot.links if link.name not in joint_by_child]
    if len(roots) > 1:
        raise ValueError(
            f"the URDF has {len(roots)} root links {roots}; a URDF must be one tree "
            "(connect them by a joint)"
        )
    children: dict[str, list[str]] = {}
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j.child)
    reached = set(roots)
    todo = list(roots)
    while todo:
        for c in children.get(todo.pop(), []):
            reached.add(c)
            todo.append(c)
    lost = [link.name for link in robot.links if link.name not in reached]
    if lost:
        raise ValueError(
            f"links {lost} are not connected to a root link: their joints form a cycle; a "
            "URDF must be a tree"
        )
    return roots[0], joint_by_child


#: URDF elements that play no part in kinematics, where pk's strict parser refuses real files
#: (pr2: a ``<transmission>`` of the old format; icub: a ``<texture>`` without a file;
#: pioneer-lx: an ``<origin>`` inside a ``<geometry>``)
_NON_KINEMATIC = ("transmission", "gazebo", "material", "visual", "collision")

_MOVING = ("revolute", "continuous", "prismatic")


def _three_numbers(el: ET.Element, attr: str, what: str) -> None:
    value = el.get(attr)
    if value is None:
        return
    try:
        nums = [float(v) for v in value.split()]
    except ValueError:
        nums = []
    if len(nums) != 3 or not all(math.isfinite(v) for v in nums):
        raise ValueError(f"{what} has <{el.tag} {attr}={value!r}>, not three finite numbers")


def _check_urdf_xml(root: ET.Element) -> None:
    """Refuse by name what pk's parser refuses without naming it, or reads as a number.

    Raises:
        ValueError: a root element other than ``<robot>``, no ``<link>``, a joint ``<origin>``
            or moving-joint ``<axis>`` whose ``xyz``/``rpy`` is not three finite numbers, a
            moving joint's ``<axis>`` without ``xyz``, a ``<parent>``/``<child>`` without
            ``link``.
    """
    if root.tag != "robot":
        hint = " (an SDFormat file: use build_chain_from_sdf)" if root.tag == "sdf" else ""
        raise ValueError(f"the root element is <{root.tag}>, not <robot>: not a URDF{hint}")
    if root.find("link") is None:
        name = root.get("name")
        raise ValueError(
            f"{f'robot {name!r}' if name else '<robot>'} has no <link>; a URDF needs one"
        )
    for j in root.findall("joint"):
        what = f"joint {j.get('name')!r}"
        origin = j.find("origin")
        if origin is not None:
            _three_numbers(origin, "xyz", what)
            _three_numbers(origin, "rpy", what)
        for end in ("parent", "child"):
            el = j.find(end)
            if el is not None and el.get("link") is None:
                raise ValueError(f"{what} has a <{end}> without a link attribute")
        axis = j.find("axis")
        # fixed (and floating, planar) joints have no axis: urdfdom does not read it
        if axis is not None and j.get("type") in _MOVING:
            if axis.get("xyz") is None:
                raise ValueError(
                    f"{what} has an <axis> without xyz (URDF requires it; leave out <axis> "
                    "to turn about x)"
                )
            _three_numbers(axis, "xyz", what)


def _kinematics_only(root: ET.Element) -> str:
    """The URDF of ``root`` without the :data:`_NON_KINEMATIC` elements (anywhere in the tree)
    and without the ``<axis>`` of joints that have none (fixed, floating, planar)."""
    for parent in list(root.iter()):
        for child in list(parent):
            if child.tag in _NON_KINEMATIC:
                parent.remove(child)
    for j in root.findall("joint"):
        if j.get("type") not in _MOVING:
            for axis in j.findall("axis"):
                j.remove(axis)
    return ET.tostring(root, encoding="unicode")


def _parse_urdf(data: str) -> tuple[URDF, str]:
    """pk's parse of ``data``, and the text it parsed: where pk's parser refuses an element
    that plays no part in kinematics, the text without those elements (the chain's links then
    have no visuals); where ``data`` uses undeclared namespace prefixes, the text with them
    declared.

    Raises:
        ValueError: in one line: text that is not well-formed XML, what
            :func:`_check_urdf_xml` refuses, or what pk's parser refuses in the kinematic
            elements (with pk's path to the element).
    """
    root, data = element_tree(data, "URDF")
    _check_urdf_xml(root)
    try:
        return URDF.from_xml_string(data), data
    # pk's parser raises ParseError, and also bare AssertionError / AttributeError
    except Exception:
        pass
    try:
        lean = _kinematics_only(root)
        return URDF.from_xml_string(lean), lean
    except Exception as err:
        msg = " ".join(str(err).split()) or type(err).__name__
        raise ValueError(f"pytorch-kinematics' URDF parser refuses the file: {msg}") from None


_QUOTED = re.compile(r'"([^"]*)"')


_LOG = logging.getLogger(__name__)


@contextlib.contextmanager
def _pk_parser_messages(what: str) -> Iterator[None]:
    """Collect what pk's URDF parser reports while it reads (``Unknown tag "gazebo" in
    /robot/...``, one stderr line per element, repeated for each of its parses) and report it
    once: a warning naming the count and the first distinct tags where an element is unknown;
    one logged line (on stderr unless logging is configured) where only attributes are, e.g.
    panda's ``<dynamics D= K=>``, so that a file pk reads whole does not warn."""
    seen: dict[str, None] = {}
    old = _xmlr_core.on_error
    _xmlr_core.on_error = lambda message: seen.setdefault(str(message))
    try:
        yield
    finally:
        _xmlr_core.on_error = old
    if not seen:
        return
    names: dict[str, None] = {}
    for message in seen:
        m = _QUOTED.search(message)
        names.setdefault(m.group(1) if m else message.split(" in ")[0])
    first = ", ".join(repr(t) for t in list(names)[:5])
    more = f" and {len(names) - 5} more" if len(names) > 5 else ""
    text = (
        f"{what}: pytorch-kinematics' URDF parser skipped {len(seen)} elements or attributes "
        f"that it does not read ({len(names)} distinct: {first}{more})"
    )
    if any(m.startswith("Unknown attribute") for m in seen) and not any(
        m.startswith("Unknown tag") for m in seen
    ):
        _LOG.warning(text)
    else:
        warnings.warn(text, stacklevel=4)


def _exact_urdf_tree(data: str, dtype: torch.dtype) -> pk_frame.Frame:
    """pk's frame tree for ``data`` with all offsets and axes recomputed exactly."""
    robot, data = _parse_urdf(data)
    root_name, joint_by_child = _urdf_root(robot)
    links = robot.link_map
    if robot.joints:
        root = pk.build_chain_from_urdf(data)._root
    else:  # one link (pk's reader needs a joint)
        root = pk_frame.Frame(root_name, link=pk_frame.Link(root_name), joint=pk_frame.Joint())

    def patch(fr: pk_frame.Frame, is_root: bool) -> None:
        _cast_visuals(fr.link, dtype)
        fr.link.offset = Transform3d(dtype=dtype)
        if is_root:
            fr.joint.axis = fr.joint.axis.to(dtype)
        else:
            j = joint_by_child[fr.name]
            fr.joint.offset = _origin_transform(j.origin, dtype)  # type: ignore[attr-defined]
            if fr.joint.joint_type == "fixed":
                # a fixed joint has no axis (kinova and talos write <axis xyz="0 0 0"/>)
                fr.joint.axis = torch.tensor([0.0, 0.0, 1.0], dtype=dtype)
            else:
                name = j.name  # type: ignore[attr-defined]
                axis = j.axis if j.axis is not None else _URDF_DEFAULT_AXIS  # type: ignore[attr-defined]
                fr.joint.axis = unit_axis(axis, dtype, what=f"joint {name!r}")
        for child in fr.children:
            patch(child, False)

    if links[root_name].name != root.name:
        raise RuntimeError(f"internal: pk's root {root.name!r} is not {root_name!r}")
    patch(root, True)
    return root


def build_chain_from_urdf(
    data: str | bytes | object,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
) -> pk.Chain:
    """Build a pk ``Chain`` from URDF text with geometry exact in ``dtype``.

    Same tree, frame names, joint order and limits as ``pytorch_kinematics.build_chain_from_urdf``;
    only the numbers differ: pk's float32 offsets (about 1e-7 relative error) are replaced by
    offsets computed in float64 from the parsed ``xyz``/``rpy`` and rounded once to ``dtype``.

    Read as urdfdom (and pinocchio) read URDF: a moving joint without ``<axis>`` turns about
    (or slides along) x, the specification's default (pk's own reader takes z); fixed joints
    ignore their axis (``<axis xyz="0 0 0"/>`` or ``<axis xzy="..."/>`` on a fixed joint is
    fine); a link ``<origin>`` that is the identity is fine (not URDF, but ignoring it and
    applying it agree); namespace prefixes used without a declaration (``<sensor:camera>``,
    which urdfdom's TinyXML reads) are declared; a robot of one link and no joint is a chain
    of one frame. Text in UTF-8, -16 or -32 is decoded by its byte-order mark or its declared
    encoding. Where pk's strict parser refuses an element that plays no part in kinematics (an
    old-style ``<transmission>``, a ``<texture>`` without a file, an ``<origin>`` in a
    ``<geometry>``), the file is read without its transmission, gazebo, material, visual and
    collision elements (its links then have no visuals). ``<mimic>`` is not applied: a mimic
    joint is a joint of its own, with its own entry in q (pinocchio's default reading, and
    pk's).

    Args:
        data: URDF text (str or bytes, with or without an ``<?xml ...?>`` declaration) or a
            path to a file (str or ``os.PathLike``).
        dtype: floating dtype of the chain.
        device: device of the chain.

    Returns:
        An ordinary ``pytorch_kinematics.Chain`` with ``chain.dtype == dtype``.

    Raises:
        TypeError: ``data`` is not text, bytes or a path, or ``dtype`` is not floating.
        ValueError: in one line, naming the element: text that is not well-formed XML or
            not a ``<robot>`` with a ``<link>``; what is not one tree of one-axis joints (a
            link or joint defined twice, a floating or planar joint, a joint naming an
            undefined link, a link with two parent joints, several root links, links in a
            cycle); a non-zero link ``<origin>`` (not URDF: urdfdom ignores it, pk applies
            it); a joint ``<origin>`` or ``<axis>`` that is not three finite numbers, a moving
            joint's ``<axis>`` without ``xyz`` or with a zero axis; what pk's parser refuses
            in a kinematic element (e.g. a ``<limit>`` without ``effort``, as urdfdom).
    """
    check_dtype(dtype)
    text, path = read_xml(data, "URDF")
    with _pk_parser_messages(f"URDF {str(path)!r}" if path is not None else "URDF"):
        root = _exact_urdf_tree(text, dtype)
    return pk.Chain(root, dtype=dtype).to(device=device)


def build_serial_chain_from_urdf(
    data: str | bytes | object,
    end_link_name: str,
    root_link_name: str = "",
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
) -> pk.SerialChain:
    """Build a pk ``SerialChain`` from URDF text with geometry exact in ``dtype``.

    Args:
        data: URDF text, bytes or path (as :func:`build_chain_from_urdf`).
        end_link_name: name of the end frame (a link name).
        root_link_name: name of the root frame; "" for the URDF's root link.
        dtype: floating dtype of the chain.
        device: device of the chain.

    Returns:
        An ordinary ``pytorch_kinematics.SerialChain`` from ``root_link_name`` to
        ``end_link_name``.

    Raises:
        ValueError: if either frame name is not in the model.
    """
    chain = build_chain_from_urdf(data, dtype=dtype)
    return serial_chain(chain, end_link_name, root_link_name or None).to(device=device)
