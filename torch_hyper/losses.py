"""Differentiable penalties on exact higher derivatives: jerk, snap and joint limits.

Every penalty takes hyper quantities evaluated on a set of samples (any batch shape, typically
``(N,)`` time samples or ``(B, N)`` for B trajectories) and returns a scalar tensor that
backpropagates to whatever produced them (trajectory parameters, joint values, chain geometry):

* a body point: a HyperTensor ``(..., 3)``, e.g. ``state.point(r)`` (eqs. (45)-(46)), whose
  derivative j is the j-th order motion field ``a_r^(j) = a_j + Phi_j r`` (eq. (2));
* a rigid body: a :class:`~torch_hyper.HyperSE3` hyper-state (eqs. (39)-(44)), from which a
  body point (by default the origin of the body frame, ``state.translation``) and the rotational
  quantities below are taken;
* a frame's hyper transform: a HyperTensor ``(..., 4, 4)`` such as a frame of
  :func:`torch_hyper.pk.forward_kinematics`, whose origin moves along its translation column
  (eq. (38)) (with a rotational term it is normalised by ``HyperSE3.from_transform`` first);
* joint values: a HyperTensor ``(..., n)``, e.g. ``trajectory.sample(times, 4)``.

Reduction over the samples (``reduction=``):

* ``"mean"`` (default): the mean of the per-sample squared norm over every batch axis;
* ``"trapezoid"`` / ``"simpson"``: the integral over time along axis ``time_dim`` of the batch,
  ``int |x^(j)(t)|^2 dt``, by the composite trapezoid rule (any grid, ``times`` or uniform
  spacing ``dt``) or composite Simpson's rule (uniform grid with an odd number >= 3 of samples;
  exact for the integrand's cubic part, error O(dt^4)); the other batch axes are then averaged.

Rotational part (``rotation=``), weighted separately from the translational part:

* ``"angular"`` (default): derivatives of the spatial angular velocity ``w = vect(R' R^T)``
  (eq. (6)). Rotational jerk is ``w''`` and rotational snap is ``w'''`` (the rotational
  analogue of the third / fourth derivative of position, in rad/s^3 and rad/s^4). The series of
  ``w`` is exact: with ``Phi^ = R~ R^T`` (eq. (41)), ``R~' R~^T = Phi^' Phi^^T``, so
  ``w~ = vect(D(Phi^) Phi^^T)`` with ``D`` the derivative of a series; it has order K-1, so
  rotational jerk needs K >= 3 and rotational snap K >= 4.
* ``"phi"``: the squared Frobenius norm of the invariant tensor ``Phi_j = R^(j) R^T``
  (eq. (3)). Note that ``Phi_j`` is not zero for a constant angular velocity (e.g.
  ``Phi_2 = Phi_1' + Phi_1^2``, eq. (5)), so this also penalises centripetal-type terms.

Cost: in eager mode the translational term of :func:`motion_penalty` (and so :func:`jerk_penalty`
/ :func:`snap_penalty`), :func:`derivative_penalty` and :func:`joint_limit_penalty` each run as
one autograd node on the plain coefficient stack (:mod:`torch_hyper._quadrature`; the same
values, double backward included), or as plain ops with no node where nothing requires grad
(``torch.no_grad``, inference mode, constant inputs). Under ``torch.func`` transforms,
forward-mode AD, ``torch.compile``, for differentiated ``times``, limits or weights, or a point
that must be broadcast, they are composed op by op.
"""

from __future__ import annotations

import math
from typing import Any, cast

import torch
from torch import Tensor

from . import _quadrature as Q
from . import _series as S
from ._quadrature import _simpson_weights as _simpson_weights
from ._quadrature import reduce_samples as _reduce
from ._quadrature import time_integral as time_integral
from ._se3 import HyperSE3, vect
from ._tensor import HyperTensor

# torque penalties live with the dynamics; re-exported so that every loss is found here
from .dynamics._losses import torque_limit_penalty as torque_limit_penalty
from .dynamics._losses import torque_rate_limit_penalty as torque_rate_limit_penalty
from .dynamics._losses import torque_rate_penalty as torque_rate_penalty

__all__ = [
    "time_integral",
    "derivative_penalty",
    "angular_velocity",
    "motion_penalty",
    "jerk_penalty",
    "snap_penalty",
    "joint_jerk_penalty",
    "joint_snap_penalty",
    "limit_penalty",
    "velocity_limit_penalty",
    "acceleration_limit_penalty",
    "jerk_limit_penalty",
    "position_limit_penalty",
    "joint_limit_penalty",
    "torque_rate_penalty",
    "torque_limit_penalty",
    "torque_rate_limit_penalty",
]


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


# ------------------------------------------------------------------ derivative penalties
def derivative_penalty(
    x: HyperTensor,
    j: int,
    *,
    weights: Tensor | None = None,
    reduction: str = "mean",
    times: Tensor | None = None,
    dt: float | None = None,
    time_dim: int = 0,
) -> Tensor:
    """Squared norm of the j-th time derivative of a hyper quantity, reduced over samples.

    ``P = reduce_samples( sum_k w_k (x_k^(j))^2 )`` with ``x^(j) = j! x.coeff(j)``.

    Args:
        x: HyperTensor (..., d) of order >= j (a body point, joint values, ...).
        j: derivative order >= 1 (3: jerk, 4: snap).
        weights: optional (d,) or scalar weights per component.
        reduction: ``"mean"``, ``"trapezoid"`` or ``"simpson"`` (see the module docstring).
        times: (N,) times of the samples along ``time_dim`` (integrating reductions).
        dt: uniform spacing instead of ``times``.
        time_dim: batch axis of ``x`` that is time.

    Returns:
        0-d tensor.
    """
    if isinstance(j, bool) or not isinstance(j, int) or j < 1:
        raise ValueError(f"j must be an int >= 1, got {j!r}")
    x = _check_hyper(x, "x", j)
    c = x.coeffs
    if _fast_route(c, x.shape[:-1], times):
        comp = _weights(weights, x.shape[-1], c, "weights")
        if comp is None or Q.fusable(comp) and not comp.requires_grad:
            tdim = _batch_dim(time_dim, x.ndim - 1)
            w = Q.sample_weights(x.shape[:-1], reduction, times, dt, tdim, c.dtype, c.device)
            return Q.squared_derivative_sum(c, j, comp, w)
    return _squared_penalty(_derivative(x, j), weights, reduction, times, dt, time_dim)


def _fast_route(coeffs: Tensor, batch: torch.Size, times: Any, *more: Tensor) -> bool:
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


def angular_velocity(state: HyperSE3) -> HyperTensor:
    """Exact series of the spatial angular velocity ``w = vect(R' R^T)`` (eq. (6)).

    ``R~ = Phi^ R`` (eq. (41)) gives ``R~' R~^T = Phi^' Phi^^T`` (``R R^T = I``), so
    ``w~ = vect(D(Phi^) Phi^^T)``, where ``D`` shifts the series (``D(x)_m = (m+1) x_(m+1)``).

    Args:
        state: hyper-state of order K >= 2.

    Returns:
        HyperTensor (..., 3) of order K-1: derivative i is ``w^(i)`` [rad/s^(i+1)].
    """
    if not isinstance(state, HyperSE3):
        raise TypeError(f"state must be a HyperSE3, got {type(state).__name__}")
    if state.order < 2:
        raise ValueError("angular_velocity needs a hyper-state of order K >= 2")
    c = state.coeffs[..., :3]  # (K+1, ..., 3, 3) series of Phi^
    return HyperTensor(vect(S.matmul(S.derivative_series(c), c[:-1].mT)))


def _angular_derivative(state: HyperSE3, m: int) -> Tensor:
    """(..., 3) derivative m of ``w`` alone: ``m! vect(sum_p (p+1) Phi^_(p+1) Phi^_(m-p)^T)``.

    Coefficient m of the series of :func:`angular_velocity` (a truncated Cauchy product), without
    the other orders.
    """
    c = state.coeffs[..., :3]
    scale = torch.arange(1, m + 2, dtype=c.dtype, device=c.device).reshape(
        (m + 1,) + (1,) * (c.ndim - 1)
    )
    terms = (c[1 : m + 2] * scale) @ c[: m + 1].flip(0).mT  # p = 0..m
    return vect(terms.sum(0)) * S.factorial(m)


def motion_penalty(
    x: HyperSE3 | HyperTensor,
    j: int,
    *,
    point: Tensor | None = None,
    translation_weight: float = 1.0,
    rotation_weight: float = 0.0,
    rotation: str = "angular",
    reduction: str = "mean",
    times: Tensor | None = None,
    dt: float | None = None,
    time_dim: int = 0,
) -> Tensor:
    """Translational + rotational j-th order motion penalty of a body (point).

    ``P = w_t reduce(|a_r^(j)|^2) + w_r reduce(|rot_j|^2)``, where ``a_r^(j)`` is the j-th
    derivative of the body point's position (eq. (2)) and ``rot_j`` is ``w^(j-1)`` (angular,
    default) or ``Phi_j`` (``rotation="phi"``, Frobenius norm); see the module docstring.

    Args:
        x: a :class:`HyperSE3` (..., order >= j), a hyper body point HyperTensor (..., 3)
            (translational part only; ``rotation_weight`` must then be 0), or a hyper transform
            HyperTensor (..., 4, 4) such as a frame of :func:`torch_hyper.pk.forward_kinematics`
            (its origin; with ``rotation_weight`` it is normalised by
            :meth:`HyperSE3.from_transform` first).
        j: derivative order >= 1.
        point: (..., 3) current world position of the body point for a HyperSE3 (default: the
            origin of the body frame, ``x.translation``).
        translation_weight: weight of the translational part [1/(m/s^j)^2 in SI units].
        rotation_weight: weight of the rotational part.
        rotation: ``"angular"`` or ``"phi"``.
        reduction, times, dt, time_dim: as in :func:`derivative_penalty`.

    Returns:
        0-d tensor.
    """
    if isinstance(j, bool) or not isinstance(j, int) or j < 1:
        raise ValueError(f"j must be an int >= 1, got {j!r}")
    if rotation not in ("angular", "phi"):
        raise ValueError(f"rotation must be 'angular' or 'phi', got {rotation!r}")
    kw: dict[str, Any] = {"reduction": reduction, "times": times, "dt": dt, "time_dim": time_dim}
    if isinstance(x, HyperTensor) and x.ndim >= 2 and x.shape[-2:] == (4, 4):
        if point is not None:
            raise ValueError("point= is only meaningful for a HyperSE3 (from_transform)")
        if rotation_weight != 0.0:  # the rotational terms need h = g~ g^-1
            return motion_penalty(
                HyperSE3.from_transform(x),
                j,
                translation_weight=translation_weight,
                rotation_weight=rotation_weight,
                rotation=rotation,
                **kw,
            )
        if x.order < j:
            raise ValueError(f"the hyper transform has order {x.order}; this penalty needs >= {j}")
        # its origin moves along the translation column of g~ (eq. (38))
        origin = _fused_origin_penalty(x.coeffs, j, kw)
        if origin is None:
            origin = derivative_penalty(cast(HyperTensor, x[..., :3, 3]), j, **kw)
        return origin if translation_weight == 1.0 else translation_weight * origin
    if isinstance(x, HyperTensor):
        if point is not None:
            raise ValueError("point= is only meaningful for a HyperSE3")
        if rotation_weight != 0.0:
            raise ValueError("a hyper point has no rotation; pass the HyperSE3 for rotation_weight")
        if x.shape[-1] != 3:
            raise ValueError(
                "a hyper point must have shape (..., 3) (or a hyper transform (..., 4, 4)), "
                f"got {tuple(x.shape)}"
            )
        return translation_weight * derivative_penalty(x, j, **kw)
    if not isinstance(x, HyperSE3):
        raise TypeError(f"x must be a HyperSE3 or a HyperTensor point, got {type(x).__name__}")
    if x.order < j:
        raise ValueError(f"the hyper-state has order {x.order}; this penalty needs order >= {j}")
    total: Tensor | None = None
    if translation_weight != 0.0:
        total = _fused_point_penalty(x, point, j, reduction, times, dt, time_dim)
        if total is None:
            r = x.translation if point is None else point
            # derivative j of the body point alone, on the plain stack (eq. (2))
            total = _squared_penalty(x.point_derivative(r, j), None, **kw)
        if translation_weight != 1.0:
            total = translation_weight * total
    if rotation_weight != 0.0:
        if rotation == "angular":
            if j < 2:
                w1 = vect(x.phi(1))  # j = 1: the angular velocity itself
                per = (w1 * w1).sum(-1)
            else:
                wj = _angular_derivative(x, j - 1)
                per = (wj * wj).sum(-1)
        else:
            phi_j = x.phi(j)
            per = (phi_j * phi_j).sum((-2, -1))
        rot_term = rotation_weight * _reduce(
            per, reduction, times, dt, _batch_dim(time_dim, len(x.shape))
        )
        total = rot_term if total is None else total + rot_term
    if total is None:
        return x.coeffs.sum() * 0.0
    return total


def _fused_point_penalty(
    x: HyperSE3,
    point: Tensor | None,
    j: int,
    reduction: str,
    times: Tensor | None,
    dt: float | None,
    time_dim: int,
) -> Tensor | None:
    """The translational term as one autograd node, or None where the op-by-op route must run
    (a point of another shape, dtype or device than the batch, which it broadcasts or
    converts; ``torch.func``; compile; differentiated times; an empty batch)."""
    c = x.coeffs
    source = x._origin_source() if point is None else None
    if source is not None:
        # built from a hyper transform (from_transform): the origin's series is its translation
        # column, read there (one node, and h's own backward does not run)
        kw = {"reduction": reduction, "times": times, "dt": dt, "time_dim": time_dim}
        return _fused_origin_penalty(source, j, kw)
    if point is None:
        src, from_pose = x.pose, True
    elif (
        type(point) is Tensor
        and point.shape == x.shape + (3,)
        and point.dtype == c.dtype
        and point.device == c.device
    ):
        src, from_pose = point, False
    else:
        return None
    if not _fast_route(c, x.shape, times, src):
        return None
    tdim = _batch_dim(time_dim, len(x.shape))
    w = Q.sample_weights(x.shape, reduction, times, dt, tdim, c.dtype, c.device)
    return Q.squared_point_derivative_sum(c, src, j, w, from_pose=from_pose)


def _fused_origin_penalty(stack: Tensor, j: int, kw: dict[str, Any]) -> Tensor | None:
    """The origin term of a hyper transform stack (K+1, *B, 4, 4) as one node, or None where
    the op-by-op route must run (as :func:`_fused_point_penalty`); ``kw``: the reduction's
    ``reduction``, ``times``, ``dt``, ``time_dim``."""
    batch, times = stack.shape[1:-2], kw["times"]
    if not _fast_route(stack, batch, times):
        return None
    tdim = _batch_dim(kw["time_dim"], len(batch))
    w = Q.sample_weights(batch, kw["reduction"], times, kw["dt"], tdim, stack.dtype, stack.device)
    return Q.squared_origin_derivative_sum(stack, j, w)


def jerk_penalty(x: HyperSE3 | HyperTensor, **kwargs: Any) -> Tensor:
    """Jerk penalty of a body (point): :func:`motion_penalty` with j = 3 (needs order >= 3).

    Translational: ``|d^3 r/dt^3|^2`` [m^2/s^6]; rotational (``rotation_weight``): ``|w''|^2``
    (or ``|Phi_3|_F^2``). Keyword arguments as in :func:`motion_penalty`.
    """
    return motion_penalty(x, 3, **kwargs)


def snap_penalty(x: HyperSE3 | HyperTensor, **kwargs: Any) -> Tensor:
    """Snap penalty of a body (point): :func:`motion_penalty` with j = 4 (needs order >= 4).

    Translational: ``|d^4 r/dt^4|^2`` [m^2/s^8]; rotational (``rotation_weight``): ``|w'''|^2``
    (or ``|Phi_4|_F^2``). A B-spline trajectory needs degree >= 5 for this to be meaningful
    (see :class:`torch_hyper.trajectory.BSpline`). Keyword arguments as in
    :func:`motion_penalty`.
    """
    return motion_penalty(x, 4, **kwargs)


def joint_jerk_penalty(q: HyperTensor, **kwargs: Any) -> Tensor:
    """Joint-space jerk penalty ``reduce(sum_k w_k (q_k''')^2)``: :func:`derivative_penalty`, j=3.

    Args:
        q: HyperTensor (..., n) joint values, order >= 3.
        **kwargs: ``weights``, ``reduction``, ``times``, ``dt``, ``time_dim``.
    """
    return derivative_penalty(q, 3, **kwargs)


def joint_snap_penalty(q: HyperTensor, **kwargs: Any) -> Tensor:
    """Joint-space snap penalty ``reduce(sum_k w_k (q_k'''')^2)``: :func:`derivative_penalty`, j=4.

    Args:
        q: HyperTensor (..., n) joint values, order >= 4.
        **kwargs: ``weights``, ``reduction``, ``times``, ``dt``, ``time_dim``.
    """
    return derivative_penalty(q, 4, **kwargs)


# ------------------------------------------------------------------------- limit hinges
def _hinge_sq(excess: Tensor) -> Tensor:
    # squared hinge: zero (with zero gradient) inside the limit, C^1 across it
    return torch.relu(excess) ** 2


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
    d = _derivative(q, j)
    per = _hinge_sq(d.abs() / lim - 1.0).sum(-1)
    return _reduce(per, reduction, times, dt, _batch_dim(time_dim, q.ndim - 1))


def _derivative_limit(q: HyperTensor, j: int, limit: Tensor | float) -> tuple[HyperTensor, Tensor]:
    """Validated ``(q, limits)`` of :func:`limit_penalty` (limits in the dtype of ``q``)."""
    if isinstance(j, bool) or not isinstance(j, int) or j < 1:
        raise ValueError(f"j must be an int >= 1, got {j!r}")
    q = _check_hyper(q, "q", j)
    lim = _weights(limit, q.shape[-1], q.coeffs, "limit")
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
        lower: (n,) lower limits. upper: (n,) upper limits (> lower).
        reduction, times, dt, time_dim: as in :func:`derivative_penalty`.
    """
    q0 = q.primal if isinstance(q, HyperTensor) else q
    lo, hi = _position_bounds(lower, upper, q0)
    excess = torch.relu(q0 - hi) + torch.relu(lo - q0)
    per = ((excess / (hi - lo)) ** 2).sum(-1)
    return _reduce(per, reduction, times, dt, _batch_dim(time_dim, q0.ndim - 1))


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
    if not _fast_route(c, batch, times) or (position is None and all(v is None for _, v in derivs)):
        return None
    weights: Tensor | None = None

    def reduce_weights() -> Tensor:
        tdim = _batch_dim(kwargs.get("time_dim", 0), len(batch))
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
