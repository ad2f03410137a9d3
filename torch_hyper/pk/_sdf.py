"""SDFormat models as pk chains, following the SDFormat specification exactly.

The kinematics of http://sdformat.org/spec (model, link, joint, frame; pose frame semantics of
SDFormat 1.7+, with the 1.4-1.6 ``use_parent_model_frame`` axis flag):

* ``<pose>x y z r p y</pose>``: translation and fixed-axis roll-pitch-yaw,
  ``R = Rz(y) Ry(p) Rx(r)`` (``rotation_format="quat_xyzw"``: ``x y z qx qy qz qw``;
  ``degrees="true"``: angles in degrees);
* a link's pose is relative to the model frame unless ``relative_to`` names another frame; a
  joint's pose is relative to its child frame; a ``<frame>``'s pose is relative to its
  ``attached_to`` frame (default the model frame); no frame of a model may name ``world``;
* a joint's ``<parent>``/``<child>`` is a link (before 1.7) or any frame of the model (1.8;
  libsdformat reads 1.7 alike): the joint connects the links those frames are attached to;
* names: one per link, joint and frame, none reserved (``world``, ``__x__``); before 1.7, where
  a joint or frame has the name of an earlier element, it is renamed as libsdformat renames it
  (``<name>_joint``, ``<name>_frame``);
* a joint's axis ``<xyz>`` is expressed in the joint frame unless ``expressed_in`` names
  another frame; before 1.7, in the model frame when ``<use_parent_model_frame>`` is true, and
  before 1.5 (which has no such element: sdformat's 1.4 -> 1.5 conversion sets it true on every
  joint) in the model frame unless the element says false;
* at joint value q the child moves relative to the parent by rotating (revolute, continuous)
  about, or translating (prismatic) along, that axis through the joint frame origin:
  ``X_C(q) = X_P(q) X_P0^-1 X_J0 M(axis, q) X_J0^-1 X_C0`` with ``X_*0`` the poses at q = 0.

Frames of the chain: one per link (named after it, in the model frame; ``world``, where a joint
names it as parent, at the inverse of the model's ``<pose>``, which places ``placement_frame``
in the world), for a joint whose
frame is not at its child link's origin a virtual moving frame ``"<child>/<joint>"`` before it,
and one per ``<frame>``, fixed to the link it is attached to (``attached_to`` a joint: its child
link; another frame: that frame's link; the model frame, the default: the canonical link,
``canonical_link`` or the first ``<link>``). The chain's root is the model's root link (or
``world`` when a joint names it as parent). ``<include>``, nested ``<model>``, a non-empty
1.5/1.6 ``<pose frame>`` (declared but given no semantics; libsdformat reads it as
``relative_to``, Gazebo classic ignored it) and ``<use_parent_model_frame>`` in 1.7+ (which
ignores it) are refused, not skipped; so are versions outside 1.3-1.12 (1.3 reads as 1.4).
A 1.11+ ``<mimic>`` is not applied: a mimic joint is a joint of its own, with its own entry
in q (as in the URDF loader). XML is read as libsdformat's TinyXML2 reads it: a declaration
after a comment, undeclared namespace prefixes (custom elements) and ``--`` inside comments
are fine.
pk's own ``build_chain_from_sdf`` ignores joint poses and builds rpy rotations as
``Rz(r) Ry(p) Rx(y)`` (roll and yaw swapped), so it is wrong for most non-trivial models.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytorch_kinematics as pk
import torch
from pytorch_kinematics import frame as pk_frame

from ._xml import (
    check_dtype,
    element_tree,
    matrix_to_transform,
    quat_pos_matrix,
    read_xml,
    rpy_xyz_matrix,
    unit_axis,
)

__all__ = ["build_chain_from_sdf"]

_MODEL = "__model__"
_TYPES = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}


def _numbers(text: str | None, n: int, where: str) -> list[float]:
    """``n`` finite numbers of an element's text (an empty text: ``n`` zeros, the default)."""
    parts = (text or "").split()
    if not parts:
        return [0.0] * n
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{where}: cannot read {' '.join(parts)!r} as {n} finite numbers")
    return vals


def _pose(el: ET.Element | None, where: str) -> tuple[np.ndarray, str | None]:
    """(4x4 pose, relative_to or None) of a ``<pose>`` element (identity when absent)."""
    if el is None:
        return np.eye(4), None
    fmt = el.get("rotation_format", "euler_rpy")
    vals = _numbers(el.text, 7 if fmt == "quat_xyzw" else 6, f"<pose> of {where}")
    deg = el.get("degrees", "false").strip().lower() in ("true", "1")
    if fmt == "euler_rpy":
        rpy = [math.radians(v) if deg else v for v in vals[3:]]
        m = np.array(rpy_xyz_matrix(rpy, vals[:3]))
    elif fmt == "quat_xyzw":
        x, y, z, w = vals[3:]
        m = np.array(quat_pos_matrix([w, x, y, z], vals[:3]))
    else:
        raise ValueError(f"<pose> of {where}: unknown rotation_format {fmt!r}")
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


#: an XML declaration after leading comments (gazebo_models' mpl_right_arm: a licence comment
#: first), which libsdformat's TinyXML2 reads and ElementTree refuses
_LATE_DECL = re.compile(r"^((?:\s*<!--.*?-->)+)\s*<\?xml[^>]*\?>", re.S)
_COMMENT = re.compile(r"<!--.*?-->", re.S)

#: the SDFormat versions whose kinematics this loader follows (1.3 reads as 1.4: same joint pose
#: and axis definitions; the 1.3 -> 1.4 conversion changes no kinematic element)
_OLDEST, _NEWEST = (1, 3), (1, 12)


def _document(text: str) -> tuple[ET.Element, tuple[int, ...]]:
    """The ``<sdf>`` root element of ``text`` and its version."""
    text = _LATE_DECL.sub(r"\1", text, count=1)
    try:
        root, _ = element_tree(text, "SDF")
    except ValueError:
        # TinyXML2 (libsdformat) ends a comment at the first "-->", also when it holds "--"
        # (gz-sim's example worlds quote command lines in comments): comments hold no element
        lean = _COMMENT.sub("", text)
        if lean == text:
            raise
        root, _ = element_tree(lean, "SDF")
    if root.tag == "gazebo":
        raise ValueError(
            f"<gazebo version={root.get('version')!r}>: SDFormat before 1.3 (<origin pose>) is not "
            "supported; convert it with `gz sdf -p`"
        )
    if root.tag != "sdf":
        raise ValueError(f"not an SDFormat document: root element <{root.tag}>")
    raw = (root.get("version") or "").strip()
    try:
        version = tuple(int(v) for v in raw.split("."))
    except ValueError:
        version = ()
    if len(version) != 2:
        raise ValueError(f"<sdf version={raw!r}>: not an SDFormat version such as '1.9'")
    if not _OLDEST <= version <= _NEWEST:
        raise ValueError(
            f"<sdf version={raw!r}>: this loader follows SDFormat 1.3 to 1.12, whose pose and "
            "joint semantics it knows"
        )
    return root, version


def _model_element(text: str, name: str | None) -> tuple[ET.Element, tuple[int, ...]]:
    """The model to build (the one in the file, or the one named ``name``) and the version."""
    root, version = _document(text)
    worlds = root.findall("world")
    found = root.findall("model") + [m for w in worlds for m in w.findall("model")]
    names = [m.get("name") for m in found]
    if name is not None:
        picked = [m for m in found if m.get("name") == name]
        if len(picked) != 1:
            incs = [
                (i.findtext("name") or i.findtext("uri") or "").strip()
                for w in worlds
                for i in w.findall("include")
            ]
            extra = f" (and <include>s {incs}, which are not supported)" if incs else ""
            raise ValueError(
                f"model={name!r}: the file has {len(picked)} such models; its models are "
                f"{names}{extra}"
            )
    else:
        for w in worlds:
            _refuse_include(w, f"world {w.get('name')!r}")
        if len(found) != 1:
            shown = ", ".join(repr(n) for n in names[:6]) + (", ..." if len(names) > 6 else "")
            raise ValueError(
                f"expected one <model>, found {len(found)} ({shown}); pass model=<name> to "
                "build one"
            )
        picked = found
    model = picked[0]
    if model.find("model") is not None:
        raise ValueError(f"model {model.get('name')!r} has nested models; not supported")
    _refuse_include(model, f"model {model.get('name')!r}")
    return model, version


_SUFFIX = {"link": "_link", "joint": "_joint", "frame": "_frame"}


def _reserved(name: str) -> bool:
    return name == "world" or (len(name) >= 4 and name.startswith("__") and name.endswith("__"))


def _named(model: ET.Element, version: tuple[int, ...]) -> list[tuple[str, ET.Element]]:
    """``(name, element)`` of every link, joint and frame, in document order.

    One name per element across the three kinds (SDFormat 1.7+); in older files, where a link
    and a joint could share a name, a later joint or frame is renamed as libsdformat renames
    it (``<name>_joint``, ``<name>_frame``, then ``_joint0``, ...).
    """
    out: list[tuple[str, ET.Element]] = []
    kind_of: dict[str, str] = {}
    where = f"model {model.get('name')!r}"
    for el in model:
        if el.tag not in _SUFFIX:
            continue
        name = (el.get("name") or "").strip()
        if not name:
            raise ValueError(f"{where} has a <{el.tag}> without a name")
        if _reserved(name):
            raise ValueError(f"{el.tag} {name!r} in {where}: the name is reserved in SDFormat")
        if name in kind_of:
            old = kind_of[name]
            if version >= (1, 7) or old == el.tag:
                raise ValueError(f"name {name!r} is used twice in {where}")
            if el.tag == "link":
                # libsdformat renames the link, and then joints naming it mean the other element
                raise ValueError(
                    f"link {name!r} in {where} comes after a {old} of that name; rename one"
                )
            base, i, name = name, 0, name + _SUFFIX[el.tag]
            while name in kind_of:
                name, i = f"{base}{_SUFFIX[el.tag]}{i}", i + 1
        kind_of[name] = el.tag
        out.append((name, el))
    return out


def _resolve(
    named: list[tuple[str, ET.Element]], version: tuple[int, ...]
) -> dict[str, np.ndarray]:
    """Model-frame poses at q = 0 of every link, joint and frame."""
    raw: dict[str, tuple[np.ndarray, str]] = {}
    for name, el in named:
        what = f"{el.tag} {name!r}"
        m, rel = _pose(el.find("pose"), what)
        if el.tag == "link":
            default = _MODEL
        elif el.tag == "joint":
            default = _text(el, "child", f"joint {name!r}")
            if default == "world":
                raise ValueError(f"joint {name!r} has child 'world', which SDFormat forbids")
            if version >= (1, 7) and el.find("axis/use_parent_model_frame") is not None:
                raise ValueError(
                    f"joint {name!r} has <use_parent_model_frame>, which SDFormat 1.7+ ignores; "
                    'write <xyz expressed_in="__model__"> (or remove it)'
                )
        else:
            default = (el.get("attached_to") or "").strip() or _MODEL
        raw[name] = (m, rel or default)
    out: dict[str, np.ndarray] = {_MODEL: np.eye(4)}

    def get(name: str, seen: tuple[str, ...]) -> np.ndarray:
        if name in out:
            return out[name]
        if name in seen:
            raise ValueError(f"pose frames form a cycle: {' -> '.join(seen + (name,))}")
        if name not in raw:
            if name == "world":
                raise ValueError(
                    f"pose of {seen[-1]!r} is relative to 'world', which a model's frames cannot "
                    "name (SDFormat)"
                )
            raise ValueError(f"pose relative_to {name!r}: no such frame in the model")
        m, rel = raw[name]
        out[name] = get(rel, seen + (name,)) @ m
        return out[name]

    for n in raw:
        get(n, ())
    return out


def _world_in_model(model: ET.Element, x0: dict[str, np.ndarray]) -> np.ndarray:
    """The world frame's pose in the model frame: the inverse of the model's ``<pose>``
    (which places ``placement_frame``, default the model frame, in the world)."""
    name = model.get("name")
    m, rel = _pose(model.find("pose"), f"model {name!r}")
    if rel not in (None, "", "world"):
        raise ValueError(
            f"model {name!r} has a joint to 'world' and a pose relative_to {rel!r}; only a pose "
            "in the world frame is supported there"
        )
    place = (model.get("placement_frame") or "").strip()
    if place:
        if place not in x0:
            raise ValueError(f"model {name!r}: placement_frame {place!r} is not in the model")
        m = m @ _rel(x0[place], np.eye(4))
    return _rel(m, np.eye(4))


def _sdf_tree(text: str, dtype: torch.dtype, model_name: str | None) -> pk_frame.Frame:
    model, version = _model_element(text, model_name)
    named = _named(model, version)
    x0 = _resolve(named, version)
    links = [n for n, el in named if el.tag == "link"]
    joints = {n: el for n, el in named if el.tag == "joint"}
    elems = {n: el for n, el in named if el.tag == "frame"}
    canonical = (model.get("canonical_link") or "").strip() or (links[0] if links else "")

    def attached_link(name: str, seen: tuple[str, ...]) -> str:
        """The link that the frame ``name`` is attached to (SDFormat 1.7+)."""
        if name in links:
            return name
        if name in seen:
            raise ValueError(f"frames attached_to form a cycle: {' -> '.join(seen + (name,))}")
        if name in joints:
            return attached_link(_text(joints[name], "child", f"joint {name!r}"), seen + (name,))
        if name in (_MODEL, ""):
            if canonical not in links:
                raise ValueError(f"canonical_link {canonical!r} is not a link of the model")
            return canonical
        if name in elems:
            to = (elems[name].get("attached_to") or "").strip() or _MODEL
            return attached_link(to, seen + (name,))
        if name == "world":
            raise ValueError(f"{seen[-1]!r} is attached to 'world', which a model cannot name")
        raise ValueError(f"frame {seen[-1]!r} is attached to {name!r}, which is not in the model")

    ends: dict[str, tuple[str, str]] = {}  # joint -> (parent link or "world", child link)
    by_child: dict[str, str] = {}
    kids: dict[str, list[str]] = {}
    for name, j in joints.items():
        resolved = []
        for end in ("parent", "child"):
            frame = _text(j, end, f"joint {name!r}")
            if frame == "world":
                if end == "child":
                    raise ValueError(f"joint {name!r} has child 'world', which SDFormat forbids")
                resolved.append(frame)
            elif frame in links:
                resolved.append(frame)
            elif version >= (1, 7) and (frame in joints or frame in elems or frame == _MODEL):
                # SDFormat 1.8 (and libsdformat for 1.7): a joint's parent or child may be any
                # frame of the model; the joint connects the links those frames are attached to
                resolved.append(attached_link(frame, (name,)))
            else:
                raise ValueError(f"joint {name!r} names link {frame!r}, which is not in the model")
        parent, child = resolved
        if parent == child:
            raise ValueError(
                f"joint {name!r} connects link {child!r} to itself (its parent and child frames "
                "are attached to the same link)"
            )
        if child in by_child:
            raise ValueError(
                f"link {child!r} is the child of two joints ({by_child[child]!r} and {name!r}); "
                "a kinematic tree needs one parent per link"
            )
        ends[name] = (parent, child)
        by_child[child] = name
        kids.setdefault(parent, []).append(name)
    roots = [n for n in links if n not in by_child]
    if "world" in kids:
        roots = ["world"] + roots
        x0["world"] = _world_in_model(model, x0)
    if len(roots) != 1:
        raise ValueError(
            f"the model's joints leave {len(roots)} root links {roots}; a chain needs exactly one"
        )

    def tf(m: np.ndarray):  # noqa: ANN202
        return matrix_to_transform(m.tolist(), dtype)

    # each <frame> is a fixed frame on the link it is attached to: a link, a joint's child link,
    # another frame's link, or (the model frame) the canonical link
    frames_on: dict[str, list[str]] = {}
    for fname in elems:
        frames_on.setdefault(attached_link(fname, ()), []).append(fname)

    def joint_frames(name: str, parent: str) -> tuple[pk_frame.Frame, pk_frame.Frame]:
        j = joints[name]
        kind = j.get("type", "")
        child = ends[name][1]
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
        a = np.array(_numbers(xyz_el.text, 3, f"<axis><xyz> of joint {name!r}"))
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
            if frame_of_axis == "world":
                raise ValueError(
                    f"joint {name!r}: axis expressed_in 'world', which a model cannot name"
                )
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
            recurse(last, ends[jn][1])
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
    model: str | None = None,
) -> pk.Chain:
    """Build a pk ``Chain`` from SDFormat that follows the specification exactly.

    See the module docstring for the conventions; every pose is computed in float64 and rounded
    once to ``dtype``. Frames are in the model frame (the model's own ``<pose>`` is not applied
    to them; it only places the ``world`` frame of a model jointed to the world).

    Args:
        data: SDF text (str or bytes, with or without an XML declaration) or a path.
        dtype: floating dtype of the chain.
        device: device of the chain.
        model: the name of the ``<model>`` to build, where the file (a ``<world>``) has several;
            None: the file's only model.

    Returns:
        An ordinary ``pytorch_kinematics.Chain``.

    Raises:
        TypeError: ``data`` is not text, bytes or a path, or ``dtype`` is not floating.
        ValueError: in one line, naming the element: text that is not well-formed XML, not
            ``<sdf>`` or of an unknown version; no or several models (without ``model``); an
            unsupported joint type, a link with two parent joints, several root links, a joint
            connecting a link to itself, an unknown or cyclic pose frame or ``attached_to``, a
            reference to ``world`` inside the model, a duplicate or reserved name, a missing
            element, a pose or axis that is not finite numbers, an ``<include>`` or nested
            model, a ``<pose frame>``, two chain frames with one name.
    """
    check_dtype(dtype)
    text, _ = read_xml(data, "SDF")
    return pk.Chain(_sdf_tree(text, dtype, model), dtype=dtype).to(device=device)
