"""Joint derivatives from samples: the interpolating spline of ``torch-hyper profile``.

The fit is ``scipy.interpolate.make_interp_spline(t, q, k=degree)`` (odd degree >= 5,
not-a-knot end conditions) on the uniform grid ``t_i = i dt``; the derivatives at the samples
are exact derivatives of that spline (``BSpline(t, nu=j)``).

Long trajectories are fitted in windows along T, so memory does not grow with T. The
interpolant's dependence on a sample decays geometrically with the distance to it: by the factor
``lam`` per sample, the root of the degree's Euler-Frobenius polynomial inside the unit circle
(0.43 for degree 5, de Boor, *A Practical Guide to Splines*, ch. XIII). A window therefore fits
``margin`` extra samples on each side, with ``lam**margin <= 1e-20``, and keeps only its
interior: the result differs from the fit of the whole trajectory far below float64 rounding
(``tests/test_profile.py`` checks it against scipy's global fit).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from .._checks import check_int

__all__ = ["InterpolatingSpline", "ORDER"]

#: highest joint derivative the profile needs (snap)
ORDER = 4
# window margins make the neglected dependence at most this (relative to the data's size)
_DECAY_TARGET = 1e-20


@functools.lru_cache(maxsize=16)
def _decay_margin(degree: int) -> int:
    """Samples of margin with ``lam**margin <= 1e-20`` (see the module docstring)."""
    from scipy.interpolate import BSpline

    # values of the cardinal B-spline of this degree at its interior integer knots: the rows of
    # the (Toeplitz) interior collocation matrix
    values = BSpline.basis_element(np.arange(degree + 2, dtype=np.float64))(
        np.arange(1, degree + 1, dtype=np.float64)
    )
    roots = np.abs(np.roots(values))
    lam = float(roots[roots < 1.0].max())
    return int(math.ceil(math.log(_DECAY_TARGET) / math.log(lam))) + degree


class InterpolatingSpline:
    """Interpolating B-spline of odd degree on a uniform grid, not-a-knot end conditions.

    The spline of ``scipy.interpolate.make_interp_spline(t, y, k=degree)`` for ``t_i = i dt``,
    i = 0..T-1. Its error for a smooth signal decreases like ``dt^(p + 1 - j)`` for derivative
    j (``dt^2`` for snap with a quintic), largest in the first and last few samples (one-sided
    ends). Rounding: derivative j carries an absolute error of roughly
    ``1e-16 max|q| / dt^j`` (float64): about ``1e-4 max|q|`` per s^4 for snap at dt = 1 ms.

    Args:
        num_samples: T >= degree + 1.
        dt: sample step (> 0, finite).
        degree: odd spline degree >= 5 (a snap needs degree >= 5 to be non-trivial).

    Raises:
        ValueError: bad arguments.
    """

    def __init__(self, num_samples: int, dt: float, degree: int = 5) -> None:
        if isinstance(degree, bool) or not isinstance(degree, int) or degree < 5 or degree % 2 == 0:
            raise ValueError(f"spline degree must be an odd integer >= 5, got {degree!r}")
        if not isinstance(num_samples, int) or num_samples < degree + 1:
            raise ValueError(
                f"a degree-{degree} interpolating spline needs at least {degree + 1} samples per "
                f"trajectory, got {num_samples}"
            )
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        self.num_samples, self.dt, self.degree = num_samples, float(dt), degree

    @property
    def margin(self) -> int:
        """Extra samples a window fits on each side (see the module docstring)."""
        return _decay_margin(self.degree)

    def window(self, s0: int, s1: int) -> tuple[int, int]:
        """The samples ``[w0, w1)`` to fit for derivatives at samples ``[s0, s1)``."""
        m = self.margin
        return max(0, s0 - m), min(self.num_samples, s1 + m)

    def derivatives(self, y: np.ndarray, order: int = ORDER) -> np.ndarray:
        """Value and derivatives 1..order of the interpolant of all T samples, at the samples.

        Args:
            y: (T, M) samples, one column per signal (computed in float64).
            order: highest derivative (<= degree).

        Returns:
            (order + 1, T, M) float64: slot j is the j-th time derivative (not a Taylor
            coefficient).
        """
        return self.window_derivatives(y, 0, 0, self.num_samples, order)

    def window_derivatives(
        self, y: np.ndarray, w0: int, s0: int, s1: int, order: int = ORDER
    ) -> np.ndarray:
        """Derivatives at samples ``[s0, s1)`` from the fit of the window ``y`` = samples
        ``[w0, w0 + len(y))`` (as given by :meth:`window`; the whole range gives the global fit).

        Args:
            y: (W, M) samples ``w0 .. w0 + W - 1``.
            w0: index of the window's first sample.
            s0: first sample wanted (``w0 <= s0``).
            s1: one past the last sample wanted (``s1 <= w0 + W``).
            order: highest derivative (<= degree).

        Returns:
            (order + 1, s1 - s0, M) float64 derivatives (slot 0: the samples themselves).
        """
        from scipy.interpolate import make_interp_spline

        check_int("order", order, 0, self.degree)
        y = np.asarray(y, dtype=np.float64)
        if y.ndim != 2 or y.shape[0] < self.degree + 1:
            raise ValueError(f"y must have shape (W >= {self.degree + 1}, M), got {y.shape}")
        w1 = w0 + y.shape[0]
        if not (0 <= w0 <= s0 <= s1 <= w1 <= self.num_samples):
            raise ValueError(f"samples [{s0}, {s1}) are not inside the window [{w0}, {w1})")
        # times as i * dt exactly (not a cumulative sum), so every window sees the same grid
        x = np.arange(w0, w1, dtype=np.float64) * self.dt
        spline = make_interp_spline(x, y, k=self.degree)
        xs = x[s0 - w0 : s1 - w0]
        out = np.empty((order + 1, s1 - s0, y.shape[1]))
        out[0] = y[s0 - w0 : s1 - w0]  # the spline interpolates: s(t_i) = y_i
        for j in range(1, order + 1):
            out[j] = spline(xs, nu=j)
        return out

    def describe(self) -> dict[str, Any]:
        """The fit, for the output: method, degree, end conditions, dt, samples."""
        return {
            "method": "interpolating B-spline",
            "degree": self.degree,
            "end_conditions": "not-a-knot",
            "dt": self.dt,
            "samples": self.num_samples,
            "note": "derivatives are exact derivatives of the fitted spline "
            "(scipy.interpolate.make_interp_spline(t, q, k=degree))",
        }
