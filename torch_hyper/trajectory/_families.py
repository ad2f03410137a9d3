"""Closed-form families: polynomials, the paper's sinusoid, Fourier series, rest-to-rest blends.

Each is linear in its parameters (:meth:`Trajectory.parameter_matrix`), so evaluated at a fixed
time it takes the cached basis route (see :mod:`torch_hyper.trajectory`).
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence

import torch
from torch import Tensor

from ._base import (
    Trajectory,
    as_param,
    check_duration,
    check_not_differentiated,
    check_outside,
    horner,
)

__all__ = ["Polynomial", "Sinusoid", "Fourier", "MinimumJerk", "MinimumSnap"]


class Polynomial(Trajectory):
    """Polynomial joint trajectory ``q(t) = sum_r c_r (t - t_ref)^r`` (no duration).

    Args:
        coefficients: (d+1, n) power-basis coefficients, row r multiplies ``(t - t_ref)^r``.
        t_ref: expansion point (default 0).

    Raises:
        ValueError: ``coefficients`` not 2-d or empty, non-finite values.
    """

    def __init__(self, coefficients: Tensor, t_ref: float = 0.0) -> None:
        c = as_param(coefficients, "coefficients", ndim=2)
        if c.shape[0] < 1 or c.shape[1] < 1:
            raise ValueError(f"coefficients must have shape (d+1, n), got {tuple(c.shape)}")
        self.coefficients = c
        check_not_differentiated(t_ref, "t_ref")
        self.t_ref = float(t_ref)
        self.dof = c.shape[1]
        self.dtype = c.dtype
        self.device = c.device

    @property
    def degree(self) -> int:
        """Polynomial degree d."""
        return self.coefficients.shape[0] - 1

    def _evaluate(self, t: Tensor) -> Tensor:
        return horner(self.coefficients, (t - self.t_ref).unsqueeze(-1))

    def parameter_matrix(self) -> Tensor:
        """(d+1, n) the power-basis coefficients."""
        return self.coefficients

    def _unit(self) -> Polynomial:
        eye = torch.eye(self.degree + 1, dtype=self.dtype, device=self.device)
        return Polynomial(eye, self.t_ref)

    def _structure(self) -> tuple[Hashable, ...]:
        return (self.degree, self.t_ref)


class Sinusoid(Trajectory):
    """The paper's test motion ``q_k(t) = delta_k sin t cos t`` (Section VI; no duration).

    Args:
        delta: (n,) amplitudes delta_k [rad] (the paper's are
            ``torch_hyper.robots.PAPER_DELTA``).
    """

    def __init__(self, delta: Tensor | Sequence[float]) -> None:
        d = as_param(delta, "delta", ndim=1)
        if d.shape[0] < 1:
            raise ValueError("delta needs at least one joint")
        self.delta = d
        self.dof = d.shape[0]
        self.dtype = d.dtype
        self.device = d.device

    def _evaluate(self, t: Tensor) -> Tensor:
        # sin t cos t = sin(2t) / 2: one series, whose j-th derivative is 2^(j-1) sin(2t + j pi/2)
        return self.delta * (0.5 * torch.sin(2.0 * t.unsqueeze(-1)))

    def parameter_matrix(self) -> Tensor:
        """(1, n) the amplitudes."""
        return self.delta.unsqueeze(0)

    def _unit(self) -> Sinusoid:
        return Sinusoid(torch.ones(1, dtype=self.dtype, device=self.device))

    def _structure(self) -> tuple[Hashable, ...]:
        return ()


class Fourier(Trajectory):
    """Truncated Fourier series ``q(t) = a0 + sum_k a_k cos(k w t) + b_k sin(k w t)``.

    ``w = 2 pi / period``, ``k = 1..H``. Periodic, so no duration and no outside policy.

    Args:
        offset: (n,) ``a0``.
        cos_coefficients: (H, n) ``a_k``.
        sin_coefficients: (H, n) ``b_k``.
        period: the period > 0 [s].

    Raises:
        ValueError: inconsistent shapes or a non-positive period.
    """

    def __init__(
        self,
        offset: Tensor,
        cos_coefficients: Tensor,
        sin_coefficients: Tensor,
        period: float,
    ) -> None:
        a0 = as_param(offset, "offset", ndim=1)
        a = as_param(cos_coefficients, "cos_coefficients", ndim=2)
        b = as_param(sin_coefficients, "sin_coefficients", ndim=2)
        if a.shape != b.shape or a.shape[1] != a0.shape[0] or a.shape[0] < 1:
            raise ValueError(
                "cos_coefficients and sin_coefficients must both have shape (H, n) with H >= 1 "
                f"and n = len(offset) = {a0.shape[0]}; got {tuple(a.shape)} and {tuple(b.shape)}"
            )
        self.offset, self.cos_coefficients, self.sin_coefficients = a0, a, b
        self.period = check_duration(period, "period")
        self.dof = a0.shape[0]
        self.dtype = torch.promote_types(torch.promote_types(a0.dtype, a.dtype), b.dtype)
        self.device = a0.device

    @property
    def harmonics(self) -> int:
        """H, the number of harmonics."""
        return self.cos_coefficients.shape[0]

    def _evaluate(self, t: Tensor) -> Tensor:
        # in the time's dtype (at least the coefficients', Trajectory._as_time): the frequencies
        # at its precision, and the products of one dtype (a matrix product does not promote)
        dtype = t.dtype
        k = torch.arange(1, self.harmonics + 1, dtype=dtype, device=self.device)
        k = k * (2.0 * math.pi / self.period)
        phase = t.unsqueeze(-1) * k  # (..., H)
        return (
            torch.cos(phase) @ self.cos_coefficients.to(dtype)
            + torch.sin(phase) @ self.sin_coefficients.to(dtype)
            + self.offset.to(dtype)
        )

    def parameter_matrix(self) -> Tensor:
        """(2H+1, n): the offset, then the cosine, then the sine coefficients."""
        a0, a, b = self.offset, self.cos_coefficients, self.sin_coefficients
        return torch.cat([a0.unsqueeze(0).to(self.dtype), a.to(self.dtype), b.to(self.dtype)], 0)

    def _unit(self) -> Fourier:
        eye = torch.eye(2 * self.harmonics + 1, dtype=self.dtype, device=self.device)
        h = self.harmonics
        return Fourier(eye[0], eye[1 : h + 1], eye[h + 1 :], self.period)

    def _structure(self) -> tuple[Hashable, ...]:
        return (self.harmonics, self.period)


class _RestToRest(Trajectory):
    """``q(t) = q0 + (q1 - q0) s(t / T)`` for a polynomial blend ``s`` with ``s(0)=0, s(1)=1``."""

    _blend: tuple[float, ...]  # power coefficients of s(tau), low first

    def __init__(self, start: Tensor, end: Tensor, duration: float, *, outside: str = "raise"):
        q0 = as_param(start, "start", ndim=1)
        q1 = as_param(end, "end", ndim=1)
        if q0.shape != q1.shape or q0.shape[0] < 1:
            raise ValueError(
                f"start and end must both have shape (n,), got {tuple(q0.shape)}, {tuple(q1.shape)}"
            )
        self.start, self.end = q0, q1
        self.duration = check_duration(duration)
        self.outside = check_outside(outside)
        self.dof = q0.shape[0]
        self.dtype = torch.promote_types(q0.dtype, q1.dtype)
        self.device = q0.device

    def _evaluate(self, t: Tensor) -> Tensor:
        blend = torch.tensor(self._blend, dtype=self.dtype, device=self.device)
        s = horner(blend, t / self._span)
        return self.start + (self.end - self.start) * s.unsqueeze(-1)

    def _endpoints(self) -> tuple[Tensor, Tensor]:
        return self.start, self.end

    def parameter_matrix(self) -> Tensor:
        """(2, n): the start and the end configuration."""
        return torch.stack([self.start.to(self.dtype), self.end.to(self.dtype)], 0)

    def _unit(self) -> _RestToRest:
        eye = torch.eye(2, dtype=self.dtype, device=self.device)
        return type(self)(eye[0], eye[1], self._span, outside=self.outside)

    def _structure(self) -> tuple[Hashable, ...]:
        return (self.duration,)


class MinimumJerk(_RestToRest):
    """Closed-form minimum-jerk rest-to-rest motion (Flash & Hogan): the quintic blend
    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``, ``tau = t / T``.

    Minimises ``int_0^T |q'''|^2 dt`` subject to position ``start``/``end`` and zero velocity
    and acceleration at both ends.

    Args:
        start: (n,) joint values at t = 0.
        end: (n,) joint values at t = T.
        duration: T > 0 [s].
        outside: ``"raise"`` (default), ``"hold"`` (at rest at the end values, C^2 there) or
            ``"extrapolate"`` (continue the quintic).
    """

    _blend = (0.0, 0.0, 0.0, 10.0, -15.0, 6.0)


class MinimumSnap(_RestToRest):
    """Closed-form minimum-snap rest-to-rest motion: the septic blend
    ``s = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7``, ``tau = t / T``.

    Minimises ``int_0^T |q''''|^2 dt`` subject to position ``start``/``end`` and zero velocity,
    acceleration and jerk at both ends.

    Args:
        start: (n,) joint values at t = 0.
        end: (n,) joint values at t = T.
        duration: T > 0 [s].
        outside: ``"raise"`` (default), ``"hold"`` (at rest at the end values, C^3 there) or
            ``"extrapolate"`` (continue the septic).
    """

    _blend = (0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0)
