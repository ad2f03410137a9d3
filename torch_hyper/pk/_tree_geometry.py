"""Geometry helpers of the frame-tree kernel (:mod:`torch_hyper.pk._tree`): skew matrices,
the rotation check of a joint's offset, the depth-first frame order and products of affine
top rows in the batch-last layout."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

__all__ = ["_ROT_ULPS", "_check_rotation", "_compose", "_depth_first", "_rot_mul", "_skew3"]


def _skew3(a: Tensor) -> Tensor:
    """(n, 3) -> (n, 3, 3) cross-product matrices."""
    z = torch.zeros_like(a[:, 0])
    return torch.stack(
        [
            torch.stack([z, -a[:, 2], a[:, 1]], 1),
            torch.stack([a[:, 2], z, -a[:, 0]], 1),
            torch.stack([-a[:, 1], a[:, 0], z], 1),
        ],
        1,
    )


#: largest |R^T R - I| (in ulps of the chain's dtype) of the rotation in front of a moving joint
#: that the kernel takes: the exact loaders give 2 ulp or less; pk's float32 readers, moved to
#: float64, give about 1e9 (1e-8 to 1e-7)
_ROT_ULPS = 64.0


def _check_rotation(c: Tensor, frame: str, dtype: torch.dtype) -> None:
    """Refuse a moving frame whose offset in front of its joint is not a rotation to ``dtype``
    rounding (``c``: float64 (4, 4)).

    Theorem 2 carries the joint's screw through the parent pose as ``R K R^T = [R a]``, which
    holds for a rotation ``R`` only; pk's FK multiplies the matrices as they are stored. With
    pk's float32 offsets moved to float64 (``|R^T R - I|`` about 1e-8) the two differ by about
    1e-7 in every derivative (the poses themselves agree): such chains take the lift route.
    """
    rot = c[:3, :3]
    err = float((rot.T @ rot - torch.eye(3, dtype=rot.dtype)).abs().max())
    if err > _ROT_ULPS * torch.finfo(dtype).eps:
        raise ValueError(
            f"the offset in front of the joint of frame {frame!r} is not a rotation to {dtype} "
            f"rounding (|R^T R - I| = {err:.1e}; pk's float32 readers give that, the exact "
            f"loaders torch_hyper.pk.build_chain_from_* do not)"
        )


def _depth_first(level: dict[int, int], up: Sequence[int]) -> list[int]:
    """The moving frames of ``level`` in depth-first pre-order, children in frame order
    (``up[f]``: the moving frame whose product frame f continues, -1 for the root)."""
    kids: dict[int, list[int]] = {}
    for f in sorted(level):
        kids.setdefault(up[f], []).append(f)
    out: list[int] = []
    stack = list(reversed(kids.get(-1, [])))
    while stack:
        f = stack.pop()
        out.append(f)
        stack.extend(reversed(kids.get(f, [])))
    return out


def _compose(t: Tensor, x: Tensor) -> Tensor:
    """Affine composition of top rows, (..., 3, 4, b) each: ``[R t][R' t'] = [R R' | R t' + t]``."""
    out = _rot_mul(t, x)
    return torch.cat([out[..., :3, :], out[..., 3:, :] + t[..., 3:, :]], -2)


def _rot_mul(h: Tensor, x: Tensor) -> Tensor:
    """``h[:, :3] @ x`` over batch-last (..., 3, 4, b) blocks (the 3x3 part of h times x)."""
    out = h[..., :, 0, None, :] * x[..., None, 0, :, :]
    out = out + h[..., :, 1, None, :] * x[..., None, 1, :, :]
    return out + h[..., :, 2, None, :] * x[..., None, 2, :, :]
