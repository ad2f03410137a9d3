"""pytorch-kinematics chains whose geometry is exact in the requested dtype.

pytorch-kinematics (pk) 0.10 builds every frame offset in float32, whatever dtype the chain is
later moved to: its URDF reader turns ``rpy`` into a float32 tensor before computing the rotation,
its MJCF reader wraps MuJoCo's float64 ``pos``/``quat`` in float32 ``Transform3d`` objects, and
joint axes are normalised in float32. A float64 pk chain therefore carries a relative geometry
error of about 1e-7, and no derivative computed from it can be more exact than that.

The builders here keep pk's frame tree, names, joint order, limits and conventions, but compute
every joint offset, link offset and joint axis in float64 from the parsed numbers and round it
once to the requested dtype, then build an ordinary :class:`pytorch_kinematics.Chain` (or
``SerialChain``) from that tree. URDF: pk parses and builds the tree, and its offsets and axes are
replaced. MJCF: the tree is built here from MuJoCo's compiled model with pk's conventions,
because pk 0.10.0's MJCF reader fails with mujoco 4.0.1 (see :func:`_mjcf_tree`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import pytorch_kinematics as pk
import torch
from pytorch_kinematics import frame as pk_frame
from pytorch_kinematics.transforms import Transform3d
from pytorch_kinematics.urdf_parser_py.urdf import URDF

__all__ = [
    "build_chain_from_mjcf",
    "build_chain_from_urdf",
    "build_serial_chain_from_mjcf",
    "build_serial_chain_from_urdf",
]


def _check_dtype(dtype: torch.dtype) -> None:
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise TypeError(f"dtype must be a floating-point torch.dtype, got {dtype!r}")


def _matrix_to_transform(rows: Sequence[Sequence[float]], dtype: torch.dtype) -> Transform3d:
    """A (1, 4, 4) Transform3d from a 4x4 nested list of Python (float64) numbers."""
    return Transform3d(matrix=torch.tensor([rows], dtype=dtype))


def _rpy_xyz_matrix(rpy: Sequence[float], xyz: Sequence[float]) -> list[list[float]]:
    """Homogeneous matrix of a URDF origin, in float64.

    URDF's ``rpy`` are fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll), the same
    rotation pk builds through a float32 quaternion (``quaternion_from_euler(rpy, "sxyz")``).
    """
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, float(xyz[0])],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, float(xyz[1])],
        [-sp, cp * sr, cp * cr, float(xyz[2])],
        [0.0, 0.0, 0.0, 1.0],
    ]


def _quat_pos_matrix(quat: Sequence[float], pos: Sequence[float]) -> list[list[float]]:
    """Homogeneous matrix of a (w, x, y, z) quaternion and a position, in float64.

    Divides by |q|^2 so that a quaternion that is unit only to rounding still gives a rotation
    that is orthonormal to rounding.
    """
    w, x, y, z = (float(v) for v in quat)
    n = w * w + x * x + y * y + z * z
    if n == 0.0:
        raise ValueError("zero quaternion in the model")
    s = 2.0 / n
    return [
        [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y), float(pos[0])],
        [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x), float(pos[1])],
        [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y), float(pos[2])],
        [0.0, 0.0, 0.0, 1.0],
    ]


def _unit_axis(axis: Sequence[float] | None, dtype: torch.dtype) -> torch.Tensor:
    """Joint axis normalised in float64, then rounded once to dtype (pk normalises in float32)."""
    # pk's Joint treats a missing axis as +z; keep its convention.
    a = [0.0, 0.0, 1.0] if axis is None else [float(v) for v in axis]
    n = math.sqrt(sum(v * v for v in a))
    if n == 0.0:
        raise ValueError("zero-length joint axis in the model")
    return torch.tensor([v / n for v in a], dtype=dtype)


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
    return _matrix_to_transform(_rpy_xyz_matrix(rpy, xyz), dtype)


def _exact_urdf_tree(data: str, dtype: torch.dtype) -> pk_frame.Frame:
    """pk's frame tree for ``data`` with all offsets and axes recomputed exactly."""
    root = pk.build_chain_from_urdf(data)._root
    robot = URDF.from_xml_string(data)
    joint_by_child = {j.child: j for j in robot.joints}
    links = robot.link_map

    def patch(fr: pk_frame.Frame, is_root: bool) -> None:
        link = links[fr.link.name]
        fr.link.offset = _origin_transform(getattr(link, "origin", None), dtype)
        _cast_visuals(fr.link, dtype)
        if is_root:
            fr.joint.axis = fr.joint.axis.to(dtype)
        else:
            j = joint_by_child[fr.name]
            fr.joint.offset = _origin_transform(j.origin, dtype)
            fr.joint.axis = _unit_axis(j.axis, dtype)
        for child in fr.children:
            patch(child, False)

    patch(root, True)
    return root


def build_chain_from_urdf(
    data: str, dtype: torch.dtype = torch.float64, device: str | torch.device = "cpu"
) -> pk.Chain:
    """Build a pk ``Chain`` from URDF text with geometry exact in ``dtype``.

    Same tree, frame names, joint order and limits as ``pytorch_kinematics.build_chain_from_urdf``;
    only the numbers differ: pk's float32 offsets (about 1e-7 relative error) are replaced by
    offsets computed in float64 from the parsed ``xyz``/``rpy`` and rounded once to ``dtype``.

    Args:
        data: URDF XML text (not a path).
        dtype: floating dtype of the chain.
        device: device of the chain.

    Returns:
        An ordinary ``pytorch_kinematics.Chain`` with ``chain.dtype == dtype``.

    Raises:
        TypeError: if ``data`` is not a string or ``dtype`` is not a floating dtype.
    """
    if not isinstance(data, str):
        raise TypeError(f"data must be URDF text (str), got {type(data).__name__}")
    _check_dtype(dtype)
    root = _exact_urdf_tree(data, dtype)
    return pk.Chain(root, dtype=dtype).to(device=device)


def build_serial_chain_from_urdf(
    data: str,
    end_link_name: str,
    root_link_name: str = "",
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
) -> pk.SerialChain:
    """Build a pk ``SerialChain`` from URDF text with geometry exact in ``dtype``.

    Args:
        data: URDF XML text.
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
    _check_frame_names(chain, end_link_name, root_link_name)
    # SerialChain rebuilds a Chain from our frames; it must be told the dtype, since pk defaults
    # to float32 and would then multiply float32 identities with our float64 offsets.
    return pk.SerialChain(chain, end_link_name, root_link_name, dtype=dtype).to(device=device)


def _check_frame_names(chain: pk.Chain, end: str, root: str) -> None:
    names = chain.get_frame_names(exclude_fixed=False)
    for what, name in (("end", end), ("root", root)):
        if name and name not in names:
            raise ValueError(f"{what} frame {name!r} is not in the model; frames: {names}")


# --------------------------------------------------------------------------------------------
# MJCF
# --------------------------------------------------------------------------------------------


def _translation(pos: Sequence[float]) -> list[list[float]]:
    return [
        [1.0, 0.0, 0.0, float(pos[0])],
        [0.0, 1.0, 0.0, float(pos[1])],
        [0.0, 0.0, 1.0, float(pos[2])],
        [0.0, 0.0, 0.0, 1.0],
    ]


def _mjcf_tree(m, root_body, dtype: torch.dtype) -> pk_frame.Frame:
    """pk's frame tree of a compiled MuJoCo model, offsets from MuJoCo's float64 numbers.

    Built here rather than by patching ``pytorch_kinematics.build_chain_from_mjcf``, which in pk
    0.10.0 fails with mujoco 4.0.1 on any model with a joint (its joint-type table is keyed by
    ``mjtJoint`` enums, which no longer compare equal to the ``numpy.int32`` that MuJoCo returns).
    The tree follows pk's conventions exactly: every body is a frame named after the body, below
    each body come its child bodies in body-id order and then its sites (fixed frames) in site-id
    order; a body's link offset is its ``pos``/``quat``, its joint offset a translation by the
    joint's ``pos``, hinge joints are revolute and slide joints prismatic, bodies without a joint
    get a fixed joint named ``<body>_fixed_joint``.
    """
    import mujoco  # optional dependency, as in pk itself

    jtypes = {
        int(mujoco.mjtJoint.mjJNT_HINGE): "revolute",
        int(mujoco.mjtJoint.mjJNT_SLIDE): "prismatic",
    }

    def fixed_joint(name: str | None = None) -> pk_frame.Joint:
        return pk_frame.Joint(name, dtype=dtype)

    def visuals(b) -> list[pk_frame.Visual]:
        out = []
        for gid in range(m.ngeom):
            g = m.geom(gid)
            if int(g.bodyid[0]) == b.id:
                off = _matrix_to_transform(_quat_pos_matrix(g.quat, g.pos), dtype)
                out.append(pk_frame.Visual(offset=off, geom_type=g.type, geom_param=g.size))
        return out

    def recurse(parent: pk_frame.Frame, pb) -> None:
        parent.link.visuals = visuals(pb)
        for bid in range(m.nbody):
            b = m.body(bid)
            if int(b.parentid[0]) != pb.id or bid == pb.id:
                continue
            njnt = int(b.jntnum[0])
            if njnt > 1:
                raise ValueError(f"body {b.name!r} has {njnt} joints; pk chains allow one per body")
            if njnt == 1:
                jnt = m.joint(int(b.jntadr[0]))
                jtype = jtypes.get(int(jnt.type[0]))
                if jtype is None:
                    raise ValueError(
                        f"joint {jnt.name!r} of body {b.name!r} is not a hinge or slide joint; "
                        "pk chains support only revolute, prismatic and fixed joints"
                    )
                # Unlimited MuJoCo joints report range (0, 0); pk would turn that into limits
                # (0, 0), which clamp() would then apply. Report no limits instead.
                limited = bool(m.jnt_limited[jnt.id])
                lims = (float(jnt.range[0]), float(jnt.range[1])) if limited else None
                joint = pk_frame.Joint(
                    jnt.name,
                    offset=_matrix_to_transform(_translation(jnt.pos), dtype),
                    joint_type=jtype,
                    limits=lims,
                    dtype=dtype,
                )
                joint.axis = _unit_axis(jnt.axis, dtype)
            else:
                joint = fixed_joint(b.name + "_fixed_joint")
            link = pk_frame.Link(
                b.name, offset=_matrix_to_transform(_quat_pos_matrix(b.quat, b.pos), dtype)
            )
            child = pk_frame.Frame(name=b.name, link=link, joint=joint)
            parent.children = parent.children + [child]
            recurse(child, b)
        for sid in range(m.nsite):
            site = m.site(sid)
            if int(site.bodyid[0]) != pb.id:
                continue
            link = pk_frame.Link(
                site.name, offset=_matrix_to_transform(_quat_pos_matrix(site.quat, site.pos), dtype)
            )
            parent.children = parent.children + [
                pk_frame.Frame(name=site.name, link=link, joint=fixed_joint())
            ]

    root = pk_frame.Frame(
        root_body.name,
        link=pk_frame.Link(
            root_body.name,
            offset=_matrix_to_transform(_quat_pos_matrix(root_body.quat, root_body.pos), dtype),
        ),
        joint=fixed_joint(),
    )
    recurse(root, root_body)
    return root


def build_chain_from_mjcf(
    data: str,
    body: str | int | None = None,
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
    assets: dict[str, bytes] | None = None,
) -> pk.Chain:
    """Build a pk ``Chain`` from MJCF text with geometry exact in ``dtype``.

    Same tree and conventions as ``pytorch_kinematics.build_chain_from_mjcf`` (bodies and sites
    are frames; hinge joints are revolute, slide joints prismatic); the offsets are MuJoCo's
    compiled float64 ``pos``/``quat`` (MuJoCo itself converts euler/axisangle/xyaxes to
    quaternions in float64) rounded once to ``dtype`` instead of pk's float32 copies. Unlike
    pk, a joint that MuJoCo marks unlimited gets no limits (pk reports (0, 0)). Works with
    mujoco 4.0.1, where pk 0.10.0's own MJCF reader fails on models with joints.

    Note that pk, and hence this chain, places a body's frame at its joint's ``pos`` (pk
    translates by the joint position and rotates there, without translating back as MuJoCo
    does); with joint ``pos`` zero the frames coincide with MuJoCo's body frames.

    Args:
        data: MJCF XML text (not a path). Needs the ``mujoco`` package.
        body: name or id of the root body; None for MuJoCo's world body.
        dtype: floating dtype of the chain.
        device: device of the chain.
        assets: optional MuJoCo assets dict, passed to ``MjModel.from_xml_string``.

    Returns:
        An ordinary ``pytorch_kinematics.Chain``.

    Raises:
        TypeError: if ``data`` is not a string or ``dtype`` is not a floating dtype.
        ValueError: if a body has several joints or a joint that is not a hinge or a slide.
    """
    if not isinstance(data, str):
        raise TypeError(f"data must be MJCF text (str), got {type(data).__name__}")
    _check_dtype(dtype)
    import mujoco

    m = mujoco.MjModel.from_xml_string(data, assets=assets)
    root = _mjcf_tree(m, m.body(0) if body is None else m.body(body), dtype)
    return pk.Chain(root, dtype=dtype).to(device=device)


def build_serial_chain_from_mjcf(
    data: str,
    end_link_name: str,
    root_link_name: str = "",
    dtype: torch.dtype = torch.float64,
    device: str | torch.device = "cpu",
    assets: dict[str, bytes] | None = None,
) -> pk.SerialChain:
    """Build a pk ``SerialChain`` from MJCF text with geometry exact in ``dtype``.

    Args:
        data: MJCF XML text.
        end_link_name: name of the end frame (a body or site name).
        root_link_name: name of the root frame; "" for the world body.
        dtype: floating dtype of the chain.
        device: device of the chain.
        assets: optional MuJoCo assets dict.

    Returns:
        An ordinary ``pytorch_kinematics.SerialChain``.

    Raises:
        ValueError: if either frame name is not in the model.
    """
    chain = build_chain_from_mjcf(data, dtype=dtype, assets=assets)
    _check_frame_names(chain, end_link_name, root_link_name)
    return pk.SerialChain(chain, end_link_name, root_link_name, dtype=dtype).to(device=device)
