"""Penalties on joint torques and torque rates, and a per-joint torque summary.

The inputs are the outputs of :meth:`RigidBodyModel.inverse_dynamics` on a hyper trajectory:
a HyperTensor ``tau`` (..., n) whose ``derivative(j)`` is ``d^j tau / dt^j``. Units: torques in
N m (forces in N for prismatic joints), torque rates in N m/s.

Reductions over the samples (``reduction=``, ``times=``, ``dt=``, ``time_dim=``) are those of
:mod:`torch_hyper.losses`: ``"mean"`` over every batch axis, or the time integral
(``"trapezoid"`` / ``"simpson"``) along ``time_dim`` followed by the mean of the other axes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from .._quadrature import _check_mean, relative_hinge, time_integral
from .._tensor import HyperTensor

__all__ = [
    "torque_rate_penalty",
    "torque_limit_penalty",
    "torque_rate_limit_penalty",
    "TorqueProfile",
    "torque_profile",
]


def _reduce(
    per: Tensor, reduction: str, times: Tensor | None, dt: float | None, dim: int
) -> Tensor:
    if reduction == "mean":
        _check_mean(times, dt)
        return per.mean()
    if reduction not in ("trapezoid", "simpson"):
        raise ValueError(f"reduction must be 'mean', 'trapezoid' or 'simpson', got {reduction!r}")
    if per.ndim == 0:
        raise ValueError(f"reduction {reduction!r} needs samples with a time axis")
    if not -per.ndim <= dim < per.ndim:
        raise ValueError(f"time_dim {dim} out of range for {per.ndim} batch axes")
    return time_integral(per, times, dt=dt, dim=dim % per.ndim, rule=reduction).mean()


def _per_joint(w: Any, n: int, like: Tensor, name: str, positive: bool) -> Tensor | None:
    if w is None:
        return None
    t = torch.as_tensor(w, dtype=like.dtype, device=like.device)
    if t.ndim > 1 or (t.ndim == 1 and t.shape[0] != n):
        raise ValueError(f"{name} must be a number or have shape ({n},), got {tuple(t.shape)}")
    if positive and not bool((t > 0).all()):
        raise ValueError(f"{name} must be positive")
    if not positive and not bool(((t >= 0) & torch.isfinite(t)).all()):
        # a negative weight rewards the torque rates it should penalise (a minimiser drives the
        # loss to -inf); NaN or inf would make the loss meaningless
        raise ValueError(f"{name} must be finite and non-negative")
    return t


def _hyper_tau(tau: Any, order: int) -> HyperTensor:
    if not isinstance(tau, HyperTensor):
        raise TypeError(
            f"tau must be a HyperTensor (model.inverse_dynamics of a hyper q), got "
            f"{type(tau).__name__}"
        )
    if tau.order < order:
        raise ValueError(
            f"tau has order {tau.order}; torque rates need order >= {order}, i.e. q of order "
            f">= {order + 2}"
        )
    if tau.ndim < 1:
        raise ValueError("tau must have shape (..., n) with a joint axis")
    return tau


def torque_rate_penalty(
    tau: HyperTensor,
    *,
    weights: Tensor | float | None = None,
    reduction: str = "mean",
    times: Tensor | None = None,
    dt: float | None = None,
    time_dim: int = 0,
) -> Tensor:
    """Squared torque rate ``reduce_samples( sum_k w_k (dtau_k/dt)^2 )`` [(N m/s)^2].

    With an integrating reduction the unit is (N m/s)^2 s. Divide ``weights`` by the squared
    rate limit (e.g. ``1 / 1000**2`` for the Franka Panda's 1000 N m/s) for a dimensionless
    term.

    Args:
        tau: HyperTensor (..., n) of order >= 1, ``model.inverse_dynamics(q)`` for q of
            order >= 3.
        weights: optional (n,) or scalar non-negative weights per joint.
        reduction, times, dt, time_dim: see the module docstring.

    Returns:
        0-d tensor.
    """
    tau = _hyper_tau(tau, 1)
    sq = tau.derivative(1) ** 2
    w = _per_joint(weights, tau.shape[-1], sq, "weights", positive=False)
    if w is not None:
        sq = sq * w
    return _reduce(sq.sum(-1), reduction, times, dt, time_dim)


def _hinge(
    x: Tensor, limit: Any, name: str, reduction: str, times: Any, dt: Any, dim: int
) -> Tensor:
    lim = _per_joint(limit, x.shape[-1], x, name, positive=True)
    if lim is None:
        raise ValueError(f"{name} is required")
    return _reduce(relative_hinge(x, lim), reduction, times, dt, dim)


def torque_limit_penalty(
    tau: Tensor,
    limit: Tensor | float,
    *,
    reduction: str = "mean",
    times: Tensor | None = None,
    dt: float | None = None,
    time_dim: int = 0,
) -> Tensor:
    """Soft hinge on per-joint torque limits: ``reduce( sum_k relu(|tau_k| / L_k - 1)^2 )``.

    Dimensionless (so it adds to :func:`torch_hyper.losses.joint_limit_penalty`); zero while
    every ``|tau_k| <= L_k``.

    Args:
        tau: (..., n) torques [N m]: a HyperTensor (its primal is used) or plain.
        limit: (n,) or scalar positive limits [N m] (e.g. ``iiwa7().torque_limit``).
        reduction, times, dt, time_dim: see the module docstring.
    """
    t = tau.primal if isinstance(tau, HyperTensor) else torch.as_tensor(tau)
    if not t.dtype.is_floating_point:
        # the limits are read in tau's dtype: an integer tau would truncate them
        raise TypeError(f"tau must be a floating-point tensor, got dtype {t.dtype}")
    if t.ndim < 1:
        raise ValueError("tau must have shape (..., n) with a joint axis")
    return _hinge(t, limit, "limit", reduction, times, dt, time_dim)


def torque_rate_limit_penalty(
    tau: HyperTensor,
    limit: Tensor | float,
    *,
    reduction: str = "mean",
    times: Tensor | None = None,
    dt: float | None = None,
    time_dim: int = 0,
) -> Tensor:
    """Soft hinge on per-joint torque-rate limits: ``reduce( sum_k relu(|tau_k'| / L_k - 1)^2 )``.

    Dimensionless; zero while every ``|dtau_k/dt| <= L_k``.

    Args:
        tau: HyperTensor (..., n) of order >= 1.
        limit: (n,) or scalar positive limits [N m/s] (Franka Panda: 1000 N m/s per joint).
        reduction, times, dt, time_dim: see the module docstring.
    """
    tau = _hyper_tau(tau, 1)
    return _hinge(tau.derivative(1), limit, "limit", reduction, times, dt, time_dim)


@dataclass(frozen=True)
class TorqueProfile:
    """Per-joint summary of the torques along sampled trajectories (see :func:`torque_profile`).

    Attributes:
        joint_names: the joints, the order of the last axis.
        tau_peak: (..., n) max over samples of ``|tau|`` [N m].
        tau_rms: (..., n) root mean square over samples of ``tau`` [N m].
        rate_peak: (..., n) max over samples of ``|dtau/dt|`` [N m/s].
        rate_rms: (..., n) root mean square over samples of ``dtau/dt`` [N m/s].
    """

    joint_names: tuple[str, ...]
    tau_peak: Tensor
    tau_rms: Tensor
    rate_peak: Tensor
    rate_rms: Tensor


def torque_profile(model: Any, q: HyperTensor, *, time_dim: int = 0) -> TorqueProfile:
    """Peak and RMS of the joint torques and torque rates along sampled trajectories.

    RMS is over the samples as given (a uniform time grid makes it the time RMS).

    Args:
        model: a :class:`~torch_hyper.dynamics.RigidBodyModel`.
        q: HyperTensor (..., n) joint trajectory of order >= 3 at the samples (e.g.
            ``traj.sample(times, 3)`` (N, n), or ``HyperTensor.from_derivatives`` of stacked
            q, qd, qdd, qddd).
        time_dim: batch axis of ``q`` along which the samples lie.

    Returns:
        :class:`TorqueProfile` with the sample axis reduced.

    Raises:
        ValueError: q of order < 3, no sample axis, wrong joint count.
    """
    if not isinstance(q, HyperTensor):
        raise TypeError(f"q must be a HyperTensor of order >= 3, got {type(q).__name__}")
    if q.order < 3:
        raise ValueError(f"q has order {q.order}; torque rates need q of order >= 3")
    if q.ndim < 2:
        raise ValueError("q must have shape (..., N, n) with a sample axis")
    nb = q.ndim - 1
    if not -nb <= time_dim < nb:
        raise ValueError(f"time_dim {time_dim} out of range for {nb} batch axes")
    tau = model.inverse_dynamics(q.truncate(3))
    d0, d1 = tau.derivative(0), tau.derivative(1)
    dim = time_dim % nb
    if q.shape[dim] == 0:
        raise ValueError(f"q has no samples along time_dim {time_dim} (shape {tuple(q.shape)})")
    return TorqueProfile(
        joint_names=tuple(model.joint_names),
        tau_peak=d0.abs().amax(dim),
        tau_rms=(d0**2).mean(dim).sqrt(),
        rate_peak=d1.abs().amax(dim),
        rate_rms=(d1**2).mean(dim).sqrt(),
    )
