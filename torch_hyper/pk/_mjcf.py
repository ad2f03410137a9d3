"""MJCF models as pk chains that follow MuJoCo's own kinematics exactly.

MuJoCo's ``mj_kinematics`` places a body at ``parent * (body_pos, body_quat)`` and then applies
the body's joints in order, each in the body's current frame:

* hinge with axis ``a`` and anchor ``p`` (``<joint pos>``): ``Trans(p) Rot(a, q - ref) Trans(-p)``
  (the body turns about the anchor, its origin moves);
* slide: ``Trans(a (q - ref))``;

with ``ref`` the joint's reference position (``qpos0``). A pk frame moves by a rotation about its
own origin and has no offset after its motion, so a body whose joints need it (an anchor off the
body origin, or several joints) becomes a chain of *virtual frames* ``"<body>/<joint>"``, one per
joint, followed by the body's own fixed frame; a body with one joint at its origin is a single
moving frame. Body frames (named after the body) and site frames then coincide with MuJoCo's
``xpos``/``xmat`` and ``site_xpos``/``site_xmat``. All offsets are MuJoCo's compiled float64
numbers, rounded once to the chain's dtype.

MuJoCo's compiler does the reading (``<default>`` classes, ``childclass``, ``<frame>``,
``<include>``, every orientation form, ``<compiler angle eulerseq>``), so the chain follows
whatever MuJoCo makes of the file. A floating base (free joint) is offered as the tree below it,
in its frame (``body=``); a model whose mesh or texture files are missing is compiled without
them, as kinematics needs none; equality constraints (coupled joints, closed loops) are named
in a warning and not imposed. Checked against ``mj_kinematics`` on the MuJoCo Menagerie
(``tests/test_real_mjcf_models.py``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import pytorch_kinematics as pk
import torch
from pytorch_kinematics import frame as pk_frame
from pytorch_kinematics.transforms import Transform3d

from ._xml import check_dtype, matrix_to_transform, quat_pos_matrix, read_xml, unit_axis

__all__ = ["build_chain_from_mjcf", "build_serial_chain_from_mjcf"]

Mat = list[list[float]]


def _eye() -> Mat:
    return [[1.0 if i == j else 0.0 for j in range(4)] for i in range(4)]


def _mm(a: Mat, b: Mat) -> Mat:
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def _trans(p: Sequence[float]) -> Mat:
    m = _eye()
    for i in range(3):
        m[i][3] = float(p[i])
    return m


def _rot(a: Sequence[float], angle: float) -> Mat:
    """Rotation by ``angle`` about the unit axis ``a`` (Rodrigues, float64)."""
    x, y, z = (float(v) for v in a)
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return [
        [c + x * x * t, x * y * t - z * s, x * z * t + y * s, 0.0],
        [y * x * t + z * s, c + y * y * t, y * z * t - x * s, 0.0],
        [z * x * t - y * s, z * y * t + x * s, c + z * z * t, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]


def _tf(m: Mat | None, dtype: torch.dtype) -> Transform3d | None:
    return None if m is None else matrix_to_transform(m, dtype)


def _mjcf_tree(m, root_id: int, dtype: torch.dtype, with_sites: bool = True) -> pk_frame.Frame:  # noqa: ANN001
    import mujoco

    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    free = int(mujoco.mjtJoint.mjJNT_FREE)
    kinds = {int(mujoco.mjtJoint.mjJNT_BALL): "ball", free: "free"}
    body_name = [m.body(i).name or f"body{i}" for i in range(m.nbody)]
    body_name[0] = m.body(0).name or "world"
    names: dict[str, str] = {}
    # pk indexes q by joint name: a generated name must not repeat any joint name of the model
    # (named ones, other generated ones, the fixed helpers below), whatever the root
    taken = {m.joint(j).name for j in range(m.njnt)} - {""}

    def fresh(base: str) -> str:
        name, n = base, 0
        while name in taken:
            n += 1
            name = f"{base}_{n}"
        taken.add(name)
        return name

    joint_name = []
    for j in range(m.njnt):
        b = int(m.jnt_bodyid[j])
        gen = f"{body_name[b]}_joint{j - int(m.body_jntadr[b])}"
        joint_name.append(m.joint(j).name or fresh(gen))

    def claim(name: str, what: str) -> str:
        if name in names:
            raise ValueError(
                f"frame name {name!r} is used by {names[name]} and by {what}; rename one "
                "(pk chains need unique frame names)"
                + (
                    ", or pass sites=False to leave site frames out"
                    if "site" in what + names[name]
                    else ""
                )
            )
        names[name] = what
        return name

    children: dict[int, list[int]] = {}
    for i in range(1, m.nbody):
        children.setdefault(int(m.body_parentid[i]), []).append(i)
    sites: dict[int, list[int]] = {}
    for i in range(m.nsite if with_sites else 0):
        sites.setdefault(int(m.site_bodyid[i]), []).append(i)

    def visuals(bid: int) -> list[pk_frame.Visual]:
        out = []
        for gid in range(m.ngeom):
            if int(m.geom_bodyid[gid]) == bid:
                off = matrix_to_transform(quat_pos_matrix(m.geom_quat[gid], m.geom_pos[gid]), dtype)
                out.append(
                    pk_frame.Visual(
                        offset=off, geom_type=m.geom_type[gid], geom_param=m.geom_size[gid]
                    )
                )
        return out

    def body_frames(bid: int, floating: bool = False) -> tuple[pk_frame.Frame, pk_frame.Frame]:
        """(first frame, body frame) of body ``bid``: its virtual joint frames, then itself.

        ``floating``: ``bid`` is a floating-base root, at the identity, its free joint left out.
        """
        name = claim(body_name[bid], f"body {bid}")
        offset = None if floating else quat_pos_matrix(m.body_quat[bid], m.body_pos[bid])
        joints = []
        for k in range(0 if floating else int(m.body_jntnum[bid])):
            jid = int(m.body_jntadr[bid]) + k
            jtype = int(m.jnt_type[jid])
            jname = joint_name[jid]
            # errors name the joint as the file does: an unnamed one by its place in the body
            label = f"joint {jname!r}" if m.joint(jid).name else f"the unnamed joint {k}"
            if jtype == free:
                raise ValueError(
                    f"{label} of body {name!r} is a free joint (a floating base), which "
                    f"a pk chain cannot hold; pass body={name!r} for the tree below it, in that "
                    "body's frame"
                )
            if jtype not in (hinge, slide):
                raise ValueError(
                    f"{label} of body {name!r} is a {kinds.get(jtype, jtype)} joint; "
                    "only hinge and slide joints are supported (a ball joint can be written "
                    "as three hinges)"
                )
            axis = [float(v) for v in m.jnt_axis[jid]]
            ref = float(m.qpos0[int(m.jnt_qposadr[jid])])
            pos = [float(v) for v in m.jnt_pos[jid]] if jtype == hinge else [0.0, 0.0, 0.0]
            lims = None
            if bool(m.jnt_limited[jid]):
                lims = (float(m.jnt_range[jid][0]), float(m.jnt_range[jid][1]))
            joints.append((jname, jtype == hinge, axis, ref, pos, lims))
        if not joints:
            fr = pk_frame.Frame(
                name=name,
                link=pk_frame.Link(name, offset=_tf(offset, dtype)),
                joint=pk_frame.Joint(fresh(name + "_fixed_joint"), dtype=dtype),
            )
            fr.link.visuals = visuals(bid)
            return fr, fr
        direct = len(joints) == 1 and all(v == 0.0 for v in joints[0][4])
        frames: list[pk_frame.Frame] = []
        prev_pos = [0.0, 0.0, 0.0]
        for k, (jname, is_hinge, axis, ref, pos, lims) in enumerate(joints):
            # the reference position: Rot(a, q - ref) = Rot(a, -ref) Rot(a, q), and likewise
            # for a slide, so ref goes into the constant offset before the motion
            refm = _rot(axis, -ref) if is_hinge else _trans([-ref * a for a in axis])
            joff = _mm(_mm(_trans([-v for v in prev_pos]), _trans(pos)), refm)
            fname = name if direct else claim(f"{name}/{jname}", f"joint {jname!r}")
            joint = pk_frame.Joint(
                jname,
                offset=_tf(joff, dtype),
                joint_type="revolute" if is_hinge else "prismatic",
                limits=lims,
                dtype=dtype,
            )
            joint.axis = unit_axis(axis, dtype, what=f"joint {jname!r}")
            link = pk_frame.Link(fname, offset=_tf(offset if k == 0 else None, dtype))
            frames.append(pk_frame.Frame(name=fname, link=link, joint=joint))
            prev_pos = pos
        if not direct:
            back = _trans([-v for v in prev_pos])
            frames.append(
                pk_frame.Frame(
                    name=name,
                    link=pk_frame.Link(name),
                    joint=pk_frame.Joint(
                        fresh(name + "_fixed_joint"), offset=_tf(back, dtype), dtype=dtype
                    ),
                )
            )
        for a, b in zip(frames[:-1], frames[1:]):
            a.children = [b]
        frames[-1].link.visuals = visuals(bid)
        return frames[0], frames[-1]

    def recurse(fr: pk_frame.Frame, bid: int) -> None:
        kids = []
        for cid in children.get(bid, []):
            first, last = body_frames(cid)
            recurse(last, cid)
            kids.append(first)
        for sid in sites.get(bid, []):
            sname = claim(m.site(sid).name or f"site{sid}", f"site {sid}")
            off = quat_pos_matrix(m.site_quat[sid], m.site_pos[sid])
            kids.append(
                pk_frame.Frame(
                    name=sname,
                    link=pk_frame.Link(sname, offset=_tf(off, dtype)),
                    joint=pk_frame.Joint(dtype=dtype),
                )
            )
        fr.children = fr.children + kids

    if root_id == 0:
        root = pk_frame.Frame(
            claim(body_name[0], "the world body"),
            link=pk_frame.Link(body_name[0]),
            joint=pk_frame.Joint(dtype=dtype),
        )
        root.link.visuals = visuals(0)
        recurse(root, 0)
        return root
    adr, num = int(m.body_jntadr[root_id]), int(m.body_jntnum[root_id])
    if any(int(m.jnt_type[j]) != free for j in range(adr, adr + num)):
        raise ValueError(
            f"root body {body_name[root_id]!r} has hinge, slide or ball joints; pick its parent "
            "(or the world) as root"
        )
    # a floating base: the tree below it in its own frame, which its free joint never moves
    root, last = body_frames(root_id, floating=num > 0)
    recurse(last, root_id)
    return root


def _model(data: str | bytes | object, assets: dict[str, bytes] | None):  # noqa: ANN202
    import mujoco

    text, path = read_xml(data, "MJCF")
    try:
        if path is not None:
            # from the path, so that <include> and asset files resolve next to the file
            return mujoco.MjModel.from_xml_path(str(path), assets)
        return mujoco.MjModel.from_xml_string(text, assets=assets)
    except ValueError as err:  # MuJoCo's compiler: "XML Error: ...\nElement '...', line N\n"
        lines = _lines(err)
        if not any(ln.startswith("Error: Error opening file") for ln in lines):
            raise ValueError("MuJoCo cannot compile the MJCF: " + "; ".join(lines)) from None
    # an asset file is missing (meshes are often not shipped with a model's XML): kinematics
    # never needs one, so compile the model without mesh, height-field, skin and texture files
    try:
        if path is not None:
            spec = mujoco.MjSpec.from_file(str(path), assets=assets)
        else:
            spec = mujoco.MjSpec.from_string(text, assets=assets)
        _drop_asset_files(spec)
        model = spec.compile()
    except ValueError as err:
        raise ValueError("MuJoCo cannot compile the MJCF: " + "; ".join(_lines(err))) from None
    warnings.warn(
        f"MJCF {lines[0].removeprefix('Error: ')}: compiled without mesh, height-field, skin and "
        "texture files (the kinematics is exact; mesh geoms are spheres in the frames' visuals)",
        UserWarning,
        stacklevel=3,
    )
    return model


def _drop_asset_files(spec) -> None:  # noqa: ANN001
    """Make ``spec`` compile without reading any asset file; body, joint and site frames stay.

    A geom that names a mesh or height field (a primitive fitted to a mesh among them) becomes
    a massless sphere; every body keeps a positive mass and inertia, which MuJoCo's compiler
    insists on and which kinematics ignores.
    """
    import mujoco

    t = mujoco.mjtGeom
    for g in spec.geoms:
        if g.meshname or g.hfieldname or g.type in (t.mjGEOM_MESH, t.mjGEOM_HFIELD, t.mjGEOM_SDF):
            g.type, g.meshname, g.hfieldname = t.mjGEOM_SPHERE, "", ""
            g.size = [1e-3, 0.0, 0.0]
            g.mass = 0.0
    for el in [*spec.meshes, *spec.hfields, *spec.skins]:
        spec.delete(el)
    for tex in spec.textures:
        if tex.file or any(tex.cubefiles):
            tex.file, tex.cubefiles = "", [""] * 6
            tex.builtin = mujoco.mjtBuiltin.mjBUILTIN_FLAT
            tex.width = tex.height = 2
    spec.compiler.boundmass = max(spec.compiler.boundmass, 1e-9)
    spec.compiler.boundinertia = max(spec.compiler.boundinertia, 1e-12)


def _lines(err: BaseException) -> list[str]:
    return [ln.strip() for ln in str(err).splitlines() if ln.strip()]


def _root_body(m, body: str | int | None) -> int:  # noqa: ANN001
    """The id of the root body ``body`` (name or id; None: the world body)."""
    if body is None:
        return 0
    try:
        return int(m.body(body).id)
    except (KeyError, IndexError):
        names = [m.body(i).name or f"body{i}" for i in range(m.nbody)]
        raise ValueError(f"body {body!r} is not in the model; bodies: {names}") from None


def build_chain_from_mjcf(
    data: str | bytes | object,
    body: str | int | None = None,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
    assets: dict[str, bytes] | None = None,
    *,
    sites: bool = True,
) -> pk.Chain:
    """Build a pk ``Chain`` from MJCF that reproduces MuJoCo's ``mj_kinematics`` exactly.

    Bodies and sites are frames named after them (unnamed ones get ``body<id>``,
    ``site<id>``; the world body is ``world`` unless named); joint values are MuJoCo's ``qpos``
    for hinge and slide joints, in MuJoCo's order (``ref`` and joint ``pos`` are honoured; bodies
    with an off-origin hinge or several joints get virtual frames ``"<body>/<joint>"``, see the
    module docstring). A joint that MuJoCo marks unlimited gets no limits (pk would report
    (0, 0)). Works with mujoco 4.0.1, where pk 0.10.0's own MJCF reader fails on models with
    joints.

    Joint names: a named joint keeps its name. The k-th joint of body ``<body>`` (counting
    from 0 within the body), if unnamed, is ``"<body>_joint<k>"``, or, if the model has a joint
    of that name, the first of ``"<body>_joint<k>_1"``, ``"_2"``, ... that is free, taken in
    MuJoCo's joint order; the fixed joints of body frames are ``"<body>_fixed_joint"``, suffixed
    the same way. So no two joints share a name, whichever body is the root.

    Floating bases: a pk chain has no free joint, so a free joint (``<freejoint/>``) under the
    root is refused by name. Pass ``body=<the floating body>`` instead: the chain is then the
    tree below that body, in its frame (the root frame is the identity), with the remaining
    joints in MuJoCo's order; MuJoCo's world pose of a frame is ``X_base @ chain pose``, with
    ``X_base`` the pose the free joint's seven ``qpos`` give (``data.xpos``/``xmat`` of the
    base). Ball joints are refused by name.

    Missing asset files: model files are often shipped without their meshes. When MuJoCo cannot
    open a mesh, height-field, skin or texture file, the model is compiled again without any of
    them (through ``mujoco.MjSpec``), with a one-line ``UserWarning``: body, joint and site
    frames are unchanged (MuJoCo places no body by its meshes), but the frames' visuals then
    hold small spheres where the mesh geoms were.

    Coupled joints: equality constraints (a joint coupling, a ``connect`` or ``weld`` closing a
    kinematic loop, a tendon equality) are not kinematics: like ``mj_kinematics``, the chain
    treats every joint as independent, and a model with any of them gets a one-line
    ``UserWarning`` naming them. Impose the coupling on ``q`` yourself (for a ``joint``
    equality, ``q2 = polycoef(q1)``). Tendons, actuators and keyframes are ignored.

    Args:
        data: MJCF text (str or bytes, with or without an XML declaration) or a path to a file.
            Needs the ``mujoco`` package.
        body: name or id of the root body; None for MuJoCo's world body. A body with joints
            can be the root only if its joint is free (a floating base, see above).
        dtype: floating dtype of the chain.
        device: device of the chain.
        assets: optional MuJoCo assets dict (file name -> bytes), passed to
            ``MjModel.from_xml_path`` for a path (files not in it, ``<include>`` among them,
            are read relative to the file's directory) or ``MjModel.from_xml_string`` for text.
        sites: False leaves the site frames out (for a model that names a site like a body:
            MuJoCo keeps separate namespaces, a pk chain has one).

    Returns:
        An ordinary ``pytorch_kinematics.Chain``.

    Raises:
        TypeError: ``data`` is not text, bytes or a path, or ``dtype`` is not floating.
        ValueError: a ball or free joint (named), a root body with other joints than a free
            one, MuJoCo's compiler error (one line), or two frames with the same name (a
            generated body, site or virtual frame name is refused, not renamed, when another
            frame has it).
    """
    check_dtype(dtype)
    m = _model(data, assets)
    root_id = _root_body(m, body)
    root = _mjcf_tree(m, root_id, dtype, with_sites=sites)
    _warn_couplings(m)
    return pk.Chain(root, dtype=dtype).to(device=device)


def _warn_couplings(m) -> None:  # noqa: ANN001
    """One-line warning naming the model's equality constraints (see build_chain_from_mjcf)."""
    import mujoco

    if m.neq == 0:
        return
    kind = {int(v): v.name.removeprefix("mjEQ_").lower() for v in mujoco.mjtEq.__members__.values()}

    def what(i: int) -> str:
        if m.equality(i).name:
            return f"{kind.get(int(m.eq_type[i]), '?')} {m.equality(i).name!r}"
        o, eq = mujoco.mjtObj, mujoco.mjtEq
        typ = {int(eq.mjEQ_JOINT): o.mjOBJ_JOINT, int(eq.mjEQ_TENDON): o.mjOBJ_TENDON}.get(
            int(m.eq_type[i]), int(m.eq_objtype[i])
        )
        objs = [
            mujoco.mj_id2name(m, int(typ), int(oid)) or str(int(oid))
            for oid in (m.eq_obj1id[i], m.eq_obj2id[i])
            if int(oid) >= 0
        ]
        return f"{kind.get(int(m.eq_type[i]), '?')} of {' and '.join(map(repr, objs))}"

    shown = [what(i) for i in range(min(int(m.neq), 3))]
    more = f" and {m.neq - 3} more" if m.neq > 3 else ""
    warnings.warn(
        f"MJCF equality constraints ({', '.join(shown)}{more}) couple joints or close loops; "
        "the chain, like mj_kinematics, treats every joint as independent",
        UserWarning,
        stacklevel=3,
    )


def build_serial_chain_from_mjcf(
    data: str | bytes | object,
    end_link_name: str,
    root_link_name: str = "",
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
    assets: dict[str, bytes] | None = None,
    *,
    sites: bool = True,
) -> pk.SerialChain:
    """Build a pk ``SerialChain`` from MJCF (MuJoCo's kinematics, see above).

    Args:
        data: MJCF text, bytes or path.
        end_link_name: name of the end frame (a body or site name).
        root_link_name: name of the root frame; "" for the world body.
        dtype: floating dtype of the chain.
        device: device of the chain.
        assets: optional MuJoCo assets dict.
        sites: False leaves the site frames out.

    Returns:
        An ordinary ``pytorch_kinematics.SerialChain`` that works in any dtype.

    Raises:
        ValueError: if either frame name is not in the model.
    """
    from ._serial import serial_chain

    chain = build_chain_from_mjcf(data, dtype=dtype, assets=assets, sites=sites)
    return serial_chain(chain, end_link_name, root_link_name or None).to(device=device)
