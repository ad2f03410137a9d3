"""SDFormat models as pk chains, following the SDFormat specification exactly.

The kinematics of http://sdformat.org/spec (model, link, joint, frame; pose frame semantics of
SDFormat 1.7+, with the 1.4-1.6 ``use_parent_model_frame`` axis flag):

* ``<pose>x y z r p y</pose>``: translation and fixed-axis roll-pitch-yaw,
  ``R = Rz(y) Ry(p) Rx(r)`` (``rotation_format="quat_xyzw"``: ``x y z qx qy qz qw``;
  ``degrees="true"``: angles in degrees);
* a link's pose is relative to the model frame unless ``relative_to`` names another frame; a
  joint's pose is relative to its child link; a ``<frame>``'s pose is relative to its
  ``attached_to`` frame (default the model frame);
* a joint's axis ``<xyz>`` is expressed in the joint frame unless ``expressed_in`` names
  another frame; before 1.7, in the model frame when ``<use_parent_model_frame>`` is true, and
  before 1.5 (which has no such element: sdformat's 1.4 -> 1.5 conversion sets it true on every
  joint) in the model frame unless the element says false;
* at joint value q the child moves relative to the parent by rotating (revolute, continuous)
  about, or translating (prismatic) along, that axis through the joint frame origin:
  ``X_C(q) = X_P(q) X_P0^-1 X_J0 M(axis, q) X_J0^-1 X_C0`` with ``X_*0`` the poses at q = 0.

Frames of the chain: one per link (named after it, in the model frame), for a joint whose
frame is not at its child link's origin a virtual moving frame ``"<child>/<joint>"`` before it,
and one per ``<frame>``, fixed to the link it is attached to (``attached_to`` a joint: its child
link; another frame: that frame's link; the model frame, the default: the canonical link,
``canonical_link`` or the first ``<link>``). The chain's root is the model's root link (or
``world`` when a joint names it as parent). ``<include>``, nested ``<model>`` and a non-empty
1.5/1.6 ``<pose frame>`` (declared but given no semantics) are refused, not skipped.
pk's own ``build_chain_from_sdf`` ignores joint poses and builds rpy rotations as
``Rz(r) Ry(p) Rx(y)`` (roll and yaw swapped), so it is wrong for most non-trivial models.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytorch_kinematics as pk
import torch
from pytorch_kinematics import frame as pk_frame

from ._xml import (
    check_dtype,
    matrix_to_transform,
    quat_pos_matrix,
    read_xml,
    rpy_xyz_matrix,
    unit_axis,
)

__all__ = ["build_chain_from_sdf"]

_MODEL = "__model__"
_TYPES = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}


def _pose(el: ET.Element | None, where: str) -> tuple[np.ndarray, str | None]:
    """(4x4 pose, relative_to or None) of a ``<pose>`` element (identity when absent)."""
    if el is None:
        return np.eye(4), None
    vals = [float(v) for v in (el.text or "").split()] or [0.0] * 6
    fmt = el.get("rotation_format", "euler_rpy")
    deg = el.get("degrees", "false").strip().lower() in ("true", "1")
    if fmt == "euler_rpy" and len(vals) == 6:
        rpy = [math.radians(v) if deg else v for v in vals[3:]]
        m = np.array(rpy_xyz_matrix(rpy, vals[:3]))
    elif fmt == "quat_xyzw" and len(vals) == 7:
        x, y, z, w = vals[3:]
        m = np.array(quat_pos_matrix([w, x, y, z], vals[:3]))
    else:
        raise ValueError(f"<pose> of {where}: cannot read {el.text!r} as {fmt}")
    if (el.get("frame") or "").strip():
        # 1.5/1.6 declared //pose/@frame without defining its semantics (sdformat ignored it)
        raise ValueError(
            f"<pose frame={el.get('frame')!r}> of {where}: the frame attribute has no defined "
            "semantics; use relative_to (SDFormat 1.7+)"
        )
    rel = el.get("relative_to")
    return m, (rel.strip() if rel else None)


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` for rigid transforms (``a^-1 = [R^T | -R^T t]``, no general solve)."""
    inv = np.eye(4)
    inv[:3, :3] = a[:3, :3].T
    inv[:3, 3] = -(a[:3, :3].T @ a[:3, 3])
    return inv @ b


def _text(el: ET.Element, tag: str, where: str) -> str:
    sub = el.find(tag)
    if sub is None or not (sub.text or "").strip():
        raise ValueError(f"{where} has no <{tag}>")
    return (sub.text or "").strip()


def _refuse_include(parent: ET.Element, where: str) -> None:
    """Refuse an ``<include>``: the model it names would be missing from the chain."""
    inc = parent.find("include")
    if inc is not None:
        uri = (inc.findtext("uri") or "").strip()
        raise ValueError(
            f"{where} has an <include>{f' {uri!r}' if uri else ''}; included models are not "
            "supported (merge them into one <model>, e.g. with `gz sdf -p`)"
        )


def _model_element(text: str) -> tuple[ET.Element, tuple[int, ...]]:
    root = ET.fromstring(text)
    if root.tag != "sdf":
        raise ValueError(f"not an SDFormat document: root element <{root.tag}>")
    version = tuple(int(v) for v in root.get("version", "1.7").split(".")[:2])
    for w in root.findall("world"):
        _refuse_include(w, f"world {w.get('name')!r}")
    models = root.findall("model") or [m for w in root.findall("world") for m in w.iter("model")]
    if len(models) != 1:
        raise ValueError(f"expected one <model>, found {len(models)}")
    model = models[0]
    if model.find("model") is not None:
        raise ValueError(f"model {model.get('name')!r} has nested models; not supported")
    _refuse_include(model, f"model {model.get('name')!r}")
    return model, version


def _resolve(model: ET.Element) -> tuple[dict[str, np.ndarray], dict[str, ET.Element]]:
    """Model-frame poses at q = 0 of every link, joint and frame."""
    raw: dict[str, tuple[np.ndarray, str]] = {}
    joints: dict[str, ET.Element] = {}
    for link in model.findall("link"):
        name = link.get("name") or ""
        m, rel = _pose(link.find("pose"), f"link {name!r}")
        raw[name] = (m, rel or _MODEL)
    for j in model.findall("joint"):
        name = j.get("name") or ""
        joints[name] = j
        m, rel = _pose(j.find("pose"), f"joint {name!r}")
        raw[name] = (m, rel or _text(j, "child", f"joint {name!r}"))
    for f in model.findall("frame"):
        name = f.get("name") or ""
        m, rel = _pose(f.find("pose"), f"frame {name!r}")
        raw[name] = (m, rel or f.get("attached_to") or _MODEL)
    names = [el.get("name") or "" for el in model if el.tag in ("link", "joint", "frame")]
    for n in names:
        if not n:
            raise ValueError(f"model {model.get('name')!r} has an unnamed link, joint or frame")
        if names.count(n) > 1:
            raise ValueError(f"name {n!r} is used twice in model {model.get('name')!r}")
    out: dict[str, np.ndarray] = {_MODEL: np.eye(4), "world": np.eye(4)}

    def get(name: str, seen: tuple[str, ...]) -> np.ndarray:
        if name in out:
            return out[name]
        if name in seen:
            raise ValueError(f"pose frames form a cycle: {' -> '.join(seen + (name,))}")
        if name not in raw:
            raise ValueError(f"pose relative_to {name!r}: no such frame in the model")
        m, rel = raw[name]
        out[name] = get(rel, seen + (name,)) @ m
        return out[name]

    for n in raw:
        get(n, ())
    return out, joints


def _sdf_tree(text: str, dtype: torch.dtype) -> pk_frame.Frame:
    model, version = _model_element(text)
    x0, joints = _resolve(model)
    links = [link.get("name") or "" for link in model.findall("link")]
    by_child: dict[str, str] = {}
    kids: dict[str, list[str]] = {}
    for name, j in joints.items():
        parent = _text(j, "parent", f"joint {name!r}")
        child = _text(j, "child", f"joint {name!r}")
        for end in (parent, child):
            if end not in links and end != "world":
                raise ValueError(f"joint {name!r} names link {end!r}, which is not in the model")
        if child in by_child:
            raise ValueError(
                f"link {child!r} is the child of two joints ({by_child[child]!r} and {name!r}); "
                "a kinematic tree needs one parent per link"
            )
        by_child[child] = name
        kids.setdefault(parent, []).append(name)
    roots = [n for n in links if n not in by_child]
    if "world" in kids:
        roots = ["world"] + roots
    if len(roots) != 1:
        raise ValueError(
            f"the model's joints leave {len(roots)} root links {roots}; a chain needs exactly one"
        )

    def tf(m: np.ndarray):  # noqa: ANN202
        return matrix_to_transform(m.tolist(), dtype)

    # each <frame> is a fixed frame on the link it is attached to: a link, a joint's child link,
    # another frame's link, or (the model frame) the canonical link
    elems = {f.get("name") or "": f for f in model.findall("frame")}
    canonical = model.get("canonical_link") or (links[0] if links else "")

    def attached_link(name: str, seen: tuple[str, ...]) -> str:
        if name in links or (name == "world" and name == roots[0]):
            return name
        if name in joints:
            return _text(joints[name], "child", f"joint {name!r}")
        if name in (_MODEL, ""):
            if canonical not in links:
                raise ValueError(f"canonical_link {canonical!r} is not a link of the model")
            return canonical
        if name in seen:
            raise ValueError(f"frames attached_to form a cycle: {' -> '.join(seen + (name,))}")
        if name in elems:
            return attached_link(elems[name].get("attached_to") or _MODEL, seen + (name,))
        raise ValueError(f"frame {seen[-1]!r} is attached to {name!r}, which is not in the model")

    frames_on: dict[str, list[str]] = {}
    for fname in elems:
        frames_on.setdefault(attached_link(fname, ()), []).append(fname)

    def joint_frames(name: str, parent: str) -> tuple[pk_frame.Frame, pk_frame.Frame]:
        j = joints[name]
        kind = j.get("type", "")
        child = _text(j, "child", f"joint {name!r}")
        xj, xc, xp = x0[name], x0[child], x0[parent]
        if kind == "fixed":
            fr = pk_frame.Frame(
                name=child,
                link=pk_frame.Link(child),
                joint=pk_frame.Joint(name, offset=tf(_rel(xp, xc)), dtype=dtype),
            )
            return fr, fr
        if kind not in _TYPES:
            raise ValueError(
                f"joint {name!r} is of type {kind!r}; only revolute, continuous, prismatic and "
                "fixed joints are supported"
            )
        axis_el = j.find("axis")
        xyz_el = None if axis_el is None else axis_el.find("xyz")
        if axis_el is None or xyz_el is None:
            raise ValueError(f"joint {name!r} has no <axis><xyz>")
        a = np.array([float(v) for v in (xyz_el.text or "").split()])
        frame_of_axis = xyz_el.get("expressed_in")
        upm = axis_el.find("use_parent_model_frame")
        if frame_of_axis is None and version < (1, 7):
            # 1.4 axes are in the parent model frame (sdformat's 1.4 -> 1.5 conversion adds
            # use_parent_model_frame=true to every joint); 1.5 and 1.6 default to false
            in_model = version < (1, 5)
            if upm is not None:
                in_model = (upm.text or "").strip().lower() in ("true", "1")
            if in_model:
                frame_of_axis = _MODEL
        if frame_of_axis:
            if frame_of_axis not in x0:
                raise ValueError(f"joint {name!r}: axis expressed_in unknown {frame_of_axis!r}")
            a = xj[:3, :3].T @ x0[frame_of_axis][:3, :3] @ a
        lims = None
        lim = axis_el.find("limit")
        if kind != "continuous" and lim is not None and lim.find("lower") is not None:
            lims = (float(_text(lim, "lower", name)), float(_text(lim, "upper", name)))
        direct = bool(np.array_equal(xj, xc))  # joint frame at the child's origin
        post = np.eye(4) if direct else _rel(xj, xc)
        fname = child if direct else f"{child}/{name}"
        joint = pk_frame.Joint(
            name,
            offset=tf(_rel(xp, xj)),
            joint_type=_TYPES[kind],
            limits=lims,
            dtype=dtype,
        )
        joint.axis = unit_axis(a.tolist(), dtype, what=f"joint {name!r}")
        moving = pk_frame.Frame(name=fname, link=pk_frame.Link(fname), joint=joint)
        if direct:
            return moving, moving
        body = pk_frame.Frame(
            name=child,
            link=pk_frame.Link(child),
            joint=pk_frame.Joint(name + "_child_offset", offset=tf(post), dtype=dtype),
        )
        moving.children = [body]
        return moving, body

    claimed: set[str] = set()

    def claim(fr: pk_frame.Frame) -> pk_frame.Frame:
        # a virtual "<child>/<joint>" frame may meet a link or frame whose name has a "/"
        if fr.name in claimed:
            raise ValueError(f"frame name {fr.name!r} is used twice in the chain; rename one")
        claimed.add(fr.name)
        return fr

    def recurse(fr: pk_frame.Frame, link: str) -> None:
        out = []
        for jn in kids.get(link, []):
            first, last = joint_frames(jn, link)
            claim(first)
            if last is not first:
                claim(last)
            recurse(last, _text(joints[jn], "child", jn))
            out.append(first)
        for fname in frames_on.get(link, []):
            off = tf(_rel(x0[link], x0[fname]))
            leaf = pk_frame.Frame(
                name=fname, link=pk_frame.Link(fname, offset=off), joint=pk_frame.Joint(dtype=dtype)
            )
            out.append(claim(leaf))
        fr.children = out

    root_name = roots[0]
    root = pk_frame.Frame(
        name=root_name,
        link=pk_frame.Link(root_name, offset=tf(x0[root_name])),
        joint=pk_frame.Joint(dtype=dtype),
    )
    recurse(claim(root), root_name)
    return root


def build_chain_from_sdf(
    data: str | bytes | object,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
) -> pk.Chain:
    """Build a pk ``Chain`` from SDFormat that follows the specification exactly.

    See the module docstring for the conventions; every pose is computed in float64 and rounded
    once to ``dtype``. Frames are in the model frame (the model's own ``<pose>`` is not applied).

    Args:
        data: SDF text (str or bytes, with or without an XML declaration) or a path.
        dtype: floating dtype of the chain.
        device: device of the chain.

    Returns:
        An ordinary ``pytorch_kinematics.Chain``.

    Raises:
        TypeError: ``data`` is not text, bytes or a path, or ``dtype`` is not floating.
        ValueError: an unsupported joint type, a link with two parent joints, several root
            links, an unknown or cyclic pose frame or ``attached_to``, a missing element, an
            ``<include>`` or nested model, a ``<pose frame>``, two chain frames with one name
            (each named).
    """
    check_dtype(dtype)
    text, _ = read_xml(data, "SDF")
    return pk.Chain(_sdf_tree(text, dtype), dtype=dtype).to(device=device)
