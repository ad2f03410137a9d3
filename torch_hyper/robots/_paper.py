"""The 7-joint chain and trajectory of the paper's numerical example (Section VI, Table I).

The paper evaluates the end-effector hyper-state of a "KUKA LBR iiwa 7 R800" along
``q_k(t) = delta_k sin t cos t`` at ``t = 0.7 pi`` but prints no geometry; the chain that
reproduces Table I, and how it differs from the real arm, is :func:`table1_chain` (the one
place that says it).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .._se3 import HyperSE3
from .._tensor import HyperTensor, check_order
from ..chain import ScrewChain
from ..trajectory import Sinusoid

__all__ = [
    "PAPER_DELTA",
    "PAPER_T",
    "TABLE1",
    "iiwa7_paper",
    "paper_hyper_state",
    "paper_trajectory",
    "table1_chain",
]

#: joint amplitudes delta_k [rad] of the trajectory q_k(t) = delta_k sin t cos t (Section VI)
PAPER_DELTA: tuple[float, ...] = (
    math.pi / 6,
    math.pi / 4,
    math.pi,
    math.pi,
    math.pi / 3,
    math.pi / 3,
    -math.pi / 3,
)

#: the time instant of Table I [s]
PAPER_T: float = 0.7 * math.pi

# spatial screw axes at q = 0 (fixed base frame, millimetres): unit direction, point on the axis
_AXES = (
    (0.0, 0.0, 1.0),
    (0.0, 1.0, 0.0),
    (0.0, 0.0, 1.0),
    (0.0, 1.0, 0.0),
    (0.0, 0.0, 1.0),
    (0.0, 1.0, 0.0),
    (0.0, 0.0, 1.0),
)
_POINTS_MM = (
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 380.0),
    (0.0, 0.0, 380.0),
    (0.0, 0.0, 708.0),
    (0.0, 0.0, 708.0),
    (0.0, 0.0, 1031.0),
    (0.0, 0.0, 1031.0),
)

#: Table I as printed in the paper: order j -> (Phi_j [1/s^j] rows, a_j [mm/s^j])
TABLE1: dict[int, tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]] = {
    1: (
        ((0.0, 1.7673, -0.1831), (-1.7673, 0.0, 0.7012), (0.1831, -0.7012, 0.0)),
        (-104.7147, -633.1116, 42.0102),
    ),
    2: (
        ((-3.1569, -10.4905, 3.164), (10.7473, -3.615, -4.6457), (-0.6855, 5.2929, -0.5252)),
        (-1102.341, 4633.761, -12.8407),
    ),
    3: (
        ((57.3573, -22.6716, -37.8453), (15.8928, 66.7533, -1.1788), (-10.8391, -14.8594, 11.5108)),
        (34622.19, -7395.517, -6284.698),
    ),
    4: (
        (
            (-257.5302, 393.9938, 219.1441),
            (-290.9113, -334.8075, 153.9624),
            (118.8654, 57.0856, -120.0204),
        ),
        (-236158.9, -85392.0, 85789.63),
    ),
}


def table1_chain() -> ScrewChain:
    """The 7R chain that reproduces the paper's Table I, in millimetres.

    This geometry reproduces every entry of Table I to the printed digits, but it is **not** the
    KUKA LBR iiwa 7 R800 datasheet geometry (340, 400, 400, 126 mm; axes 2/4/6 at 340, 740 and
    1140 mm) that the paper names. Its axis heights (380, 708 and 1031 mm for axes 2/3, 4/5,
    6/7) coincide with a Schunk LWA 4D arm (segments 240, 328, 323 mm) on a 140 mm pedestal.
    The paper prints no geometry; these axes were found by fitting Table I and then checked.
    For the datasheet iiwa 7 R800 use :func:`torch_hyper.robots.iiwa7`.

    Axes (spatial, at q = 0): z through the origin; then alternately y and z through
    (0, 0, 380), (0, 0, 380), (0, 0, 708), (0, 0, 708), (0, 0, 1031), (0, 0, 1031) mm.

    Returns:
        :class:`~torch_hyper.ScrewChain` with 7 revolute joints, lengths in mm (so ``a_j`` is in
        mm/s^j).
    """
    return ScrewChain(torch.tensor(_AXES), torch.tensor(_POINTS_MM))


#: the old name of :func:`table1_chain` (kept; the geometry is not an iiwa's)
iiwa7_paper = table1_chain


def paper_trajectory(
    t: Tensor | float, order: int = 4, dtype: torch.dtype = torch.float64
) -> HyperTensor:
    """Hyper joint values of ``q_k(t) = delta_k sin t cos t`` (Section VI), eq. (51).

    The motion is :class:`torch_hyper.trajectory.Sinusoid` with amplitudes :data:`PAPER_DELTA`
    (``q_k = (delta_k / 2) sin 2t``, whose j-th derivative is
    ``(delta_k / 2) 2^j sin(2t + j pi / 2)``), evaluated in float64 and then cast.

    Args:
        t: (*T) time samples [s] (a number for one sample).
        order: truncation order K >= 1.
        dtype: floating dtype of the result.

    Returns:
        HyperTensor (*T, 7) of order K.
    """
    check_order(order)
    if not dtype.is_floating_point:
        raise TypeError(f"dtype must be floating point, got {dtype}")
    tt = torch.as_tensor(t, dtype=torch.float64)
    q = Sinusoid(torch.tensor(PAPER_DELTA, dtype=torch.float64)).sample(tt, order)
    return HyperTensor.from_coeffs(q.coeffs.to(dtype))


def paper_hyper_state(
    t: Tensor | float = PAPER_T, order: int = 4, dtype: torch.dtype = torch.float64
) -> HyperSE3:
    """End-effector hyper-state of the paper's example (Table I at the default ``t``).

    Args:
        t: (*T) time samples [s]; default ``0.7 pi``.
        order: truncation order K >= 1.
        dtype: computation dtype (float32 or float64).

    Returns:
        :class:`~torch_hyper.HyperSE3` of batch shape ``T`` on :func:`table1_chain`;
        ``phi(j)`` in 1/s^j, ``a(j)`` in mm/s^j.
    """
    return table1_chain().hyper_state(paper_trajectory(t, order, dtype))
