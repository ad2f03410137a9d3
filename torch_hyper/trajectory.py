"""Joint trajectories that take hyper time and return hyper joint values.

Every family here is a callable ``q = traj(t)``:

* ``t`` a :class:`~torch_hyper.HyperTensor` of shape ``(...)`` (usually
  ``torch_hyper.variable(times, K)``, i.e. ``t0 + e``) gives a HyperTensor ``(..., n)`` whose
  coefficient j is ``q^(j)(t0) / j!`` (paper eq. (32)), ready for
  :meth:`torch_hyper.ScrewChain.hyper_state` (the joint series of eq. (51));
* a plain tensor (or number) ``t`` of shape ``(...)`` gives plain joint values ``(..., n)``.

Evaluation is exact: each family is a polynomial (per piece) or a composition of ``sin``/``cos``
with a polynomial, evaluated in hyper arithmetic, so every Taylor coefficient is that of the true
function, with no truncation other than the order K of ``t``. The results are differentiable
(ordinary autograd) with respect to the tensors the trajectory was built from: pass leaf tensors
with ``requires_grad=True`` and give them to an optimiser.

Time outside ``[0, duration]`` (families with a duration): ``outside="raise"`` (default) raises
``ValueError``; ``"extrapolate"`` continues the first/last polynomial piece (what
``scipy.interpolate.BSpline(..., extrapolate=True)`` does); ``"hold"`` holds the end value with
zero derivatives (at rest), which for the rest-to-rest profiles is the physical continuation.
The decision is taken on the primal of ``t``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from fractions import Fraction
from typing import Any

import torch
from torch import Tensor

from ._tensor import HyperTensor, variable

__all__ = [
    "Trajectory",
    "Polynomial",
    "BSpline",
    "Sinusoid",
    "Fourier",
    "MinimumJerk",
    "MinimumSnap",
]

_OUTSIDE = ("raise", "extrapolate", "hold")


def _as_param(x: Any, name: str, ndim: int | None = None) -> Tensor:
    """A float tensor as given (no copy: autograd reaches the caller's tensor)."""
    if isinstance(x, HyperTensor):
        raise TypeError(f"{name} must be a plain tensor, not a HyperTensor")
    t = x if isinstance(x, Tensor) else torch.as_tensor(x, dtype=torch.get_default_dtype())
    if not t.is_floating_point():
        t = t.to(torch.get_default_dtype())
    if ndim is not None and t.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-d, got shape {tuple(t.shape)}")
    if not bool(torch.isfinite(t.detach()).all()):
        raise ValueError(f"{name} must be finite")
    return t


def _check_duration(duration: Any) -> float:
    try:
        d = float(duration)
    except (TypeError, ValueError):
        raise TypeError(f"duration must be a real number, got {duration!r}") from None
    if not math.isfinite(d) or d <= 0.0:
        raise ValueError(f"duration must be finite and > 0, got {duration!r}")
    return d


def _check_outside(outside: str) -> str:
    if outside not in _OUTSIDE:
        raise ValueError(f"outside must be one of {_OUTSIDE}, got {outside!r}")
    return outside


def _horner(coeffs: Tensor, u: Tensor) -> Tensor:
    """``sum_r coeffs[..., r, :] u^r`` by Horner's rule (hyper or plain ``u``).

    Args:
        coeffs: (..., d+1, n) power-basis coefficients (plain).
        u: (...) the variable, HyperTensor or plain.

    Returns:
        (..., n), hyper if ``u`` is.
    """
    uu = u.unsqueeze(-1)
    acc: Tensor = coeffs[..., -1, :]
    for r in range(coeffs.shape[-2] - 2, -1, -1):
        acc = acc * uu + coeffs[..., r, :]
    if isinstance(u, HyperTensor) and not isinstance(acc, HyperTensor):
        # degree 0: a constant, still returned as a (zero-derivative) series
        acc = u.unsqueeze(-1) * 0.0 + acc
    return acc


class Trajectory:
    """Base class: ``traj(t)`` for hyper or plain time, :meth:`sample` on a time grid.

    Subclasses implement :meth:`_evaluate` (for a time already checked against the duration)
    and set ``dof``, ``dtype`` and, if time-limited, ``duration``.
    """

    dof: int
    dtype: torch.dtype
    duration: float | None = None
    outside: str = "raise"

    def __call__(self, t: Tensor | float) -> Tensor:
        """Joint values at time ``t``.

        Args:
            t: (...) HyperTensor (hyper time, any order K >= 1) or plain tensor / number.

        Returns:
            (..., n) joint values: a HyperTensor of order K for hyper ``t``, else plain.

        Raises:
            ValueError: ``t`` outside ``[0, duration]`` with ``outside="raise"``.
        """
        if not isinstance(t, HyperTensor):
            t = torch.as_tensor(t, dtype=self.dtype if not isinstance(t, Tensor) else None)
            if not t.is_floating_point():
                t = t.to(self.dtype)
        if self.duration is None or self.outside == "extrapolate":
            return self._evaluate(t)
        t0 = t.primal if isinstance(t, HyperTensor) else t
        out_mask = (t0 < 0.0) | (t0 > self.duration)
        if self.outside == "raise":
            if bool(out_mask.any()):
                bad = t0.detach()[out_mask].flatten()[0].item()
                raise ValueError(
                    f"time {bad} is outside [0, {self.duration}]; pass outside='extrapolate' "
                    "or 'hold' to the trajectory to evaluate there"
                )
            return self._evaluate(t)
        # hold: evaluate at the clamped primal, then replace the outside samples by the end
        # values with zero derivatives (a constant series)
        t_in = t
        if bool(out_mask.any()):
            t_in = torch.where(out_mask, torch.zeros_like(t0), t)
        q = self._evaluate(t_in)
        if not bool(out_mask.any()):
            return q
        q_start, q_end = self._endpoints()
        end = torch.where((t0 > self.duration).unsqueeze(-1), q_end, q_start)
        return torch.where(out_mask.unsqueeze(-1), end, q)

    def sample(self, times: Tensor, order: int) -> HyperTensor:
        """Hyper joint values on a time grid: ``self(variable(times, order))``.

        Args:
            times: (...) plain times.
            order: truncation order K (4 for snap).

        Returns:
            HyperTensor (..., n) of order K.
        """
        times = torch.as_tensor(times, dtype=self.dtype if not isinstance(times, Tensor) else None)
        out = self(variable(times.to(self.dtype), order))
        if not isinstance(out, HyperTensor):
            raise TypeError("internal: trajectory returned a plain tensor for hyper time")
        return out

    def _evaluate(self, t: Tensor) -> Tensor:
        raise NotImplementedError

    @property
    def _span(self) -> float:
        """The duration, for time-limited families."""
        if self.duration is None:
            raise TypeError("this trajectory has no duration")
        return self.duration

    def _endpoints(self) -> tuple[Tensor, Tensor]:
        if self.duration is None:
            raise TypeError("this trajectory has no duration")
        zero = torch.zeros((), dtype=self.dtype)
        return self._evaluate(zero), self._evaluate(zero + self.duration)


class Polynomial(Trajectory):
    """Polynomial joint trajectory ``q(t) = sum_r c_r (t - t_ref)^r`` (no duration).

    Args:
        coefficients: (d+1, n) power-basis coefficients, row r multiplies ``(t - t_ref)^r``.
        t_ref: expansion point (default 0).

    Raises:
        ValueError: ``coefficients`` not 2-d or empty, non-finite values.
    """

    def __init__(self, coefficients: Tensor, t_ref: float = 0.0) -> None:
        c = _as_param(coefficients, "coefficients", ndim=2)
        if c.shape[0] < 1 or c.shape[1] < 1:
            raise ValueError(f"coefficients must have shape (d+1, n), got {tuple(c.shape)}")
        self.coefficients = c
        self.t_ref = float(t_ref)
        self.dof = c.shape[1]
        self.dtype = c.dtype

    @property
    def degree(self) -> int:
        """Polynomial degree d."""
        return self.coefficients.shape[0] - 1

    def _evaluate(self, t: Tensor) -> Tensor:
        c = self.coefficients.expand(tuple(t.shape) + tuple(self.coefficients.shape))
        return _horner(c, t - self.t_ref)


@functools.lru_cache(maxsize=32)
def _uniform_clamped_pieces(degree: int, n_pieces: int) -> tuple[tuple[float, ...], ...]:
    """Power-basis coefficients of the B-spline basis on each piece of a clamped uniform knot
    vector with integer knots ``[0]*(p+1), 1, ..., L-1, [L]*(p+1)`` (``L`` pieces).

    Computed with exact rational Cox-de Boor recursion on polynomials in the local variable
    ``s = tau - i`` of piece ``i`` (``tau`` in knot units), so the float coefficients are
    correctly rounded and independent of any floating-point recursion.

    Returns:
        Nested tuples ``A[i][r * (p+1) + l]``: coefficient of ``s^r`` in the basis function of
        control point ``i + l`` on piece ``i``.
    """
    p, L = degree, n_pieces
    knots = [0] * (p + 1) + list(range(1, L)) + [L] * (p + 1)
    out = []
    for i in range(L):
        span = p + i  # knots[span] = i <= tau < i + 1 = knots[span + 1]
        # basis[j] for j = span - r .. span at level r, as polynomials in s (lists, low first)
        basis: dict[int, list[Fraction]] = {span: [Fraction(1)]}
        for r in range(1, p + 1):
            new: dict[int, list[Fraction]] = {}
            for j in range(span - r, span + 1):
                poly = [Fraction(0)] * (r + 1)
                left = basis.get(j)
                if left is not None and knots[j + r] != knots[j]:
                    # (tau - k_j) / (k_{j+r} - k_j), tau = i + s
                    den = Fraction(knots[j + r] - knots[j])
                    c0 = Fraction(i - knots[j]) / den
                    for a, v in enumerate(left):
                        poly[a] += c0 * v
                        poly[a + 1] += v / den
                right = basis.get(j + 1)
                if right is not None and knots[j + r + 1] != knots[j + 1]:
                    # (k_{j+r+1} - tau) / (k_{j+r+1} - k_{j+1})
                    den = Fraction(knots[j + r + 1] - knots[j + 1])
                    c0 = Fraction(knots[j + r + 1] - i) / den
                    for a, v in enumerate(right):
                        poly[a] += c0 * v
                        poly[a + 1] -= v / den
                new[j] = poly
            basis = new
        row = [0.0] * ((p + 1) * (p + 1))
        for l_ in range(p + 1):
            poly = basis[i + l_]
            for r in range(p + 1):
                row[r * (p + 1) + l_] = float(poly[r])
        out.append(tuple(row))
    return tuple(out)


class BSpline(Trajectory):
    """Clamped uniform B-spline joint trajectory of any degree over ``[0, duration]``.

    The knot vector is ``[0]*(p+1), h, 2h, ..., (L-1)h, [T]*(p+1)`` with ``L = m - p`` pieces of
    length ``h = T / L``: the same curve as ``scipy.interpolate.BSpline(knots, control_points,
    p)``. Clamped knots make the curve start at ``control_points[0]`` and end at
    ``control_points[-1]``; the first j derivatives at t = 0 depend only on control points
    ``0..j`` (equal first ``j+1`` control points: at rest up to order j there).

    Evaluation: the piece is chosen from the primal of ``t``; on it the spline is a polynomial
    of degree p, whose power-basis coefficients (a fixed linear map of the p+1 active control
    points, computed once in exact rational arithmetic) are evaluated by Horner's rule in hyper
    arithmetic. Hence every Taylor coefficient is exact within the piece. A time exactly on an
    interior knot uses the piece to its right (``side="right"``, as scipy) or to its left
    (``side="left"``); t = T always uses the last piece.

    Smoothness: derivatives below the degree are continuous at the knots; derivative p is
    piecewise constant and jumps there, derivative p+1 is zero inside pieces. So **a snap
    (4th-derivative) penalty needs degree >= 5**: a cubic has zero snap inside its pieces (its
    snap is a sum of Dirac impulses at the knots that sampling never sees) and a quartic's snap
    jumps at knots. Use degree 7 (septic) for a snap penalty with continuous crackle.

    Args:
        control_points: (m, n) control points (the parameters; not copied, so autograd reaches
            the tensor you pass).
        degree: p >= 1.
        duration: T > 0 [s].
        outside: policy for t outside [0, T]: ``"raise"`` (default), ``"extrapolate"``
            (continue the end polynomials, as scipy) or ``"hold"`` (end values, zero derivatives).
        side: ``"right"`` (default) or ``"left"``: which piece a time on an interior knot uses.

    Raises:
        ValueError: control points not (m, n), ``m < degree + 1``, bad degree/duration/policy.
    """

    def __init__(
        self,
        control_points: Tensor,
        degree: int,
        duration: float,
        *,
        outside: str = "raise",
        side: str = "right",
    ) -> None:
        if isinstance(degree, bool) or not isinstance(degree, int) or degree < 1:
            raise ValueError(f"degree must be an int >= 1, got {degree!r}")
        cp = _as_param(control_points, "control_points", ndim=2)
        m, n = cp.shape
        if n < 1:
            raise ValueError("control_points must have at least one column (joint)")
        if m < degree + 1:
            raise ValueError(
                f"a degree-{degree} B-spline needs at least {degree + 1} control points, got {m}"
            )
        if side not in ("right", "left"):
            raise ValueError(f"side must be 'right' or 'left', got {side!r}")
        self.control_points = cp
        self.degree = degree
        self.duration = _check_duration(duration)
        self.outside = _check_outside(outside)
        self.side = side
        self.dof = n
        self.dtype = cp.dtype
        self.n_pieces = m - degree
        self._inner_knots = self.knots[degree + 1 : degree + self.n_pieces]

    @property
    def knots(self) -> Tensor:
        """(m + p + 1,) the clamped uniform knot vector (for scipy and plotting)."""
        p, L = self.degree, self.n_pieces
        inner = torch.arange(1, L, dtype=self.dtype) * self._span / L
        zeros = torch.zeros(p + 1, dtype=self.dtype)
        return torch.cat([zeros, inner, zeros + self._span])

    def piece_coefficients(self) -> Tensor:
        """Power-basis coefficients of every piece in its local variable ``s = t/h - i``.

        Returns:
            (L, p+1, n): ``q(t) = sum_r C[i, r] s^r`` on piece i (``s`` in [0, 1]).
        """
        p, L = self.degree, self.n_pieces
        a = torch.tensor(
            _uniform_clamped_pieces(p, L), dtype=self.dtype, device=self.control_points.device
        ).reshape(L, p + 1, p + 1)
        # windows of p+1 consecutive control points: (L, n, p+1)
        win = self.control_points.unfold(0, p + 1, 1)
        return torch.einsum("irl,inl->irn", a, win)

    def _evaluate(self, t: Tensor) -> Tensor:
        h = self._span / self.n_pieces
        t0 = (t.primal if isinstance(t, HyperTensor) else t).detach()
        # the piece is found among the knot values themselves (not by floor(t / h), whose
        # rounding can disagree with a knot by one ulp); side="left" sends knot times left
        inner = self._inner_knots.to(t0.dtype)
        idx = torch.searchsorted(inner, t0.contiguous(), right=self.side == "right")
        idx = idx.clamp(0, self.n_pieces - 1)
        coeffs = self.piece_coefficients()[idx]  # (..., p+1, n)
        return _horner(coeffs, t / h - idx.to(self.dtype))

    def _endpoints(self) -> tuple[Tensor, Tensor]:
        return self.control_points[0], self.control_points[-1]


class Sinusoid(Trajectory):
    """The paper's test motion ``q_k(t) = delta_k sin t cos t`` (Section VI; no duration).

    Args:
        delta: (n,) amplitudes delta_k [rad] (the paper's are
            ``torch_hyper.robots.PAPER_DELTA``).
    """

    def __init__(self, delta: Tensor | Sequence[float]) -> None:
        d = _as_param(delta, "delta", ndim=1)
        if d.shape[0] < 1:
            raise ValueError("delta needs at least one joint")
        self.delta = d
        self.dof = d.shape[0]
        self.dtype = d.dtype

    def _evaluate(self, t: Tensor) -> Tensor:
        tt = t.unsqueeze(-1)
        return self.delta * (torch.sin(tt) * torch.cos(tt))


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
        a0 = _as_param(offset, "offset", ndim=1)
        a = _as_param(cos_coefficients, "cos_coefficients", ndim=2)
        b = _as_param(sin_coefficients, "sin_coefficients", ndim=2)
        if a.shape != b.shape or a.shape[1] != a0.shape[0] or a.shape[0] < 1:
            raise ValueError(
                "cos_coefficients and sin_coefficients must both have shape (H, n) with H >= 1 "
                f"and n = len(offset) = {a0.shape[0]}; got {tuple(a.shape)} and {tuple(b.shape)}"
            )
        self.offset, self.cos_coefficients, self.sin_coefficients = a0, a, b
        self.period = _check_duration(period)
        self.dof = a0.shape[0]
        self.dtype = a0.dtype

    def _evaluate(self, t: Tensor) -> Tensor:
        harmonics = self.cos_coefficients.shape[0]
        k = torch.arange(1, harmonics + 1, dtype=self.dtype) * (2.0 * math.pi / self.period)
        phase = t.unsqueeze(-1) * k  # (..., H)
        return (
            torch.cos(phase) @ self.cos_coefficients
            + torch.sin(phase) @ self.sin_coefficients
            + self.offset
        )


class _RestToRest(Trajectory):
    """``q(t) = q0 + (q1 - q0) s(t / T)`` for a polynomial blend ``s`` with ``s(0)=0, s(1)=1``."""

    _blend: tuple[float, ...]  # power coefficients of s(tau), low first

    def __init__(self, start: Tensor, end: Tensor, duration: float, *, outside: str = "raise"):
        q0 = _as_param(start, "start", ndim=1)
        q1 = _as_param(end, "end", ndim=1)
        if q0.shape != q1.shape or q0.shape[0] < 1:
            raise ValueError(
                f"start and end must both have shape (n,), got {tuple(q0.shape)}, {tuple(q1.shape)}"
            )
        self.start, self.end = q0, q1
        self.duration = _check_duration(duration)
        self.outside = _check_outside(outside)
        self.dof = q0.shape[0]
        self.dtype = torch.promote_types(q0.dtype, q1.dtype)

    def _evaluate(self, t: Tensor) -> Tensor:
        tau = t / self._span
        s = torch.zeros((), dtype=self.dtype) + self._blend[-1]
        for c in reversed(self._blend[:-1]):
            s = s * tau + c
        return self.start + (self.end - self.start) * s.unsqueeze(-1)

    def _endpoints(self) -> tuple[Tensor, Tensor]:
        return self.start, self.end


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
