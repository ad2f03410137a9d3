"""Truncated Cauchy product of a pair dot with a hand-written backward (the RNEA's only kernel).

The RNEA (``_rnea.py``) multiplies series only through one bilinear map: the dot product over a
length-2 "pair" axis (axis 1 of both stacks), ``c_j = sum_{p+q=j} (a_p[0] b_q[0] + a_p[1]
b_q[1])`` (eq. (14) for the bilinear map). Under plain autograd every coefficient slice
``a[p]`` of the forward loop becomes a ``SelectBackward`` node that writes a full-size zero
tensor, which made the backward about 5x the forward at B = 1e4. Its adjoint is the truncated
correlation::

    grad_a_p = sum_{q=0}^{K-p} g_{p+q} b_q,    grad_b_q = sum_{p=0}^{K-q} g_{p+q} a_p

(broadcast over the pair axis, then summed to the operand's shape), computed here with the
same loop of elementwise products (accumulated in place unless a double backward records it).
The forward is :func:`torch_hyper._series.bilinear` itself,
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


def _reduce_runs(x: Tensor, shape: torch.Size) -> list[list[int]]:
    """The runs of adjacent axes that ``x.sum_to_size(shape)`` reduces, innermost first."""
    red = [d for d in range(x.ndim) if shape[d] == 1 and x.shape[d] != 1]
    runs: list[list[int]] = []
    for d in red:
        if runs and runs[-1][-1] == d - 1:
            runs[-1].append(d)
        else:
            runs.append([d])
    return runs[::-1]


def _sum_to(x: Tensor, shape: torch.Size, out: Tensor | None = None) -> Tensor:
    """``x.sum_to_size(shape)`` for a same-ndim ``shape``, one run of adjacent reduced axes at a
    time (innermost first): torch's single reduction over non-adjacent axes is ~10x slower. The
    last reduction writes into ``out`` when given (which must then be reduced into)."""
    runs = _reduce_runs(x, shape)
    for k, run in enumerate(runs):
        if out is not None and k == len(runs) - 1:
            return torch.sum(x, run, keepdim=True, out=out)
        x = x.sum(run, keepdim=True)
    return x


def _wrapped(x: Tensor) -> bool:
    """Whether ``x`` is a torch.func (functorch) wrapper: no in-place writes into plain buffers."""
    check = getattr(torch._C._functorch, "is_functorch_wrapped_tensor", None)
    return True if check is None else bool(check(x))


def _correlate(g: Tensor, other: Tensor, shape: torch.Size, dim: int) -> Tensor:
    """``out_p = sum_{q <= K-p} g_{p+q} other_q`` summed to ``shape`` (one operand's shape).

    g: (K+1, *out); other: (K+1, ...) with the pair on axis ``dim`` (negative); returns
    ``shape``. Under ``create_graph`` (grad mode on in the backward) it is made of
    differentiable out-of-place ops; otherwise it accumulates in place into one preallocated
    output (no temporaries per product, no stack).
    """
    order = g.shape[0] - 1
    # contiguous operands: products inherit their layout, and a broadcast reduction over a
    # permuted layout (the pair axis moved in front by ``movedim``) is ~40x slower
    gu = g.contiguous().unsqueeze(dim)
    other = other.contiguous()
    if torch.is_grad_enabled() or _wrapped(g):
        rows = []
        for p in range(order + 1):
            acc = gu[p] * other[0]
            for q in range(1, order - p + 1):
                acc = torch.addcmul(acc, gu[p + q], other[q])
            rows.append(_sum_to(acc, shape[1:]))
        return torch.stack(rows, 0)
    out = g.new_empty(shape)
    full = torch.broadcast_shapes(gu.shape[1:], other.shape[1:])
    for p in range(order + 1):
        if full == shape[1:]:
            acc = torch.mul(gu[p], other[0], out=out[p])
        else:
            acc = gu[p] * other[0]
        for q in range(1, order - p + 1):
            acc.addcmul_(gu[p + q], other[q])
        if full != shape[1:]:
            _sum_to(acc, shape[1:], out=out[p])
    return out


class _CauchyPairDot(torch.autograd.Function):
    generate_vmap_rule = True

    @staticmethod
    def forward(a: Tensor, b: Tensor, dim: int) -> Tensor:  # type: ignore[override]
        return S.bilinear(pair_dot(dim), a, b)

    @staticmethod
    def setup_context(ctx: Any, inputs: tuple[Any, ...], output: Any) -> None:
        a, b, dim = inputs
        ctx.save_for_backward(a, b)
        ctx.dim = dim

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, Tensor | None, None]:  # type: ignore[override]
        a, b = ctx.saved_tensors
        dim = ctx.dim
        ga = _correlate(g, b, a.shape, dim) if ctx.needs_input_grad[0] else None
        gb = _correlate(g, a, b.shape, dim) if ctx.needs_input_grad[1] else None
        return ga, gb, None


def cauchy_pair_dot(a: Tensor, b: Tensor, axis: int) -> Tensor:
    """Cauchy product of the pair dot: a, b (K+1, ...) broadcasting stacks of the same ndim.

    Args:
        a: (K+1, ...) series with a length-2 pair axis ``axis``.
        b: (K+1, ...) series, same K, ndim and pair axis.
        axis: the pair axis (>= 1 or negative).

    Returns:
        (K+1, ...) with ``c_j = sum_{p+q=j} sum_k a_p[k] b_q[k]`` (``k`` the pair axis, removed).
    """
    dim = axis - a.ndim if axis >= 0 else axis  # counted from the end (also in a slice a[p])
    if a.ndim != b.ndim or dim >= -1 or dim < 1 - a.ndim or a.shape[dim] != 2 or b.shape[dim] != 2:
        raise ValueError(
            f"cauchy_pair_dot: expected series with a pair axis {axis}, got {tuple(a.shape)} "
            f"and {tuple(b.shape)}"
        )
    tracked = torch.is_grad_enabled() and (a.requires_grad or b.requires_grad)
    if not tracked or max(a[0].numel(), b[0].numel()) <= S._LOOP_THRESHOLD:
        # nothing to differentiate, or small operands: ``bilinear`` gathers all coefficient
        # pairs at once and autograd's backward of that is one scatter (cheaper than a node)
        return S.bilinear(pair_dot(dim), a, b)
    return _CauchyPairDot.apply(a, b, dim)


def _trig_like(trig: Tensor, ndim: int) -> Tensor:
    """(L+1, 2, B) -> (L+1, 1, ..., 2, 1, B) with ``ndim`` axes, the pair on axis -3."""
    return trig.reshape((trig.shape[0],) + (1,) * (ndim - 4) + (2, 1, trig.shape[-1]))


def _rotate(x: Tensor, trig: Tensor, m_y: Tensor | None, m_uu: Tensor) -> Tensor:
    y = x if m_y is None else torch.matmul(m_y, x)
    uu = torch.matmul(m_uu, x).unflatten(-2, (2, 3))
    return y + S.bilinear(pair_dot(-3), _trig_like(trig, uu.ndim), uu)


class _RotateSeries(torch.autograd.Function):
    generate_vmap_rule = True

    @staticmethod
    def forward(x: Tensor, trig: Tensor, m_y: Tensor | None, m_uu: Tensor) -> Tensor:  # type: ignore[override]
        return _rotate(x, trig, m_y, m_uu)

    @staticmethod
    def setup_context(ctx: Any, inputs: tuple[Any, ...], output: Any) -> None:
        ctx.save_for_backward(*inputs)

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, Tensor | None, None, None]:  # type: ignore[override]
        x, trig, m_y, m_uu = ctx.saved_tensors
        need = (bool(ctx.needs_input_grad[0]), bool(ctx.needs_input_grad[1]))
        if x.shape != g.shape:  # a broadcast operand: its gradient is summed back below
            gx, gt = _rotate_adjoint(g, x.expand(g.shape), trig, m_y, m_uu, need)
            return (None if gx is None else gx.sum_to_size(x.shape)), gt, None, None
        return (*_rotate_adjoint(g, x, trig, m_y, m_uu, need), None, None)


def _rotate_adjoint(
    g: Tensor,
    x: Tensor,
    trig: Tensor,
    m_y: Tensor | None,
    m_uu: Tensor,
    need: tuple[bool, bool],
) -> tuple[Tensor | None, Tensor | None]:
    """Adjoint of :func:`_rotate` w.r.t. (x, trig) for the output gradient g.

    With ``h_k = M_k^T g`` (``M_k`` the two 3x3 blocks of m_uu) both are correlations:
    ``grad trig_p[k] = sum_q <h_k,(p+q), x_q>`` and
    ``grad x_q = m_y^T g_q + sum_p sum_k trig_p[k] h_k,(p+q)`` (no pair images are formed).
    """
    order, bsz = g.shape[0] - 1, g.shape[-1]
    g = g.contiguous()
    h = [torch.matmul(m.mT, g).reshape(order + 1, -1, bsz) for m in m_uu.split(3)]
    gt = None
    if need[1]:
        xf = x.reshape(order + 1, -1, bsz)
        rows = [
            torch.stack([(hk[p:] * xf[: order + 1 - p]).sum((0, 1)) for hk in h])
            for p in range(order + 1)
        ]
        gt = torch.stack(rows, 0)
    gx = None
    if need[0]:
        base = g if m_y is None else torch.matmul(m_y.mT, g)
        base = base.reshape(order + 1, -1, bsz)
        t0, t1 = trig.unbind(1)
        outs = []
        for q in range(order + 1):
            acc = base[q]
            for p in range(order + 1 - q):
                acc = torch.addcmul(acc, t0[p], h[0][p + q])
                acc = torch.addcmul(acc, t1[p], h[1][p + q])
            outs.append(acc)
        gx = torch.stack(outs, 0).reshape(g.shape)
    return gx, gt


def rotate_series(x: Tensor, trig: Tensor, m_y: Tensor | None, m_uu: Tensor) -> Tensor:
    """``m_y x + sum_k trig_k (m_uu_k x)`` as series: a rotation by a joint angle series.

    Args:
        x: (L+1, ..., 3, B) vector series (at least 4 axes).
        trig: (L+1, 2, B) the two scalar series of the rotation (``-sin q``, ``1 - cos q``).
        m_y: (3, 3) constant, or None for the identity.
        m_uu: (6, 3) constant: the two 3x3 images paired with ``trig``.

    Returns:
        (L+1, ..., 3, B). When autograd records large operands it is one node whose backward
        recomputes the images ``m_uu x`` (they are not kept) and correlates (``_correlate``).
    """
    tracked = torch.is_grad_enabled() and (x.requires_grad or trig.requires_grad)
    if tracked and x[0].numel() > S._LOOP_THRESHOLD and not (m_y is not None and m_y.requires_grad):
        return _RotateSeries.apply(x, trig, m_y, m_uu)
    y = x if m_y is None else torch.matmul(m_y, x)
    uu = torch.matmul(m_uu, x).unflatten(-2, (2, 3))
    return y + cauchy_pair_dot(_trig_like(trig, uu.ndim), uu, -3)
