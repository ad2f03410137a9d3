"""pytorch-kinematics chains whose geometry is exact in the requested dtype.

pytorch-kinematics (pk) 0.10 builds every frame offset in float32, whatever dtype the chain is
later moved to: its URDF reader turns ``rpy`` into a float32 tensor before computing the rotation,
its MJCF reader wraps MuJoCo's float64 ``pos``/``quat`` in float32 ``Transform3d`` objects, and
joint axes are normalised in float32. A float64 pk chain therefore carries a relative geometry
error of about 1e-7, and no derivative computed from it can be more exact than that.

The URDF builders here keep pk's frame tree, names, joint order, limits and conventions, but
compute every joint offset, link offset and joint axis in float64 from the parsed numbers and
round it once to the requested dtype, then build an ordinary :class:`pytorch_kinematics.Chain`
(or ``SerialChain``) from that tree. They take what pk takes: text (str or bytes, with or
without an ``<?xml ...?>`` declaration) or a path; fixed joints ignore their axis; a link with
two parent joints is refused by name. MJCF (:mod:`._mjcf`, MuJoCo's own kinematics) and SDF
(:mod:`._sdf`, the SDFormat specification) build their trees themselves.
"""

from __future__ import annotations

import pytorch_kinematics as pk
import torch
from pytorch_kinematics import frame as pk_frame
from pytorch_kinematics.transforms import Transform3d
from pytorch_kinematics.urdf_parser_py.urdf import URDF

from ._mjcf import build_chain_from_mjcf as build_chain_from_mjcf
from ._mjcf import build_serial_chain_from_mjcf as build_serial_chain_from_mjcf
from ._serial import serial_chain
from ._xml import check_dtype, matrix_to_transform, read_xml, rpy_xyz_matrix, unit_axis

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


def _exact_urdf_tree(data: str, dtype: torch.dtype) -> pk_frame.Frame:
    """pk's frame tree for ``data`` with all offsets and axes recomputed exactly."""
    robot = URDF.from_xml_string(data)
    joint_by_child: dict[str, object] = {}
    for j in robot.joints:
        if j.child in joint_by_child:
            other = joint_by_child[j.child].name  # type: ignore[attr-defined]
            raise ValueError(
                f"link {j.child!r} is the child of two joints ({other!r} and {j.name!r}); a "
                "URDF must be a tree"
            )
        joint_by_child[j.child] = j
    links = robot.link_map
    for j in robot.joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise ValueError(f"joint {j.name!r} names link {end!r}, which is not defined")
    root = pk.build_chain_from_urdf(data)._root

    def patch(fr: pk_frame.Frame, is_root: bool) -> None:
        link = links[fr.link.name]
        fr.link.offset = _origin_transform(getattr(link, "origin", None), dtype)
        _cast_visuals(fr.link, dtype)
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
                fr.joint.axis = unit_axis(j.axis, dtype, what=f"joint {name!r}")  # type: ignore[attr-defined]
        for child in fr.children:
            patch(child, False)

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

    Fixed joints ignore their axis (``<axis xyz="0 0 0"/>`` on a fixed joint is fine).

    Args:
        data: URDF text (str or bytes, with or without an ``<?xml ...?>`` declaration) or a
            path to a file (str or ``os.PathLike``).
        dtype: floating dtype of the chain.
        device: device of the chain.

    Returns:
        An ordinary ``pytorch_kinematics.Chain`` with ``chain.dtype == dtype``.

    Raises:
        TypeError: ``data`` is not text, bytes or a path, or ``dtype`` is not floating.
        ValueError: a link with two parent joints, a joint naming an undefined link, or a
            moving joint with a zero axis (each named).
    """
    check_dtype(dtype)
    text, _ = read_xml(data, "URDF")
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
