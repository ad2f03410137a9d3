"""Motion penalties of a frame's origin straight from its hyper transform, as one autograd node.

The origin of a body whose hyper pose is ``g~`` (eq. (38)) moves along the translation column of
``g~``: its coefficient j is ``g~_j[:3, 3]``, so an origin penalty needs neither ``h`` nor a
point (:func:`squared_origin_derivative_sum`, one frame; :func:`squared_origin_derivative_sums`,
several frames of one shape in one node). Their backward writes a cotangent that is zero but
coefficient j's translation column and marks it (:func:`origin_column`), so that the pk tree
kernel's backward reads that column alone. :mod:`torch_hyper.losses` uses them in eager mode;
the reductions' weights come from :func:`torch_hyper._quadrature.sample_weights`.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from . import _reuse as reuse
from . import _series as S

__all__ = [
    "ORIGIN_SLOTS",
    "origin_column",
    "squared_origin_derivative_sum",
    "squared_origin_derivative_sums",
]


def squared_origin_derivative_sum(stack: Tensor, j: int, weights: Tensor) -> Tensor:
    """``sum_b W_b |j! g~_j[b, :3, 3]|^2``: derivative j of the origin of a hyper transform.

    The origin of a body whose hyper pose is ``g~`` (eq. (38)) moves along the translation
    column of ``g~``: its coefficient j is ``g~_j[:3, 3]`` (equal to ``h_j [r; 1]`` with ``r``
    the origin, eqs. (45)-(46), without forming ``h``). One autograd node; its backward writes
    the cotangent, zero but for that column of coefficient j, with the samples innermost into
    a pooled buffer (what the pk tree kernel's backward reads fastest; fresh memory of that
    size costs page faults).

    Args:
        stack: (K+1, *B, 4, 4) coefficient stack of a hyper transform, K >= j.
        j: derivative order.
        weights: per-sample weights broadcastable to ``B``
            (:func:`torch_hyper._quadrature.sample_weights`; constant).

    Returns:
        0-d tensor, differentiable w.r.t. ``stack``.
    """
    if not (torch.is_grad_enabled() and stack.requires_grad):
        return _origin_terms(stack, weights, j)[0]
    return _SquaredOriginDerivative.apply(stack, weights, j)


#: pooled cotangents of :func:`squared_origin_derivative_sum` kept per shape: one per frame
#: whose gradient is alive at once (all of a robot's frames until the tree kernel's backward)
ORIGIN_SLOTS = 32


def _origin_terms(stack: Tensor, weights: Tensor, j: int) -> tuple[Tensor, Tensor]:
    """``(value, W p_j)`` with ``p_j = g~_j[..., :3, 3]`` (*B, 3)."""
    p = stack[j, ..., :3, 3]
    wp = p * (weights.unsqueeze(-1) if weights.ndim else weights)
    f = S.factorial(j)
    return (wp * p).sum() * float(f * f), wp


class _SquaredOriginDerivative(torch.autograd.Function):
    """:func:`squared_origin_derivative_sum` as one node."""

    @staticmethod
    def forward(ctx: Any, stack: Tensor, weights: Tensor, j: int) -> Tensor:  # type: ignore[override]
        value, wp = _origin_terms(stack, weights, j)
        ctx.save_for_backward(stack, weights)
        ctx.j, ctx.wp = j, wp
        return value

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, None, None]:
        stack, weights = ctx.saved_tensors
        j = ctx.j
        f = S.factorial(j)
        if torch.is_grad_enabled():  # create_graph: recompute from the inputs, differentiably
            wp = _origin_terms(stack, weights, j)[1]
            gs = torch.zeros_like(stack)
            gs[j, ..., :3, 3] = wp * (g * (2.0 * f * f))
            return gs, None, None
        buf, dst = _origin_grad_buffer(stack, j)
        torch.mul(ctx.wp.reshape(-1, 3).mT, g * (2.0 * f * f), out=dst)
        return _marked(buf, stack.shape, j), None, None


def _origin_grad_buffer(stack: Tensor, j: int) -> tuple[Tensor, Tensor]:
    """A zeroed cotangent buffer (K+1, 4, 4, Bf) for ``stack``, samples innermost, from the
    pool (:data:`ORIGIN_SLOTS` per shape), and the (3, Bf) view of coefficient j's translation."""
    k1, bf = stack.shape[0], stack.shape[1:-2].numel()
    (buf,) = reuse.reusable("origin.grad", [(k1, 4, 4, bf)], stack, slots=ORIGIN_SLOTS)
    buf.zero_()  # every entry: autograd may have summed another cotangent into it in place
    return buf, buf[j, :3, 3]


def _marked(buf: Tensor, shape: torch.Size, j: int) -> Tensor:
    """``buf`` of :func:`_origin_grad_buffer`, written, as the cotangent of a stack of
    ``shape``: a new tensor on the pooled memory (autograd keeps it rather than cloning it),
    marked for :func:`origin_column`."""
    out = buf.detach().movedim(-1, 1).reshape(shape)
    setattr(out, _ORIGIN_MARK, (j, out._version))
    return out


def squared_origin_derivative_sums(stacks: list[Tensor], j: int, weights: Tensor) -> Tensor:
    """:func:`squared_origin_derivative_sum` of several hyper transforms, summed, as one node.

    One ``autograd.Function`` call for all of them: the penalty of a robot's every frame at a
    small batch costs about what one frame's does (the Python of a call, not the arithmetic,
    dominates there). Each stack gets the cotangent :func:`squared_origin_derivative_sum` would
    give it, marked the same way (:func:`origin_column`): pooled, samples innermost, where a
    stack is large (at least :data:`torch_hyper._reuse.MIN_BYTES`), else a view of one zeroed
    tensor for all of them.

    Args:
        stacks: (K+1, *B, 4, 4) coefficient stacks of one shape, dtype and device, K >= j.
        j: derivative order.
        weights: per-sample weights broadcastable to ``B``
            (:func:`torch_hyper._quadrature.sample_weights`; constant).

    Returns:
        0-d tensor, differentiable w.r.t. every stack.
    """
    if not (torch.is_grad_enabled() and any(s.requires_grad for s in stacks)):
        return _origins_terms(stacks, weights, j)[0]
    return _SquaredOriginDerivatives.apply(weights, j, *stacks)


def _origins_terms(stacks: list[Tensor], weights: Tensor, j: int) -> tuple[Tensor, Tensor]:
    """``(value, W P)`` with ``P`` (N, *B, 3) the stacks' columns ``g~_j[..., :3, 3]``."""
    cols = []
    for s in stacks:  # as_strided: one view op per stack instead of four indexing steps
        st = s.stride()
        off = s.storage_offset() + j * st[0] + 3 * st[-1]
        cols.append(s.as_strided(s.shape[1:-2] + (3,), st[1:-2] + (st[-2],), off))
    p = torch.stack(cols)
    wp = p * (weights.unsqueeze(-1) if weights.ndim else weights)
    f = S.factorial(j)
    return (wp * p).sum() * float(f * f), wp


class _SquaredOriginDerivatives(torch.autograd.Function):
    """:func:`squared_origin_derivative_sums` as one node."""

    @staticmethod
    def forward(ctx: Any, weights: Tensor, j: int, *stacks: Tensor) -> Tensor:  # type: ignore[override]
        value, wp = _origins_terms(list(stacks), weights, j)
        ctx.save_for_backward(weights, *stacks)
        ctx.j, ctx.wp = j, wp
        return value

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, ...]:
        weights, *stacks = ctx.saved_tensors
        j = ctx.j
        f = S.factorial(j)
        need = ctx.needs_input_grad[2:]
        if torch.is_grad_enabled():  # create_graph: recompute from the inputs, differentiably
            wp = _origins_terms(stacks, weights, j)[1] * (g * (2.0 * f * f))
            grads: list[Tensor | None] = []
            for k, s in enumerate(stacks):
                gs = torch.zeros_like(s)
                gs[j, ..., :3, 3] = wp[k]
                grads.append(gs if need[k] else None)
            return (None, None, *grads)
        col = ctx.wp * (g * (2.0 * f * f))  # (N, *B, 3)
        shape = stacks[0].shape
        if stacks[0].numel() * stacks[0].element_size() < reuse.MIN_BYTES:
            # small stacks: one zeroed tensor, coefficient j's columns in one copy, a view each
            zs = stacks[0].new_zeros((len(stacks),) + shape)
            zs.select(1, j)[..., :3, 3].copy_(col)
            views = zs.unbind(0)
            mark = (j, zs._version)
            for v in views:
                setattr(v, _ORIGIN_MARK, mark)
            return (None, None, *(v if n else None for v, n in zip(views, need)))
        out: list[Tensor | None] = []
        for k, s in enumerate(stacks):
            if not need[k]:
                out.append(None)
                continue
            buf, dst = _origin_grad_buffer(s, j)
            dst.copy_(col[k].reshape(-1, 3).mT)
            out.append(_marked(buf, shape, j))
        return (None, None, *out)


#: attribute of the cotangent :class:`_SquaredOriginDerivative` hands to autograd: ``(j,
#: version)``. While the tensor's version is unchanged (nothing summed into it in place) it is
#: zero except ``[j, ..., :3, 3]``, and a consumer (the pk tree kernel's backward) may read that
#: column alone (:func:`origin_column`)
_ORIGIN_MARK = "_torch_hyper_origin_column"


def origin_column(g: Tensor) -> int | None:
    """j when ``g`` is an origin penalty's cotangent as written: zero but ``g[j, ..., :3, 3]``.

    None for any other tensor, and for that cotangent once edited in place (autograd summing
    another cotangent into it, a hook): its version then differs from the one recorded.
    """
    mark = getattr(g, _ORIGIN_MARK, None)
    if mark is None or mark[1] != g._version:
        return None
    return int(mark[0])
