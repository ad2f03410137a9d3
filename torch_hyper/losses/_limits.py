"""Soft hinges on joint limits: position, velocity, acceleration, jerk (and all at once)."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from .. import _quadrature as Q
from .._quadrature import reduce_samples as _reduce
from .._tensor import HyperTensor
from . import _common as C


def limit_penalty(
    q: HyperTensor,
    j: int,
    limit: Tensor | float,
    *,
    reduction: str = "mean",
    times: Tensor | None = None,
    dt: float | None = None,
    time_dim: int = 0,
) -> Tensor:
    """Soft hinge on a symmetric per-joint limit of the j-th derivative.

    ``P = reduce_samples( sum_k relu(|q_k^(j)| / L_k - 1)^2 )``: zero while every joint is
    within its limit, growing quadratically with the relative excess (dimensionless, so limits
    of different orders can be summed).

    Args:
        q: HyperTensor (..., n) joint values of order >= j.
        j: 1 velocity, 2 acceleration, 3 jerk, ...
        limit: (n,) or scalar positive limits ``L_k`` (e.g. ``iiwa7().velocity_limit``).
        reduction, times, dt, time_dim: as in :func:`derivative_penalty`.

    Returns:
        0-d tensor.
    """
    q, lim = _derivative_limit(q, j, limit)
    d = C._derivative(q, j)
    per = Q.relative_hinge(d, lim)
    return _reduce(per, reduction, times, dt, C._batch_dim(time_dim, q.ndim - 1))


def _derivative_limit(q: HyperTensor, j: int, limit: Tensor | float) -> tuple[HyperTensor, Tensor]:
    """Validated ``(q, limits)`` of :func:`limit_penalty` (limits in the dtype of ``q``)."""
    if isinstance(j, bool) or not isinstance(j, int) or j < 1:
        raise ValueError(f"j must be an int >= 1, got {j!r}")
    q = C._check_hyper(q, "q", j)
    lim = C._weights(limit, q.shape[-1], q.coeffs, "limit")
    if lim is None or not bool((lim > 0).all()):
        raise ValueError("limits must be positive")
    return q, lim


def _position_bounds(lower: Tensor, upper: Tensor, q0: Tensor) -> tuple[Tensor, Tensor]:
    """Validated ``(lower, upper)`` of :func:`position_limit_penalty`, dtype of ``q0``."""
    lo = torch.as_tensor(lower, dtype=q0.dtype, device=q0.device)
    hi = torch.as_tensor(upper, dtype=q0.dtype, device=q0.device)
    if lo.shape != hi.shape or (lo.ndim == 1 and lo.shape[0] != q0.shape[-1]):
        raise ValueError("lower and upper must have shape (n,) matching q")
    if not bool((hi > lo).all()):
        raise ValueError("every upper limit must exceed its lower limit")
    # the hinge is relative to the range u - l: a joint with one infinite side would get an
    # infinite range and so no hinge on its finite side (both infinite: no limit, no hinge)
    one_sided = torch.isinf(lo) != torch.isinf(hi)
    if bool(one_sided.any()):
        k = int(one_sided.flatten().nonzero()[0])
        raise ValueError(
            f"joint {k} has one infinite position limit ({float(lo.flatten()[k])}, "
            f"{float(hi.flatten()[k])}); the hinge is relative to the range, so give both "
            "limits finite (or both infinite: no position limit)"
        )
    return lo, hi


def velocity_limit_penalty(q: HyperTensor, limit: Tensor | float, **kwargs: Any) -> Tensor:
    """:func:`limit_penalty` with j = 1 (joint speed; iiwa: ``iiwa7().velocity_limit``)."""
    return limit_penalty(q, 1, limit, **kwargs)


def acceleration_limit_penalty(q: HyperTensor, limit: Tensor | float, **kwargs: Any) -> Tensor:
    """:func:`limit_penalty` with j = 2 (joint acceleration)."""
    return limit_penalty(q, 2, limit, **kwargs)


def jerk_limit_penalty(q: HyperTensor, limit: Tensor | float, **kwargs: Any) -> Tensor:
    """:func:`limit_penalty` with j = 3 (joint jerk)."""
    return limit_penalty(q, 3, limit, **kwargs)


def position_limit_penalty(
    q: Tensor,
    lower: Tensor,
    upper: Tensor,
    *,
    reduction: str = "mean",
    times: Tensor | None = None,
    dt: float | None = None,
    time_dim: int = 0,
) -> Tensor:
    """Soft hinge on joint position limits, relative to the joint range.

    ``P = reduce_samples( sum_k (relu(q_k - u_k) + relu(l_k - q_k))^2 / (u_k - l_k)^2 )``.

    Args:
        q: (..., n) joint values, HyperTensor (its primal is used) or plain.
        lower: (n,) lower limits. upper: (n,) upper limits (> lower); a joint whose limits
            are both infinite has no position hinge, one infinite limit is refused.
        reduction, times, dt, time_dim: as in :func:`derivative_penalty`.
    """
    q0 = q.primal if isinstance(q, HyperTensor) else q
    lo, hi = _position_bounds(lower, upper, q0)
    excess = torch.relu(q0 - hi) + torch.relu(lo - q0)
    per = ((excess / (hi - lo)) ** 2).sum(-1)
    return _reduce(per, reduction, times, dt, C._batch_dim(time_dim, q0.ndim - 1))


def joint_limit_penalty(
    q: HyperTensor,
    *,
    position: tuple[Tensor, Tensor] | None = None,
    velocity: Tensor | float | None = None,
    acceleration: Tensor | float | None = None,
    jerk: Tensor | float | None = None,
    **kwargs: Any,
) -> Tensor:
    """Sum of the soft limit hinges that are given (each dimensionless, see above).

    Args:
        q: HyperTensor (..., n) joint values (order >= the highest limited derivative).
        position: ``(lower, upper)`` joint limits, e.g.
            ``(robot.position_lower, robot.position_upper)``.
        velocity: (n,) speed limits (``iiwa7().velocity_limit``).
        acceleration: (n,) acceleration limits.
        jerk: (n,) jerk limits.
        **kwargs: ``reduction``, ``times``, ``dt``, ``time_dim``.

    Returns:
        0-d tensor (0 with no limits given).
    """
    if not isinstance(q, HyperTensor):
        raise TypeError(f"q must be a HyperTensor, got {type(q).__name__}")
    fused = _fused_limits(q, position, ((1, velocity), (2, acceleration), (3, jerk)), kwargs)
    if fused is not None:
        return fused
    total = q.coeffs.sum() * 0.0
    if position is not None:
        total = total + position_limit_penalty(q, position[0], position[1], **kwargs)
    for j, lim in ((1, velocity), (2, acceleration), (3, jerk)):
        if lim is not None:
            total = total + limit_penalty(q, j, lim, **kwargs)
    return total


def _fused_limits(
    q: HyperTensor,
    position: tuple[Tensor, Tensor] | None,
    derivs: tuple[tuple[int, Tensor | float | None], ...],
    kwargs: dict[str, Any],
) -> Tensor | None:
    """:func:`joint_limit_penalty` as one autograd node, or None for the term-by-term route.

    Validates in the order of the term-by-term route (each term, then the reduction after the
    first), so that the same input raises the same error either way.
    """
    if set(kwargs) - {"reduction", "times", "dt", "time_dim"}:
        return None  # the term-by-term route raises the TypeError
    times = kwargs.get("times")
    c = q.coeffs
    batch = q.shape[:-1]
    if not C.fast_route(c, batch, times) or (
        position is None and all(v is None for _, v in derivs)
    ):
        return None
    weights: Tensor | None = None

    def reduce_weights() -> Tensor:
        tdim = C._batch_dim(kwargs.get("time_dim", 0), len(batch))
        red = kwargs.get("reduction", "mean")
        return Q.sample_weights(batch, red, times, kwargs.get("dt"), tdim, c.dtype, c.device)

    bounds = None
    if position is not None:
        bounds = _position_bounds(position[0], position[1], c[0])
        weights = reduce_weights()
    limits = []
    for j, lim in derivs:
        if lim is not None:
            limits.append((j, _derivative_limit(q, j, lim)[1]))
            if weights is None:
                weights = reduce_weights()
    consts = [t for t in (bounds or ()) if t is not None] + [lim for _, lim in limits]
    if weights is None or any(t.requires_grad or not Q.fusable(t) for t in consts):
        return None
    return Q.limit_hinge_sum(c, bounds, limits, weights)
