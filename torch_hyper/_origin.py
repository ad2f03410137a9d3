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
    "origin_block",
    "origin_column",
    "origin_mark",
    "squared_origin_derivative_sum",
    "squared_origin_derivative_sums",
]


def squared_origin_derivative_sum(stack: Tensor, j: int, weights: Tensor) -> Tensor:
    """``sum_b W_b |j! g~_j[b, :3, 3]|^2``: derivative j of the origin of a hyper transform.

    The origin of a body whose hyper pose is ``g~`` (eq. (38)) moves along the translation
    column of ``g~``: its coefficient j is ``g~_j[:3, 3]`` (equal to ``h_j [r; 1]`` with ``r``
    the origin, eqs. (45)-(46), without forming ``h``). One autograd node; its backward writes
    the cotangent, zero but for that column of coefficient j, into fresh zeroed memory of
    which only that column's pages are touched (:func:`_column_cotangents`), and marks it.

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
        cols = (ctx.wp * (g * (2.0 * f * f))).unsqueeze(0)
        return _column_cotangents(cols, stack.shape, j)[0], None, None


def _column_cotangents(cols: Tensor, shape: torch.Size, j: int) -> list[Tensor]:
    """The marked cotangents of N stacks of ``shape``, zero but coefficient j's translation
    columns ``cols`` (N, *B, 3).

    Views of one zeroed tensor (K+1, 4, 4, N, Bf) laid out so that the N columns are one
    contiguous block ``[j, 3, :3]`` (3, N, Bf), from :func:`torch_hyper._reuse.lazy_zeros`:
    only that block's pages are touched. Each view is marked for :func:`origin_column` and
    names the block (:func:`origin_block`), from which a consumer (the pk tree kernel's
    backward) copies the columns of all N in one call.
    """
    n = cols.shape[0]
    k1, bf = shape[0], shape[1:-2].numel()
    zs = reuse.lazy_zeros((k1, 4, 4, n, bf), cols)
    block = zs[j, 3, :3]
    block.copy_(cols.reshape(n, bf, 3).permute(2, 0, 1))
    version = zs._version  # views share their base's version counter
    # (N, K+1, Bf, 4, 4) as a view (Bf has stride 1, so it splits into B), one per stack
    out = zs.permute(3, 0, 4, 2, 1).reshape((n,) + tuple(shape)).unbind(0)
    for k, v in enumerate(out):
        setattr(v, _ORIGIN_MARK, (j, version, block, k))
    return list(out)


def squared_origin_derivative_sums(stacks: list[Tensor], j: int, weights: Tensor) -> Tensor:
    """:func:`squared_origin_derivative_sum` of several hyper transforms, summed, as one node.

    One ``autograd.Function`` call for all of them: the penalty of a robot's every frame at a
    small batch costs about what one frame's does (the Python of a call, not the arithmetic,
    dominates there). Each stack gets the cotangent :func:`squared_origin_derivative_sum` would
    give it, marked the same way (:func:`origin_column`): views of one zeroed tensor whose
    columns are one block (:func:`origin_block`), which the pk tree kernel's backward copies
    in one call per chunk.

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
        views = _column_cotangents(ctx.wp * (g * (2.0 * f * f)), stacks[0].shape, j)
        return (None, None, *(v if n else None for v, n in zip(views, need)))


#: attribute of the cotangents :func:`_column_cotangents` hands to autograd: ``(j, version,
#: block, k)``. While the tensor's version is unchanged (nothing summed into it in place) it is
#: zero except ``[j, ..., :3, 3]``, and a consumer (the pk tree kernel's backward) may read that
#: column alone (:func:`origin_column`): ``block`` (3, N, Bf) holds the translation columns of
#: the N cotangents of one backward (samples flattened), this one's as ``block[:, k]``
_ORIGIN_MARK = "_torch_hyper_origin_column"


def origin_mark(g: Tensor) -> tuple[int, Tensor, int] | None:
    """``(j, block, k)`` when ``g`` is an origin penalty's cotangent as written: zero but
    ``g[j, ..., :3, 3]``, which is ``block[:, k]`` of the block of its backward's columns
    (:func:`origin_block`). None for any other tensor, and
    for that cotangent once edited in place (autograd summing another cotangent into it, a
    hook): its version then differs from the one recorded. One attribute read: the pk tree
    kernel's backward asks this of every frame's cotangent."""
    mark = getattr(g, _ORIGIN_MARK, None)
    if mark is None or mark[1] != g._version:
        return None
    return mark[0], mark[2], mark[3]


def origin_column(g: Tensor) -> int | None:
    """j when ``g`` is an origin penalty's cotangent as written: zero but ``g[j, ..., :3, 3]``.

    None for any other tensor, and for that cotangent once edited in place (autograd summing
    another cotangent into it, a hook): its version then differs from the one recorded.
    """
    mark = origin_mark(g)
    return None if mark is None else mark[0]


def origin_block(g: Tensor) -> tuple[Tensor, int] | None:
    """``(block, k)`` when :func:`origin_column` holds for ``g``: ``block`` (3, N, Bf) holds
    the translation columns of the N cotangents of one penalty's backward (samples
    flattened), ``g``'s as ``block[:, k]``, so that a consumer copies them in one call."""
    mark = origin_mark(g)
    return None if mark is None else (mark[1], mark[2])
