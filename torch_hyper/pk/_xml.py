"""Shared pieces of the exact loaders: float64 geometry, dtype checks, and the XML reading of
:mod:`torch_hyper._xml` (shared with the dynamics URDF parser), re-exported for the loaders."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from pytorch_kinematics.transforms import Transform3d

from .._xml import element_tree as element_tree
from .._xml import read_xml as read_xml

__all__ = [
    "check_dtype",
    "element_tree",
    "matrix_to_transform",
    "quat_pos_matrix",
    "read_xml",
    "rpy_xyz_matrix",
    "unit_axis",
]


def check_dtype(dtype: torch.dtype) -> None:
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise TypeError(f"dtype must be a floating-point torch.dtype, got {dtype!r}")


def matrix_to_transform(rows: Sequence[Sequence[float]], dtype: torch.dtype) -> Transform3d:
    """A (1, 4, 4) Transform3d from a 4x4 nested list of Python (float64) numbers."""
    return Transform3d(matrix=torch.tensor([rows], dtype=dtype))


def rpy_xyz_matrix(rpy: Sequence[float], xyz: Sequence[float]) -> list[list[float]]:
    """Homogeneous matrix of a URDF/SDF pose in float64: R = Rz(yaw) Ry(pitch) Rx(roll).

    ``rpy`` are fixed-axis roll, pitch, yaw (URDF; SDFormat's ``euler_rpy`` is the same).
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


def quat_pos_matrix(quat: Sequence[float], pos: Sequence[float]) -> list[list[float]]:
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


def unit_axis(
    axis: Sequence[float] | None, dtype: torch.dtype, what: str = "joint"
) -> torch.Tensor:
    """Joint axis normalised in float64, then rounded once to dtype (pk normalises in float32).

    Args:
        axis: the axis; None for pk's default +z.
        dtype: dtype of the result.
        what: the element, for the error message (e.g. ``"joint 'j1'"``).

    Raises:
        ValueError: a zero or non-finite axis on a moving joint.
    """
    a = [0.0, 0.0, 1.0] if axis is None else [float(v) for v in axis]
    n = math.sqrt(sum(v * v for v in a))
    if n == 0.0 or not math.isfinite(n):
        raise ValueError(f"{what} is a moving joint with a zero-length axis {a}")
    return torch.tensor([v / n for v in a], dtype=dtype)
