"""Clamped uniform B-splines of any degree (the power basis of each piece, exact rationals)."""

from __future__ import annotations

import functools
from collections.abc import Hashable
from fractions import Fraction

import torch
from torch import Tensor

from .._tensor import HyperTensor
from ._banded import banded_route
from ._base import Trajectory, as_param, check_duration, check_outside, horner
from ._basis import BASIS_CACHE

__all__ = ["BSpline"]

#: dense-basis size (elements) from which "auto" prefers the banded basis when m >= 2(d+1)
BANDED_FROM = 1 << 18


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

    Evaluation (``method="hyper"``, the reference): the piece is chosen from the primal of
    ``t``; on it the spline is a polynomial of degree p, whose power-basis coefficients (a fixed
    linear map of the p+1 active control points, computed once in exact rational arithmetic)
    are evaluated by Horner's rule in hyper arithmetic. Hence every Taylor coefficient is exact
    within the piece. A time exactly on an interior knot uses the piece to its right
    (``side="right"``, as scipy) or to its left (``side="left"``); t = T always uses the last
    piece. For a time that is not differentiated the default route contracts the cached basis
    (the same evaluation for unit control points, :meth:`basis`) with the control points: one
    matrix product (see :mod:`torch_hyper.trajectory`). On large grids, and where ``m`` is large
    against ``p+1``, it contracts only the ``p+1`` non-zero basis functions of each sample
    (:mod:`._banded`): 1e5 samples, order 4, 16 control points, septic, 7 joints, forward +
    backward 41 ms against 756 ms in hyper arithmetic and 54 ms for a prebuilt dense basis
    (too large to cache there; ``benchmarks/bench_spline.py``, AMD EPYC, 1 thread).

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
        cp = as_param(control_points, "control_points", ndim=2)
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
        self.duration = check_duration(duration)
        self.outside = check_outside(outside)
        self.side = side
        self.dof = n
        self.dtype = cp.dtype
        self.device = cp.device
        self.n_pieces = m - degree

    @property
    def knots(self) -> Tensor:
        """(m + p + 1,) the clamped uniform knot vector (for scipy and plotting)."""
        return self._knot_vector(self.dtype)

    def _knot_vector(self, dtype: torch.dtype) -> Tensor:
        p, L = self.degree, self.n_pieces
        inner = torch.arange(1, L, dtype=dtype, device=self.device) * self._span / L
        zeros = torch.zeros(p + 1, dtype=dtype, device=self.device)
        return torch.cat([zeros, inner, zeros + self._span])

    def piece_coefficients(self, dtype: torch.dtype | None = None) -> Tensor:
        """Power-basis coefficients of every piece in its local variable ``s = t/h - i``.

        Args:
            dtype: of the result (default the control points'); a wider one keeps the exact
                rational piece matrix at its precision (float32 control points at float64
                times give a float64-accurate result, as torch's type promotion promises).

        Returns:
            (L, p+1, n): ``q(t) = sum_r C[i, r] s^r`` on piece i (``s`` in [0, 1]).
        """
        a = self._piece_matrix(dtype)
        # windows of p+1 consecutive control points: (L, n, p+1)
        win = self.control_points.unfold(0, self.degree + 1, 1).to(a.dtype)
        return torch.einsum("irl,inl->irn", a, win)

    def _piece_matrix(self, dtype: torch.dtype | None = None) -> Tensor:
        """(L, p+1, p+1) ``A[i, r, l]``: coefficient of ``s^r`` on piece i in the basis function
        of control point ``i + l`` (exact rationals, correctly rounded to ``dtype``, default
        the control points')."""
        p, L = self.degree, self.n_pieces
        a = torch.tensor(
            _uniform_clamped_pieces(p, L), dtype=dtype or self.dtype, device=self.device
        )
        return a.reshape(L, p + 1, p + 1)

    def _local(self, t: Tensor) -> tuple[Tensor, Tensor]:
        """The piece of each time and the local variable on it.

        Args:
            t: (...) hyper or plain time.

        Returns:
            ``idx`` (...) piece indices in ``[0, L)`` (from the primal) and ``s = t/h - idx``
            (hyper if ``t`` is).
        """
        h = self._span / self.n_pieces
        t0 = (t.primal if isinstance(t, HyperTensor) else t).detach()
        # the piece is found among the knot values themselves (not by floor(t / h), whose
        # rounding can disagree with a knot by one ulp); side="left" sends knot times left
        # (in the time's dtype, at least the control points': see Trajectory._as_time)
        inner = self._knot_vector(t0.dtype)[self.degree + 1 : self.degree + self.n_pieces]
        idx = torch.searchsorted(inner, t0.contiguous(), right=self.side == "right")
        idx = idx.clamp(0, self.n_pieces - 1)
        return idx, t / h - idx.to(t0.dtype)

    def _evaluate(self, t: Tensor) -> Tensor:
        idx, s = self._local(t)
        coeffs = self.piece_coefficients(s.dtype)[idx].movedim(-2, 0)  # (p+1, ..., n)
        return horner(coeffs, s.unsqueeze(-1))

    def _endpoints(self) -> tuple[Tensor, Tensor]:
        return self.control_points[0], self.control_points[-1]

    def _via_basis(self, t: Tensor, required: bool) -> Tensor | None:
        # "auto": the banded basis (d+1 weights per sample) where it pays, see _prefers_banded
        if not required and self._prefers_banded(t):
            q = banded_route(self, t)
            if q is not None:
                return q
        return super()._via_basis(t, required)

    def _prefers_banded(self, t: Tensor) -> bool:
        """Whether ``"auto"`` contracts the banded rather than the dense basis at ``t``.

        Banded where the dense basis is too large to cache, and where it is cheaper. Measured
        against a prebuilt dense basis (benchmarks/bench_spline.py: order 4, 7 joints, float64,
        1 thread, forward + backward, AMD EPYC): the banded route costs about 70 us more per
        call at 101 samples and from there grows with ``d+1`` instead of ``m``. With ``m =
        2(d+1)`` (16 control points, septic) it is as fast at a 2.4e5-element dense basis (3000
        samples) and 1.05-1.2x faster at 8e5 (1e4 samples); with ``m = 64``, quintic, 3x faster
        at 3.2e5 (1000 samples) and as fast at 3.2e4 (101); with ``m < 2(d+1)`` slower (0.57x
        at ``m = d+1 = 8``, 0.85x at ``m = 12``, 1e4 samples).
        """
        dense = t.numel() * (t.order + 1 if isinstance(t, HyperTensor) else 1)
        dense *= self.control_points.shape[0]
        if dense > BASIS_CACHE.max_entry_elements:
            return True
        return self.control_points.shape[0] >= 2 * (self.degree + 1) and dense > BANDED_FROM

    def parameter_matrix(self) -> Tensor:
        """(m, n) the control points."""
        return self.control_points

    def _unit(self) -> BSpline:
        eye = torch.eye(self.control_points.shape[0], dtype=self.dtype, device=self.device)
        return BSpline(eye, self.degree, self._span, outside=self.outside, side=self.side)

    def _structure(self) -> tuple[Hashable, ...]:
        return (self.degree, self.control_points.shape[0], self.duration, self.side)
