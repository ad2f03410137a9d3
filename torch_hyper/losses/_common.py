"""Argument checks and small helpers the penalties of :mod:`torch_hyper.losses` share."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from .. import _quadrature as Q
from .. import _series as S
from .._quadrature import reduce_samples as _reduce
from .._se3 import HyperSE3
from .._tensor import HyperTensor

#: what a motion penalty takes: a hyper-state, a hyper point (..., 3) or transform (..., 4, 4)
Body = HyperSE3 | HyperTensor


def _check_hyper(x: Any, name: str, order: int) -> HyperTensor:
    if not isinstance(x, HyperTensor):
        raise TypeError(f"{name} must be a HyperTensor, got {type(x).__name__}")
    if x.order < order:
        raise ValueError(f"{name} has order {x.order}; this penalty needs order >= {order}")
    if x.ndim < 1:
        raise ValueError(f"{name} must have shape (..., d) with a component axis")
    return x


def _weights(w: Any, n: int, like: Tensor, name: str) -> Tensor | None:
    if w is None:
        return None
    wt = torch.as_tensor(w, dtype=like.dtype, device=like.device)
    if wt.ndim > 1 or (wt.ndim == 1 and wt.shape[0] != n):
        raise ValueError(f"{name} must be a number or have shape ({n},), got {tuple(wt.shape)}")
    return wt


def fast_route(coeffs: Tensor, batch: torch.Size, times: Any, *more: Tensor) -> bool:
    """Whether a penalty may take its fused route (:mod:`torch_hyper._quadrature`): plain real
    tensors, a non-empty batch (an empty mean is NaN) and no differentiated ``times``."""
    if isinstance(times, Tensor) and (times.requires_grad or not Q.fusable(times)):
        return False
    return math.prod(batch) > 0 and Q.fusable(coeffs, *more)


def _derivative(x: HyperTensor, j: int) -> Tensor:
    """(...) derivative j of a hyper quantity, on its plain coefficient stack (eq. (32))."""
    return x.coeffs[j] * S.factorial(j)


def _squared_penalty(
    d: Tensor,
    weights: Tensor | None,
    reduction: str,
    times: Tensor | None,
    dt: float | None,
    time_dim: int,
) -> Tensor:
    """``reduce(sum_k w_k d_k^2)`` for plain derivatives d (..., k)."""
    sq = d * d
    w = _weights(weights, d.shape[-1], sq, "weights")
    if w is not None:
        sq = sq * w
    return _reduce(sq.sum(-1), reduction, times, dt, _batch_dim(time_dim, d.ndim - 1))


def _batch_dim(time_dim: int, batch_ndim: int) -> int:
    if not -batch_ndim <= time_dim < max(batch_ndim, 1):
        raise ValueError(f"time_dim {time_dim} out of range for {batch_ndim} batch axes")
    return time_dim % max(batch_ndim, 1)
