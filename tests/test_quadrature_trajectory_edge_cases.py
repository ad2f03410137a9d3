"""Edge cases of the time quadrature (Simpson's grid check, ``reduction="mean"``) and of the
trajectory families' dtypes, against hand computations, closed forms and scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.interpolate import BSpline as ScipyBSpline

import torch_hyper as th
from torch_hyper import losses
from torch_hyper._quadrature import reduce_samples, sample_weights
from torch_hyper.trajectory import BASIS_CACHE, BSpline, Fourier

F32 = torch.float32  # explicit everywhere: the suite's default dtype is float64 (conftest)

# ------------------------------------------------------------- Simpson's uniform-grid check


def _trapezoid_by_hand(t: list[float], f: list[float]) -> float:
    return sum(0.5 * (t[i + 1] - t[i]) * (f[i] + f[i + 1]) for i in range(len(t) - 1))


@pytest.mark.parametrize("scale", [1e-9, 1.0, 1e9], ids=["ns", "s", "Gs"])
def test_simpson_refuses_a_nonuniform_grid_at_any_scale(scale):
    """Finding: steps of 1 and 2 ns passed the check (allclose's absolute 1e-8 exceeds every
    step) and Simpson with the mean step returned 61.3e-27 for int_0^6ns t^2 dt = 72e-27.
    Expected: the same refusal as for the grid in seconds; trapezoid still gives the hand
    value."""
    t = [v * scale for v in (0.0, 1.0, 3.0, 4.0, 6.0)]
    times = torch.tensor(t, dtype=torch.float64)
    values = times**2
    with pytest.raises(ValueError, match="needs a uniform grid; use 'trapezoid'"):
        losses.time_integral(values, times, rule="simpson")
    with pytest.raises(ValueError, match="needs a uniform grid"):
        sample_weights(torch.Size([5]), "simpson", times, None, 0, torch.float64, times.device)
    x = th.variable(times, 1).unsqueeze(-1)  # (5, 1): the fused penalty checks the grid too
    with pytest.raises(ValueError, match="needs a uniform grid"):
        losses.derivative_penalty(x, 1, reduction="simpson", times=times)
    want = _trapezoid_by_hand(t, [v * v for v in t])
    got = float(losses.time_integral(values, times, rule="trapezoid"))
    assert math.isclose(got, want, rel_tol=1e-12)


@pytest.mark.parametrize(
    "times,integrand,want,rtol",
    [
        # int_0^8ns t^3 dt = (8e-9)^4 / 4; Simpson is exact for cubics
        (torch.arange(9, dtype=torch.float64) * 1e-9, lambda t: t**3, (8e-9) ** 4 / 4, 1e-12),
        # epoch stamps (1.7e9 s) on a 10 ms grid: steps differ by the stamps' rounding
        # (~2.4e-7 s), which the old absolute 1e-8 refused; int_0^1 s^3 ds = 1/4
        (
            1.7e9 + torch.arange(101, dtype=torch.float64) * 0.01,
            lambda t: (torch.arange(101, dtype=torch.float64) * 0.01) ** 3,
            0.25,
            1e-5,
        ),
        # a float32 linspace: steps off by a few float32 ulps; int_0^2 cos = sin 2
        (torch.linspace(0.0, 2.0, 101, dtype=F32), torch.cos, math.sin(2.0), 1e-5),
        (torch.linspace(0.0, 2.0, 100001, dtype=F32), torch.cos, math.sin(2.0), 1e-4),
        # float32 stamps with float64 values: judged at the stamps' precision
        (
            torch.linspace(0.0, 2.0, 101, dtype=F32),
            lambda t: torch.cos(t.double()),
            math.sin(2.0),
            1e-5,
        ),
    ],
    ids=["ns-uniform", "epoch-10ms", "f32-linspace", "f32-linspace-1e5", "f32-times-f64"],
)
def test_simpson_accepts_uniform_grids_at_their_own_scale(times, integrand, want, rtol):
    values = integrand(times)
    got = float(losses.time_integral(values, times, rule="simpson"))
    assert math.isclose(got, want, rel_tol=rtol), (got, want)


# ------------------------------------------------------------------------ reduction="mean"


def test_mean_reduction_is_the_plain_sample_mean_and_refuses_a_time_grid():
    """``"mean"`` averages samples: with dt or times it silently ignored them (a mean where an
    integral was meant, off by the duration). Expected: an error naming both ways out; without
    a grid the hand mean; trapezoid with dt the hand integral."""
    t = [0.0, 0.1, 0.3, 0.6]
    times = torch.tensor(t, dtype=torch.float64)
    x = (th.variable(times, 2) ** 2).unsqueeze(-1)  # (4, 1) samples; derivative 1: 2 t
    per = [(2.0 * v) ** 2 for v in t]
    for grad in (False, True):  # constant coefficients and the fused autograd node
        xi = th.HyperTensor.from_coeffs(x.coeffs.detach().clone().requires_grad_(grad))
        mean = losses.derivative_penalty(xi, 1)
        assert math.isclose(float(mean.detach()), sum(per) / len(per), rel_tol=1e-14)
        for grid in ({"dt": 0.1}, {"times": times}):
            with pytest.raises(ValueError, match="reduction='mean' averages over the samples"):
                losses.derivative_penalty(xi, 1, **grid)
            with pytest.raises(ValueError, match="pass reduction='trapezoid' or 'simpson'"):
                losses.derivative_penalty(xi, 1, reduction="mean", **grid)
        trap = losses.derivative_penalty(xi, 1, reduction="trapezoid", times=times)
        assert math.isclose(float(trap.detach()), _trapezoid_by_hand(t, per), rel_tol=1e-14)
    point = th.variable(times, 2).unsqueeze(-1) * torch.ones(3, dtype=torch.float64)
    with pytest.raises(ValueError, match="reduction='mean'"):
        losses.motion_penalty(point, 1, dt=0.1)
    with pytest.raises(ValueError, match="got dt=0.1"):
        reduce_samples(times, "mean", None, 0.1, 0)


# ----------------------------------------------------------------- trajectories and dtypes


def _scipy_coeffs(spl: BSpline, t: np.ndarray, order: int) -> np.ndarray:
    """(K+1, T, n) Taylor coefficients by scipy on the exact (float64) knot vector."""
    p, L, T = spl.degree, spl.n_pieces, spl.duration
    knots = np.r_[[0.0] * (p + 1), np.arange(1, L) * T / L, [T] * (p + 1)]
    ref = ScipyBSpline(knots, spl.control_points.detach().double().numpy(), p)
    zero = np.zeros((len(t), spl.dof))
    return np.stack(
        [ref(t, nu=j) / math.factorial(j) if j <= p else zero for j in range(order + 1)]
    )


@pytest.mark.parametrize(
    "n_times,method",
    [(37, "auto"), (37, "basis"), (37, "hyper"), (40001, "auto"), (40001, "hyper")],
    ids=["dense-auto", "dense-basis", "hyper", "banded-auto", "hyper-large"],
)
def test_float32_bspline_at_float64_times_is_float64_accurate(n_times, method):
    """Finding: float32 control points at float64 times returned float64 values with float32
    accuracy (3e-8 relative against scipy): the exact rational piece matrix (and the knots
    that select the piece) were rounded to float32 first. Expected: float64 accuracy, as
    torch's type promotion gives for the same polynomial."""
    torch.manual_seed(0)
    cp = torch.randn(30, 3, dtype=F32)  # float32 values, exactly representable in float64
    spl = BSpline(cp, 5, 3.0)
    times = torch.linspace(0.0, 3.0, n_times, dtype=torch.float64)
    q = spl(th.variable(times, 4), method=method)
    assert q.dtype == torch.float64
    want = _scipy_coeffs(spl, times.numpy(), 4)
    err = np.abs(q.coeffs.numpy() - want).max(axis=(1, 2)) / np.abs(want).max(axis=(1, 2))
    assert err.max() <= 1e-12, err


def test_fourier_float32_coefficients_at_float64_times():
    """Finding: a float32 Fourier series at float64 times raised ``RuntimeError: expected
    scalar type Double but found Float`` (a matrix product of mixed dtypes). Expected: the
    float64 closed form, value and derivatives."""
    torch.manual_seed(1)
    a0, a, b = (torch.randn(*s, dtype=F32) for s in ((2,), (3, 2), (3, 2)))
    period = 0.7
    fourier = Fourier(a0, a, b, period)
    times = torch.linspace(0.0, 50.0, 9, dtype=torch.float64)
    w = 2 * math.pi / period * np.arange(1, 4)[:, None]  # (H, 1)
    tn = times.numpy()[:, None, None]
    an, bn = a.double().numpy(), b.double().numpy()
    for method in ("auto", "hyper"):
        q = fourier(th.variable(times, 3), method=method)
        assert q.dtype == torch.float64
        for j in range(4):
            # d^j/dt^j cos(w t) = w^j cos(w t + j pi/2), likewise sin
            c = (w**j * np.cos(w * tn + j * math.pi / 2) * an).sum(1)
            s = (w**j * np.sin(w * tn + j * math.pi / 2) * bn).sum(1)
            want = (c + s + (a0.double().numpy() if j == 0 else 0.0)) / math.factorial(j)
            scale = np.abs(want).max()
            assert np.abs(q.coeffs[j].numpy() - want).max() <= 1e-12 * scale, (method, j)


@pytest.mark.parametrize("degree,m", [(1, 2), (3, 4), (5, 12), (7, 16), (9, 10)])
def test_bspline_orders_above_the_degree_are_exactly_zero(degree, m):
    """Derivatives above the degree are exactly 0 on every route (not rounding noise), and
    the ones up to it match scipy, on a grid with every interior knot and the ends."""
    torch.manual_seed(degree)
    spl = BSpline(torch.randn(m, 2, dtype=torch.float64), degree, 2.5)
    times = torch.cat([torch.linspace(0.0, 2.5, 31, dtype=torch.float64), spl.knots])
    order = degree + 3
    want = _scipy_coeffs(spl, times.numpy(), order)
    for method in ("auto", "basis", "hyper"):
        q = spl(th.variable(times, order), method=method).coeffs
        assert torch.equal(q[degree + 1 :], torch.zeros_like(q[degree + 1 :])), method
        err = np.abs(q[: degree + 1].numpy() - want[: degree + 1]).max()
        assert err <= 1e-12 * np.abs(want).max(), (method, err)


def test_basis_cache_follows_times_mutated_in_place_and_equal_copies():
    """The cached basis is keyed on the time values: a grid scaled in place, an equal copy
    and the same values in float32 each give scipy's values (no stale basis)."""
    BASIS_CACHE.clear()
    torch.manual_seed(2)
    spl = BSpline(torch.randn(16, 2, dtype=torch.float64), 7, 4.0)
    times = torch.linspace(0.0, 4.0, 21, dtype=torch.float64)
    for grid in (times, None, None, None):
        if grid is None:
            times.mul_(0.5)  # in place: same tensor object, new values
            grid = times
        q = spl(th.variable(grid, 4)).coeffs
        want = _scipy_coeffs(spl, grid.numpy(), 4)
        assert np.abs(q.numpy() - want).max() <= 1e-12 * np.abs(want).max()
        copy = spl(th.variable(grid.clone(), 4)).coeffs
        assert torch.equal(copy, q)
    f32 = times.to(F32)
    q32 = spl(th.variable(f32, 4)).coeffs  # float32 times promoted to the float64 spline's
    want = _scipy_coeffs(spl, f32.double().numpy(), 4)
    assert np.abs(q32.numpy() - want).max() <= 1e-12 * np.abs(want).max()


def test_torque_penalties_refuse_a_time_grid_with_the_mean():
    """The dynamics penalties share the rule: ``"mean"`` with dt or times is an error (it
    ignored them), the hand mean without, the hand trapezoid with ``"trapezoid"``."""
    from torch_hyper.dynamics import torque_limit_penalty

    t = [0.0, 0.1, 0.3, 0.6]
    tau = torch.tensor([[3.0], [-1.0], [4.0], [0.5]], dtype=torch.float64)
    per = [max(abs(v) / 2.0 - 1.0, 0.0) ** 2 for v in (3.0, -1.0, 4.0, 0.5)]
    mean = torque_limit_penalty(tau, 2.0)
    assert math.isclose(float(mean), sum(per) / 4, rel_tol=1e-14)
    with pytest.raises(ValueError, match="reduction='mean' averages over the samples"):
        torque_limit_penalty(tau, 2.0, dt=0.1)
    times = torch.tensor(t, dtype=torch.float64)
    with pytest.raises(ValueError, match="got times"):
        torque_limit_penalty(tau, 2.0, times=times)
    trap = torque_limit_penalty(tau, 2.0, reduction="trapezoid", times=times)
    assert math.isclose(float(trap), _trapezoid_by_hand(t, per), rel_tol=1e-14)
