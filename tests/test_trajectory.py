"""Trajectory families: hyper derivatives vs nested autograd / scipy, knots, rest-to-rest ends."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import BSpline as SciBSpline

import torch_hyper as th
from torch_hyper.robots import PAPER_DELTA
from torch_hyper.trajectory import (
    BSpline,
    Fourier,
    MinimumJerk,
    MinimumSnap,
    Polynomial,
    Sinusoid,
)

from ._refs import nested_derivatives

torch.set_default_dtype(torch.float64)


ORDERS = [1, 2, 3, 4, 5]


def _gen(seed):
    return torch.Generator().manual_seed(seed)


def _check_against(traj, ref, times, order, rtol=1e-10, atol=1e-10):
    """Hyper derivatives of ``traj`` at ``times`` vs nested autograd of the function ``ref``."""
    q = traj(th.variable(times, order))
    assert isinstance(q, th.HyperTensor) and q.order == order
    got = q.derivatives()  # (K+1, N, n)
    for i, t0 in enumerate(times):
        want = nested_derivatives(ref, t0, order)
        torch.testing.assert_close(got[:, i], want, rtol=rtol, atol=atol)


# --------------------------------------------------------------- each family vs autograd
@pytest.mark.parametrize("order", ORDERS)
def test_polynomial_derivatives_match_nested_autograd(order):
    c = torch.randn(6, 3, generator=_gen(1))
    traj = Polynomial(c, t_ref=0.3)
    times = torch.rand(4, generator=_gen(2)) * 3 - 1

    def ref(t):
        u = t - 0.3
        return sum(c[r] * u**r for r in range(6))

    _check_against(traj, ref, times, order)


@pytest.mark.parametrize("order", ORDERS)
def test_sinusoid_is_the_paper_motion(order):
    delta = torch.tensor(PAPER_DELTA)
    times = torch.rand(4, generator=_gen(3)) * 6
    _check_against(Sinusoid(delta), lambda t: delta * torch.sin(t) * torch.cos(t), times, order)


def test_sinusoid_closed_form_derivatives():
    # q = (delta/2) sin 2t  =>  q^(j) = (delta/2) 2^j sin(2t + j pi/2): amplitude delta 2^(j-1)
    delta = torch.tensor([0.5, -1.0, 2.0])
    t0 = 0.7 * math.pi
    q = Sinusoid(delta)(th.variable(torch.tensor(t0), 5))
    for j in range(6):
        want = delta / 2 * 2**j * math.sin(2 * t0 + j * math.pi / 2)
        torch.testing.assert_close(q.derivative(j), want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_fourier_derivatives_match_nested_autograd(order):
    g = _gen(4)
    a0, a, b = (
        torch.randn(2, generator=g),
        torch.randn(3, 2, generator=g),
        torch.randn(3, 2, generator=g),
    )
    period = 2.5
    traj = Fourier(a0, a, b, period)
    times = torch.rand(3, generator=g) * 5

    def ref(t):
        out = a0.clone()
        for k in range(1, 4):
            w = 2 * math.pi * k / period
            out = out + a[k - 1] * torch.cos(w * t) + b[k - 1] * torch.sin(w * t)
        return out

    _check_against(traj, ref, times, order)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("kind", ["jerk", "snap"])
def test_rest_to_rest_derivatives_match_nested_autograd(order, kind):
    g = _gen(5)
    q0, q1, T = torch.randn(4, generator=g), torch.randn(4, generator=g), 1.7
    cls = MinimumJerk if kind == "jerk" else MinimumSnap
    times = torch.rand(3, generator=g) * T

    def ref(t):
        s = t / T
        blend = (
            10 * s**3 - 15 * s**4 + 6 * s**5
            if kind == "jerk"
            else (35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7)
        )
        return q0 + (q1 - q0) * blend

    _check_against(cls(q0, q1, T), ref, times, order)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("degree", [3, 5, 7])
def test_bspline_derivatives_match_scipy(order, degree):
    g = _gen(10 + degree)
    cp, T = torch.randn(11, 3, generator=g), 2.5
    spl = BSpline(cp, degree, T)
    ref = SciBSpline(spl.knots.numpy(), cp.numpy(), degree)
    times = torch.rand(20, generator=g) * T
    q = spl(th.variable(times, order))
    for j in range(order + 1):
        want = ref.derivative(j)(times.numpy()) if j <= degree else np.zeros((20, 3))
        scale = max(1.0, float(np.abs(want).max()))
        np.testing.assert_allclose(q.derivative(j).numpy(), want, rtol=1e-11, atol=1e-12 * scale)


@pytest.mark.parametrize("order", [1, 5])
def test_bspline_derivatives_match_nested_autograd_of_its_plain_curve(order):
    cp = torch.randn(9, 2, generator=_gen(20))
    spl = BSpline(cp, 7, 3.0)
    times = torch.tensor([0.1, 1.3, 2.9])
    _check_against(spl, spl, times, order)


def test_bspline_primal_matches_scipy_all_degrees_and_ends():
    g = _gen(30)
    for degree in range(1, 9):
        for m in (degree + 1, degree + 3, 14):
            cp, T = torch.randn(m, 4, generator=g), 0.5 + 3 * float(torch.rand((), generator=g))
            spl = BSpline(cp, degree, T)
            knots = spl.knots
            ref = SciBSpline(knots.numpy(), cp.numpy(), degree)
            times = torch.cat([torch.rand(30, generator=g) * T, knots, torch.tensor([0.0, T])])
            np.testing.assert_allclose(spl(times).numpy(), ref(times.numpy()), rtol=0, atol=1e-12)
            # clamped: starts at the first control point, ends at the last
            torch.testing.assert_close(spl(torch.tensor(0.0)), cp[0], rtol=0, atol=1e-12)
            torch.testing.assert_close(spl(torch.tensor(T)), cp[-1], rtol=0, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(
    degree=st.integers(1, 9),
    extra=st.integers(0, 6),
    duration=st.floats(0.1, 20.0),
    seed=st.integers(0, 2**31 - 1),
    shape=st.sampled_from([(), (1,), (3, 1, 2)]),
)
def test_bspline_matches_scipy_property(degree, extra, duration, seed, shape):
    g = _gen(seed)
    cp = torch.randn(degree + 1 + extra, 2, generator=g)
    spl = BSpline(cp, degree, duration)
    ref = SciBSpline(spl.knots.numpy(), cp.numpy(), degree)
    t = torch.rand(shape, generator=g) * duration
    q = spl(th.variable(t, 3))
    assert q.shape == shape + (2,)
    for j in range(4):
        want = ref.derivative(j)(t.numpy()) if j <= degree else np.zeros(shape + (2,))
        scale = max(1.0, float(np.abs(want).max(initial=0.0)))
        np.testing.assert_allclose(q.derivative(j).numpy(), want, rtol=1e-9, atol=1e-10 * scale)


def test_bspline_knots_are_clamped_uniform():
    spl = BSpline(torch.zeros(9, 1), 3, 6.0)
    want = [0.0] * 4 + [1.0, 2.0, 3.0, 4.0, 5.0] + [6.0] * 4
    torch.testing.assert_close(spl.knots, torch.tensor(want))


@pytest.mark.parametrize("degree", [3, 5, 7])
def test_bspline_continuity_at_knots_and_jump_of_the_degree_th_derivative(degree):
    g = _gen(40 + degree)
    cp, T = torch.randn(12, 3, generator=g), 2.0
    right = BSpline(cp, degree, T, side="right")
    left = BSpline(cp, degree, T, side="left")
    knots = right.knots[degree + 1 : -degree - 1]  # interior knots
    ql = left(th.variable(knots, degree)).derivatives()
    qr = right(th.variable(knots, degree)).derivatives()
    for j in range(degree):  # C^(p-1): equal one-sided derivatives
        scale = float(qr[j].abs().max())
        torch.testing.assert_close(ql[j], qr[j], rtol=0, atol=1e-10 * max(scale, 1.0))
    # derivative p is piecewise constant: its jump equals scipy's, evaluated inside both pieces
    dp = SciBSpline(right.knots.numpy(), cp.numpy(), degree).derivative(degree)
    h = T / right.n_pieces
    jump_ref = dp(knots.numpy() + 0.5 * h) - dp(knots.numpy() - 0.5 * h)
    np.testing.assert_allclose((qr[degree] - ql[degree]).numpy(), jump_ref, rtol=1e-9, atol=1e-9)
    assert np.abs(jump_ref).min() > 1e-6  # a real jump: the test would see a smooth curve


def test_bspline_cubic_has_zero_snap_inside_pieces():
    spl = BSpline(torch.randn(8, 2, generator=_gen(50)), 3, 1.0)
    q = spl(th.variable(torch.tensor([0.13, 0.52, 0.91]), 4))
    assert torch.count_nonzero(q.derivative(4)) == 0
    assert torch.count_nonzero(q.derivative(3)) > 0


def test_bspline_batch_shapes_and_plain_time():
    cp = torch.randn(9, 3, generator=_gen(60))
    spl = BSpline(cp, 5, 2.0)
    t = torch.rand(3, 1, 2, generator=_gen(61)) * 2.0
    q = spl(th.variable(t, 4))
    assert q.shape == (3, 1, 2, 3)
    flat = spl(th.variable(t.reshape(-1), 4))
    torch.testing.assert_close(q.coeffs.reshape(5, -1, 3), flat.coeffs)
    plain = spl(t)
    assert not isinstance(plain, th.HyperTensor)
    torch.testing.assert_close(plain, q.primal)
    assert spl(th.variable(torch.tensor(1.0), 2)).shape == (3,)


def test_bspline_gradient_wrt_control_points_is_the_basis():
    # d q(t) / d P_i = N_(i,p)(t): the scipy basis function (control point e_i)
    m, p, T = 10, 7, 3.0
    cp = torch.randn(m, 2, generator=_gen(70)).requires_grad_(True)
    spl = BSpline(cp, p, T)
    t0 = 1.234
    q = spl(th.variable(torch.tensor(t0), 4))
    q.derivative(4)[1].backward()  # snap of joint 1
    knots = spl.knots.numpy()
    want = [SciBSpline(knots, np.eye(m)[i], p).derivative(4)(t0) for i in range(m)]
    np.testing.assert_allclose(cp.grad[:, 1].numpy(), want, rtol=1e-10, atol=1e-10)
    assert torch.count_nonzero(cp.grad[:, 0]) == 0


def test_hyper_time_not_a_seed_gives_the_chain_rule():
    # t = 2 s + e: d^j q(2 s)/ds^j = 2^j q^(j)(2 s)
    spl = BSpline(torch.randn(9, 2, generator=_gen(80)), 7, 4.0)
    s = th.variable(torch.tensor(0.8), 5)
    a = spl(2.0 * s).derivatives()
    b = spl(th.variable(torch.tensor(1.6), 5)).derivatives()
    scale = torch.tensor([2.0**j for j in range(6)]).reshape(6, 1)
    torch.testing.assert_close(a, b * scale, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------- outside [0, T] policies
def test_outside_policies():
    cp = torch.randn(8, 2, generator=_gen(90))
    with pytest.raises(ValueError, match="outside"):
        BSpline(cp, 3, 1.0)(torch.tensor([0.5, 1.2]))
    with pytest.raises(ValueError, match="outside"):
        BSpline(cp, 3, 1.0)(th.variable(torch.tensor(-0.1), 2))
    ext = BSpline(cp, 3, 1.0, outside="extrapolate")
    ref = SciBSpline(ext.knots.numpy(), cp.numpy(), 3, extrapolate=True)
    t = torch.tensor([-0.2, 1.3])
    np.testing.assert_allclose(ext(t).numpy(), ref(t.numpy()), rtol=1e-12, atol=1e-12)
    hold = BSpline(cp, 3, 1.0, outside="hold")(th.variable(torch.tensor([-0.5, 0.5, 1.5]), 3))
    torch.testing.assert_close(hold.primal[0], cp[0])
    torch.testing.assert_close(hold.primal[2], cp[-1])
    assert (
        torch.count_nonzero(hold.coeffs[1:, 0]) == 0
        and torch.count_nonzero(hold.coeffs[1:, 2]) == 0
    )
    assert torch.count_nonzero(hold.coeffs[1:, 1]) > 0


# ------------------------------------------------------------------- rest-to-rest profiles
@pytest.mark.parametrize("kind", ["jerk", "snap"])
def test_rest_to_rest_boundary_conditions_exact(kind):
    g = _gen(100)
    q0, q1, T = torch.randn(7, generator=g), torch.randn(7, generator=g), 2.3
    cls, rest = (MinimumJerk, 2) if kind == "jerk" else (MinimumSnap, 3)
    traj = cls(q0, q1, T)
    ends = traj(th.variable(torch.tensor([0.0, T]), rest + 1)).derivatives()
    torch.testing.assert_close(ends[0, 0], q0, rtol=0, atol=1e-15)
    torch.testing.assert_close(ends[0, 1], q1, rtol=0, atol=1e-14)
    for j in range(1, rest + 1):
        torch.testing.assert_close(ends[j], torch.zeros_like(ends[j]), rtol=0, atol=1e-12)
    # the next derivative is the first free one, known in closed form:
    # jerk at the ends of min-jerk is 60 dq / T^3; snap at the ends of min-snap is +-840 dq / T^4
    first = 60.0 / T**3 if kind == "jerk" else 840.0 / T**4
    sign = 1.0 if kind == "jerk" else -1.0
    torch.testing.assert_close(ends[rest + 1, 0], first * (q1 - q0), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(ends[rest + 1, 1], sign * first * (q1 - q0), rtol=1e-12, atol=1e-12)


def test_rest_to_rest_hold_is_at_rest_outside():
    q0, q1 = torch.zeros(2), torch.ones(2)
    traj = MinimumSnap(q0, q1, 1.0, outside="hold")
    q = traj(th.variable(torch.tensor([-1.0, 2.0]), 4))
    torch.testing.assert_close(q.primal, torch.stack([q0, q1]))
    assert torch.count_nonzero(q.coeffs[1:]) == 0


def test_rest_to_rest_gradient_wrt_endpoints():
    q0 = torch.zeros(3, requires_grad=True)
    q1 = torch.ones(3, requires_grad=True)
    q = MinimumJerk(q0, q1, 2.0)(th.variable(torch.tensor(0.5), 3))
    q.derivative(1).sum().backward()
    s_dot = (30 * 0.25**2 - 60 * 0.25**3 + 30 * 0.25**4) / 2.0  # ds/dt at t/T = 0.25
    torch.testing.assert_close(q1.grad, torch.full((3,), s_dot))
    torch.testing.assert_close(q0.grad, torch.full((3,), -s_dot))


# ------------------------------------------------------------------------ input checking
def test_validation_errors():
    cp = torch.zeros(5, 2)
    with pytest.raises(ValueError, match="at least 8 control points"):
        BSpline(cp, 7, 1.0)
    with pytest.raises(ValueError, match="2-d"):
        BSpline(torch.zeros(5), 3, 1.0)
    with pytest.raises(ValueError, match="degree"):
        BSpline(cp, 0, 1.0)
    with pytest.raises(ValueError, match="duration"):
        BSpline(cp, 3, -1.0)
    with pytest.raises(ValueError, match="outside"):
        BSpline(cp, 3, 1.0, outside="wrap")
    with pytest.raises(TypeError, match="HyperTensor"):
        BSpline(th.constant(cp, 2), 3, 1.0)
    with pytest.raises(ValueError, match="finite"):
        BSpline(torch.full((5, 2), float("nan")), 3, 1.0)
    with pytest.raises(ValueError, match="shape"):
        MinimumJerk(torch.zeros(3), torch.zeros(4), 1.0)
    with pytest.raises(ValueError, match="shape"):
        Fourier(torch.zeros(2), torch.zeros(3, 2), torch.zeros(2, 2), 1.0)
    with pytest.raises(ValueError, match="2-d"):
        Polynomial(torch.zeros(3))
