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

from ._refs import compiled_matches_eager, nested_derivatives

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


# ------------------------------------------------------- basis contraction vs hyper arithmetic
def _families(seed, dtype=torch.float64):
    """One trajectory of every linear family, all policies that change the basis."""
    g = _gen(seed)

    def r(*s):
        return torch.randn(*s, generator=g, dtype=dtype)

    T = 1.7
    return {
        "polynomial": Polynomial(r(6, 3), t_ref=0.3),
        "bspline3": BSpline(r(9, 3), 3, T),
        "bspline7_left": BSpline(r(12, 3), 7, T, side="left"),
        "bspline5_extrapolate": BSpline(r(10, 3), 5, T, outside="extrapolate"),
        "bspline7_hold": BSpline(r(11, 3), 7, T, outside="hold"),
        "sinusoid": Sinusoid(r(3)),
        "fourier": Fourier(r(3), r(4, 3), r(4, 3), 2.3),
        "minimum_jerk_hold": MinimumJerk(r(3), r(3), T, outside="hold"),
        "minimum_snap": MinimumSnap(r(3), r(3), T, outside="extrapolate"),
    }


def _grid(traj, n=23):
    """Times inside [0, T] including knots and both ends, plus outside ones where allowed."""
    T = traj.duration or 2.0
    t = torch.linspace(0.0, T, n)
    if isinstance(traj, BSpline):
        t = torch.cat([t, traj.knots])
    if traj.duration is None or traj.outside != "raise":
        t = torch.cat([t, torch.tensor([-0.4, T + 0.3])])
    return t


@pytest.mark.parametrize("order", [1, 2, 4, 6, 9])
@pytest.mark.parametrize("name", list(_families(0)))
def test_basis_route_equals_hyper_arithmetic(name, order):
    traj = _families(1)[name]
    times = _grid(traj)
    t = th.variable(times, order)
    fast = traj(t, method="basis")
    ref = traj(t, method="hyper")
    assert isinstance(fast, th.HyperTensor) and fast.order == order
    scale = 1.0 + ref.coeffs.abs().amax(dim=(1, 2), keepdim=True)
    torch.testing.assert_close(fast.coeffs / scale, ref.coeffs / scale, rtol=0, atol=1e-13)
    torch.testing.assert_close(traj(t).coeffs, fast.coeffs, rtol=0, atol=0)  # "auto": basis
    # plain time, any batch shape
    tb = times[:12].reshape(3, 1, 4)
    torch.testing.assert_close(
        traj(tb, method="basis"), traj(tb, method="hyper"), rtol=1e-12, atol=1e-12
    )
    # basis(t) @ parameter_matrix() is the trajectory
    torch.testing.assert_close(traj.basis(t) @ traj.parameter_matrix(), fast.coeffs, rtol=0, atol=0)


@pytest.mark.parametrize("order", [1, 4, 8])
@pytest.mark.parametrize("degree", [1, 3, 5, 7, 9])
def test_basis_route_bspline_matches_scipy(order, degree):
    g = _gen(200 + degree)
    cp, T = torch.randn(14, 2, generator=g), 3.1
    spl = BSpline(cp, degree, T)
    ref = SciBSpline(spl.knots.numpy(), cp.numpy(), degree)
    times = torch.cat([torch.rand(25, generator=g) * T, spl.knots])
    for method in ("basis", "hyper"):
        q = spl(th.variable(times, order), method=method)
        for j in range(order + 1):
            want = ref.derivative(j)(times.numpy()) if j <= degree else np.zeros((len(times), 2))
            scale = max(1.0, float(np.abs(want).max()))
            np.testing.assert_allclose(
                q.derivative(j).numpy(), want, rtol=1e-11, atol=1e-12 * scale
            )


def test_basis_route_gradients_equal_the_hyper_route():
    g = _gen(210)
    times = torch.linspace(0.0, 1.7, 17)
    w = torch.randn(5, 17, 3, generator=g)
    for name, traj in _families(211).items():
        params = {k: v for k, v in vars(traj).items() if isinstance(v, torch.Tensor)}
        leaves = {k: v.clone().requires_grad_(True) for k, v in params.items()}
        for k, v in leaves.items():
            setattr(traj, k, v)
        grads = {}
        for method in ("basis", "hyper"):
            q = traj(th.variable(times, 4), method=method)
            grads[method] = torch.autograd.grad((q.coeffs * w).sum(), list(leaves.values()))
        for a, b in zip(grads["basis"], grads["hyper"]):
            torch.testing.assert_close(a, b, rtol=1e-11, atol=1e-11, msg=name)
            assert a.abs().max() > 0


def test_basis_cache_keys_on_time_values_order_and_structure():
    from torch_hyper.trajectory import BASIS_CACHE

    BASIS_CACHE.clear()
    g = _gen(220)
    cp = torch.randn(10, 2, generator=g)
    times = torch.linspace(0.0, 1.0, 11)
    spl = BSpline(cp, 5, 1.0)
    a = spl(th.variable(times, 4))
    n0, m0 = len(BASIS_CACHE), BASIS_CACHE.misses
    spl(th.variable(times.clone(), 4))  # equal values, another tensor: a hit
    assert (len(BASIS_CACHE), BASIS_CACHE.misses) == (n0, m0)
    # new times: a new basis, and the right values (against scipy)
    ref = SciBSpline(spl.knots.numpy(), cp.numpy(), 5)
    other = torch.linspace(0.05, 0.95, 11)
    b = spl(th.variable(other, 4))
    np.testing.assert_allclose(
        b.derivative(3).numpy(), ref.derivative(3)(other.numpy()), rtol=1e-10
    )
    assert BASIS_CACHE.misses == m0 + 1
    # times changed in place: the stored copy does not follow, the new values are used
    t = th.variable(times.clone(), 4)
    t.coeffs[0, 3] = 0.123
    c = spl(t)
    np.testing.assert_allclose(c.primal[3].numpy(), ref(0.123), rtol=1e-12)
    torch.testing.assert_close(c.primal[4:], a.primal[4:])
    # another order, dtype, structure: each its own basis, each correct
    torch.testing.assert_close(spl(th.variable(times, 2)).coeffs, a.coeffs[:3])
    a32 = BSpline(cp.float(), 5, 1.0)(th.variable(times.float(), 4))
    torch.testing.assert_close(a32.coeffs, a.coeffs.float(), rtol=1e-5, atol=1e-5)
    assert a32.dtype == torch.float32
    for changed in (BSpline(cp, 5, 1.5), BSpline(cp, 4, 1.0), BSpline(cp[:9], 5, 1.0),
                    BSpline(cp, 5, 1.0, side="left")):  # fmt: skip
        want = changed(th.variable(times, 4), method="hyper")
        got = changed(th.variable(times, 4)).coeffs
        torch.testing.assert_close(got, want.coeffs, rtol=1e-12, atol=1e-12)
    # plain and hyper times with the same values do not share an entry: a plain (5, 11) grid
    # holding exactly the coefficients of the hyper time above
    tc = th.variable(times, 4).coeffs.clamp(0.0, 1.0)
    plain = spl(tc)
    np.testing.assert_allclose(plain.numpy(), ref(tc.numpy()), rtol=1e-12, atol=1e-12)
    assert plain.shape == (5, 11, 2)


def test_overriding_the_evaluation_drops_the_basis():
    class Doubled(BSpline):
        def _evaluate(self, t):
            return 2.0 * super()._evaluate(t)

    cp = torch.randn(9, 2, generator=_gen(225))
    t = th.variable(torch.linspace(0.0, 1.0, 5), 3)
    got = Doubled(cp, 5, 1.0)(t)
    torch.testing.assert_close(got.coeffs, 2.0 * BSpline(cp, 5, 1.0)(t).coeffs)
    with pytest.raises(NotImplementedError, match="method='hyper'"):
        Doubled(cp, 5, 1.0)(t, method="basis")


def test_basis_cache_is_bounded():
    from torch_hyper.trajectory._basis import BasisCache

    cache = BasisCache(max_entries=3, max_entry_elements=100, max_total_elements=150)
    built = []

    def build(n):
        def f():
            built.append(n)
            return torch.zeros(n)

        return f

    for i in range(5):
        cache.get("k", torch.tensor([float(i)]), build(10))
    assert len(cache) == 3
    cache.get("k", torch.tensor([0.0]), build(10))  # evicted: rebuilt
    assert built == [10] * 6
    cache.get("k", torch.tensor([9.0]), build(200))  # too large to keep
    assert len(cache) == 3
    for i in range(3):
        cache.get("k", torch.tensor([10.0 + i]), build(60))  # total bound: 2 x 61 elements
    assert len(cache) == 2


def test_time_that_is_differentiated_takes_the_hyper_route():
    """d q / d t0 through hyper time: the basis depends on t, so it must not be a constant."""
    g = _gen(230)
    cp, T = torch.randn(10, 2, generator=g), 2.0
    spl = BSpline(cp, 5, T)
    t0 = torch.tensor([0.3, 1.1, 1.7], requires_grad=True)
    q = spl(th.variable(t0, 3))
    (d,) = torch.autograd.grad(q.derivative(2).sum(), t0)
    ref = SciBSpline(spl.knots.numpy(), cp.numpy(), 5).derivative(3)(t0.detach().numpy())
    np.testing.assert_allclose(d.numpy(), ref.sum(-1), rtol=1e-10)
    with pytest.raises(ValueError, match="constant time"):
        spl(th.variable(t0, 3), method="basis")
    # torch.func on the time: nested jvp of the plain curve equals scipy's derivative
    tt = t0.detach()
    f = torch.func.jvp(spl, (tt,), (torch.ones_like(tt),))[1]
    np.testing.assert_allclose(
        f.numpy(), SciBSpline(spl.knots.numpy(), cp.numpy(), 5).derivative(1)(tt.numpy())
    )


def test_basis_route_under_torch_func_grad_vmap_and_inference_mode():
    times = torch.linspace(0.0, 2.0, 9)
    cps = torch.randn(3, 10, 2, generator=_gen(240))
    w = torch.randn(5, 9, 2, generator=_gen(241))

    def loss(cp):
        return (BSpline(cp, 7, 2.0).sample(times, 4).coeffs * w).sum()

    loop = []
    for c in cps:
        leaf = c.clone().requires_grad_(True)
        loop.append(torch.autograd.grad(loss(leaf), leaf)[0])
    # the gradient of a contraction is the transposed basis, independent of the control points
    basis = BSpline(cps[0], 7, 2.0).basis(th.variable(times, 4))
    torch.testing.assert_close(loop[0], torch.einsum("ktm,ktn->mn", basis, w))
    torch.testing.assert_close(torch.func.grad(loss)(cps[1]), loop[1])
    torch.testing.assert_close(torch.func.vmap(torch.func.grad(loss))(cps), torch.stack(loop))
    values = torch.func.vmap(lambda c: BSpline(c, 7, 2.0).sample(times, 4).coeffs)(cps)
    torch.testing.assert_close(values[2], BSpline(cps[2], 7, 2.0).sample(times, 4).coeffs)
    with torch.inference_mode():
        q = BSpline(cps[0], 7, 2.0).sample(times, 4)
    torch.testing.assert_close(q.coeffs, BSpline(cps[0], 7, 2.0).sample(times, 4).coeffs)


def test_basis_route_under_torch_compile_matches_eager():
    """The cache lookup runs eagerly (graph break); the contraction and the loss compile."""
    times = torch.linspace(0.0, 2.0, 9)
    cp = torch.randn(10, 2, generator=_gen(250))
    w = torch.randn(5, 9, 2, generator=_gen(251))

    def f(c):
        return (BSpline(c, 7, 2.0).sample(times, 4).coeffs * w).square().sum()

    compiled_matches_eager(f, cp)


def test_trajectory_without_a_basis_uses_hyper_arithmetic():
    class Cubic(th.trajectory.Trajectory):
        dof, dtype, device = 1, torch.float64, torch.device("cpu")

        def _evaluate(self, t):
            return (t**3).unsqueeze(-1)

    q = Cubic()(th.variable(torch.tensor([0.5]), 3))
    torch.testing.assert_close(q.derivatives()[:, 0, 0], torch.tensor([0.125, 0.75, 3.0, 6.0]))
    with pytest.raises(NotImplementedError, match="method='hyper'"):
        Cubic()(th.variable(torch.tensor([0.5]), 3), method="basis")
    with pytest.raises(ValueError, match="method"):
        Cubic()(0.5, method="fast")


def test_parameters_follow_inputs_not_the_default_dtype():
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float32)
    try:
        # Python numbers carry float64 precision: they stay float64 whatever the default
        assert Sinusoid([0.5, 1.0]).dtype == torch.float64
        assert BSpline([[0.0], [1.0], [2.0], [3.0]], 3, 1.0).dtype == torch.float64
        spl = BSpline(torch.zeros(5, 2, dtype=torch.float32), 3, 1.0)
        assert spl(0.5).dtype == torch.float32 and spl.knots.dtype == torch.float32
        mj = MinimumJerk(
            torch.zeros(2, dtype=torch.float32), torch.ones(2, dtype=torch.float64), 1.0
        )
        assert mj(th.variable(torch.tensor([0.5], dtype=torch.float64), 2)).dtype == torch.float64
        q = Fourier(torch.zeros(2), torch.ones(1, 2), torch.ones(1, 2), 1.0).sample([0.1], 2)
        assert q.dtype == torch.float32
    finally:
        torch.set_default_dtype(previous)


@pytest.mark.parametrize("family", ["bspline", "minimum_jerk"])
def test_vmap_over_times_follows_the_outside_policy(family):
    """Under torch.func.vmap the outside policy is decided on each batched time like any
    other: "hold" equals a loop (times outside included), "raise" raises naming the time, and
    "raise" with every time inside evaluates (not data-dependent control flow)."""
    cp = torch.randn(10, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(5))

    def make(outside):
        if family == "bspline":
            return BSpline(cp, 5, 2.0, outside=outside)
        return th.trajectory.MinimumJerk(cp[0], cp[1], duration=2.0, outside=outside)

    outside_times = torch.tensor([[-0.5, 0.3], [1.0, 2.5], [0.2, 1.9]], dtype=torch.float64)
    inside_times = torch.tensor([[0.5, 0.3], [1.0, 1.5]], dtype=torch.float64)
    for outside, ts in (("hold", outside_times), ("raise", inside_times)):
        traj = make(outside)

        def f(t, traj=traj):
            return traj(th.variable(t, 3)).coeffs

        got = torch.func.vmap(f)(ts)
        want = torch.stack([f(t) for t in ts])
        torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    raising = make("raise")
    with pytest.raises(ValueError, match=r"time -0\.5 is outside \[0, 2\.0\]"):
        torch.func.vmap(lambda t: raising(th.variable(t, 3)).coeffs)(outside_times)
