"""The KUKA LBR iiwa 7 R800 from its datasheet: URDF, pk chain, ScrewChain and joint limits."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytorch_kinematics as pk
import torch
from torch import Tensor

from ..chain import ScrewChain
from ._registry import ROBOTS

__all__ = ["IIWA7_URDF_PATH", "Iiwa7", "iiwa7"]

_ENTRY = ROBOTS["iiwa7"]
IIWA7_URDF_PATH = _ENTRY.urdf


@dataclass(frozen=True)
class Iiwa7:
    """The iiwa 7 R800 model returned by :func:`iiwa7`.

    Attributes:
        urdf_path: path of the shipped URDF.
        urdf: the URDF text.
        chain: ``pytorch_kinematics.SerialChain`` from ``iiwa_link_0`` (base) to
            ``iiwa_link_ee`` (flange), geometry exact in its dtype (metres, radians).
        screw_chain: :class:`torch_hyper.ScrewChain` of the same chain (metres), home pose the
            flange at the zero configuration; ``screw_chain.hyper_state(q)`` is the flange's
            hyper-state for the same ``q`` as ``chain.forward_kinematics(q)``.
        joint_names: ``iiwa_joint_1`` .. ``iiwa_joint_7``, the order of q.
        position_lower: (7,) lower joint limits [rad] (datasheet).
        position_upper: (7,) upper joint limits [rad] (datasheet).
        velocity_limit: (7,) maximum joint speeds [rad/s] (datasheet; symmetric).
        torque_limit: (7,) maximum joint torques [N m] (datasheet; symmetric).
    """

    urdf_path: Path
    urdf: str
    chain: pk.SerialChain
    screw_chain: ScrewChain
    joint_names: tuple[str, ...]
    position_lower: Tensor
    position_upper: Tensor
    velocity_limit: Tensor
    torque_limit: Tensor


def iiwa7(dtype: torch.dtype = torch.float64) -> Iiwa7:
    """KUKA LBR iiwa 7 R800 (the 7 kg, 800 mm reach arm) built from its datasheet.

    Geometry: axis 2 at 340 mm above the base, axis 4 at 740 mm (A2-A4 400 mm), axis 6 at
    1140 mm (A4-A6 400 mm), flange at 1266 mm (A6-flange 126 mm); axes at the zero
    configuration A1 +z, A2 +y, A3 +z, A4 -y, A5 +z, A6 +y, A7 +z (base frame). Joint limits
    +-170/120/170/120/170/120/175 deg, speeds 98/98/100/130/140/180/180 deg/s.

    This is NOT the iiwa 14 R820, whose lengths are 360/420/400/126 mm; nor the geometry that
    reproduces the paper's Table I (:func:`torch_hyper.robots.table1_chain`). The URDF
    (``assets/iiwa7.urdf``) is a kinematic model written for torch_hyper from the datasheet;
    it carries no meshes or inertias.

    Args:
        dtype: floating dtype of the chain and of the limit tensors.

    Returns:
        :class:`Iiwa7` with the URDF, the pk chain (loaded through
        :func:`torch_hyper.pk.build_serial_chain_from_urdf`, exact in ``dtype``), its
        ScrewChain and the datasheet limits.

    Raises:
        TypeError: ``dtype`` is not a floating dtype.
    """
    chain, screw = _ENTRY.load(dtype)
    upper = torch.tensor(_ENTRY.limits.position, dtype=dtype)
    return Iiwa7(
        urdf_path=_ENTRY.urdf,
        urdf=_ENTRY.urdf.read_text(),
        chain=chain,
        screw_chain=screw,
        joint_names=tuple(chain.get_joint_parameter_names()),
        position_lower=-upper,
        position_upper=upper,
        velocity_limit=torch.tensor(_ENTRY.limits.velocity, dtype=dtype),
        torque_limit=torch.tensor(_ENTRY.limits.torque, dtype=dtype),
    )
