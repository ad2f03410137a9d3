"""Truncated Cauchy product of a pair dot with a hand-written backward (the RNEA's only kernel).

The RNEA (``_rnea.py``) multiplies series only through one bilinear map: the dot product over a
length-2 "pair" axis (axis 1 of both stacks), ``c_j = sum_{p+q=j} (a_p[0] b_q[0] + a_p[1]
b_q[1])`` (eq. (14) for the bilinear map). Under plain autograd every coefficient slice
``a[p]`` of the forward loop becomes a ``SelectBackward`` node that writes a full-size zero
tensor, which made the backward about 5x the forward at B = 1e4. Its adjoint is the truncated
correlation::

    grad_a_p = sum_{q=0}^{K-p} g_{p+q} b_q,    grad_b_q = sum_{p=0}^{K-q} g_{p+q} a_p

(broadcast over the pair axis, then summed to the operand's shape), computed here with the
same loop of elementwise products. The forward is :func:`torch_hyper._series.bilinear` itself,
so values are unchanged. The backward is made of differentiable torch ops (double backward
works) and ``generate_vmap_rule`` lets ``torch.func`` transforms run through it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from .. import _series as S

__all__ = ["pair_dot", "cauchy_pair_dot"]


def pair_dot(dim: int) -> Callable[[Tensor, Tensor], Tensor]:
    """Bilinear ``x_0 y_0 + x_1 y_1`` over a length-2 axis ``dim`` (negative: counted from the
    end, so that it holds with and without the pair axis that ``S.bilinear`` may prepend)."""

    def f(x: Tensor, y: Tensor) -> Tensor:
        return torch.addcmul(
            x.select(dim, 0) * y.select(dim, 0), x.select(dim, 1), y.select(dim, 1)
        )

    return f


def _correlate(g: Tensor, other: Tensor, shape: torch.Size) -> Tensor:
    """``out_p = sum_{q <= K-p} g_{p+q} other_q`` summed to ``shape`` (one operand's shape).

    g: (K+1, *out); other: (K+1, 2, *so); returns (K+1, 2, *s) with ``shape = (K+1, 2, *s)``.
    """
    order = g.shape[0] - 1
    # contiguous operands: products inherit their layout, and a broadcast reduction over a
    # permuted layout (the pair axis moved in front by ``movedim``) is ~40x slower
    gu = g.contiguous().unsqueeze(1)
    other = other.contiguous()
    rows = []
    for p in range(order + 1):
        acc = gu[p] * other[0]
        for q in range(1, order - p + 1):
            acc = torch.addcmul(acc, gu[p + q], other[q])
        rows.append(acc.sum_to_size(shape[1:]))
    return torch.stack(rows, 0)


class _CauchyPairDot(torch.autograd.Function):
    generate_vmap_rule = True

    @staticmethod
    def forward(a: Tensor, b: Tensor, dim: int) -> Tensor:  # type: ignore[override]
        return S.bilinear(pair_dot(dim), a, b)

    @staticmethod
    def setup_context(ctx: Any, inputs: tuple[Any, ...], output: Any) -> None:
        a, b, _ = inputs
        ctx.save_for_backward(a, b)

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, Tensor | None, None]:  # type: ignore[override]
        a, b = ctx.saved_tensors
        ga = _correlate(g, b, a.shape) if ctx.needs_input_grad[0] else None
        gb = _correlate(g, a, b.shape) if ctx.needs_input_grad[1] else None
        return ga, gb, None


def cauchy_pair_dot(a: Tensor, b: Tensor) -> Tensor:
    """Cauchy product of the pair dot: a, b (K+1, 2, ...) broadcasting stacks, same ndim.

    Returns:
        (K+1, ...) with ``c_j = sum_{p+q=j} sum_k a_p[k] b_q[k]`` (``k`` the pair axis).
    """
    if a.ndim != b.ndim or a.shape[1] != 2 or b.shape[1] != 2:
        raise ValueError(
            f"cauchy_pair_dot: expected (K+1, 2, ...) stacks, got {a.shape}, {b.shape}"
        )
    dim = 1 - a.ndim
    if not (torch.is_grad_enabled() and (a.requires_grad or b.requires_grad)):
        return S.bilinear(pair_dot(dim), a, b)  # nothing to differentiate: skip the node
    return _CauchyPairDot.apply(a, b, dim)
