"""Shared pieces of the frame-tree kernel tests: random cases, the kernel's gradient, and the
reference gradient by plain autograd through the out-of-place twin ``TreeKernel.run``."""

from __future__ import annotations

import torch
from torch import Tensor

from torch_hyper.pk import _tree


def close(got: Tensor, ref: Tensor, rtol: float, what: str) -> None:
    """Max error within ``rtol`` times the reference's scale (at least 1); either may require
    grad (compared detached)."""
    got, ref = got.detach(), ref.detach()
    scale = max(1.0, float(ref.abs().max()))
    err = float((got - ref).abs().max())
    assert err <= rtol * scale, f"{what}: error {err:.3e} (scale {scale:.3e})"


def tree_case(
    order: int, batch: int, n_joints: int, n_frames: int, g: torch.Generator
) -> tuple[Tensor, Tensor]:
    """Random joint coefficients ``qc`` (K+1, B, n) that require grad, and cotangent weights
    ``w`` (K+1, F, B, 4, 4) of the frames' hyper transforms (drawn in that order from ``g``)."""
    qc = torch.randn(order + 1, batch, n_joints, generator=g, dtype=torch.float64)
    qc.requires_grad_(True)
    w = torch.randn(order + 1, n_frames, batch, 4, 4, generator=g, dtype=torch.float64)
    return qc, w


def kernel_grad(kern: _tree.TreeKernel, qc: Tensor, frames: list[int], w: Tensor) -> Tensor:
    """Gradient of ``sum_i <T_i, w_i>`` w.r.t. ``qc`` through the kernel (its own backward)."""
    out = _tree.tree_transforms(kern, qc, frames)
    (g,) = torch.autograd.grad(sum((o * w[:, i]).sum() for i, o in enumerate(out)), qc)
    return g


def twin_grad(kern: _tree.TreeKernel, qc: Tensor, frames: list[int], w: Tensor) -> Tensor:
    """The same gradient by plain autograd through the out-of-place twin (top rows only: the
    bottom rows of the transforms are constant)."""
    top = kern.run(qc.permute(0, 2, 1), frames)  # (K+1, F, 3, 4, B)
    (g,) = torch.autograd.grad((top * w[..., :3, :].permute(0, 1, 3, 4, 2)).sum(), qc)
    return g
