"""HyperSE3: h = g~ g^-1 (eqs. (39)-(46)) checked against nested torch.func.jvp and closed forms."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import torch_hyper as th
from tests._refs import nested_jvp_derivatives
from torch_hyper import _series
from torch_hyper._se3 import HyperSE3, vect

torch.set_default_dtype(torch.float64)

BATCH_SHAPES = [(), (1,), (3, 1, 2)]


# --- a synthetic rigid motion written once, evaluated on plain and on hyper time -------------


def _motion(t, params):
    """g(t) = [Rz(a) Ry(b) | r] with a, b, r smooth functions of t; works for HyperTensor t.

    Args:
        t: (*B) time (plain tensor or HyperTensor).
        params: (*B, 6) coefficients of the motion.

    Returns:
        (*B, 4, 4) (HyperTensor when t is).
    """
    p = [params[..., i] for i in range(6)]
    a = p[0] * torch.sin(t) + t
    b = p[1] * t * t
    ca, sa, cb, sb = torch.cos(a), torch.sin(a), torch.cos(b), torch.sin(b)
    zero = 0.0 * t
    one = zero + 1.0
    # Rz(a) Ry(b)
    rows = [
        [ca * cb, -sa, ca * sb],
        [sa * cb, ca, sa * sb],
        [-sb, zero, cb],
    ]
    r = [p[2] * torch.cos(t), p[3] * t * t * t, p[4] * torch.sin(2.0 * t) + p[5]]
    m = [rows[i] + [r[i]] for i in range(3)] + [[zero, zero, zero, one]]
    return torch.stack([torch.stack(row, -1) for row in m], -2)


def _case(shape, order, seed):
    g = torch.Generator().manual_seed(seed)
    t0 = torch.rand(shape, generator=g) * 2.0 - 1.0
    params = torch.randn(shape + (6,), generator=g)
    tt = th.HyperTensor.from_coeffs(
        torch.stack([t0, torch.ones_like(t0)] + [torch.zeros_like(t0)] * (order - 1))
    )
    state = HyperSE3.from_transform(_motion(tt, params))
    return t0, params, state


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("order", [1, 4])
def test_invariants_match_definitions_by_nested_jvp(shape, order):
    """Phi_j = R^(j) R^T, a_j = r^(j) - Phi_j r (eqs. (3)-(4)) against nested jvp."""
    t0, params, state = _case(shape, order, seed=11 + order)
    d = nested_jvp_derivatives(lambda t: _motion(t, params), t0, order)
    rot, r = d[0][..., :3, :3], d[0][..., :3, 3]
    assert torch.allclose(state.pose, d[0], atol=1e-14)
    for j in range(1, order + 1):
        phi = d[j][..., :3, :3] @ rot.mT
        a = d[j][..., :3, 3] - (phi @ r.unsqueeze(-1)).squeeze(-1)
        scale = 1.0 + phi.abs().max()
        assert state.phi(j).shape == shape + (3, 3)
        assert state.a(j).shape == shape + (3,)
        assert torch.allclose(state.phi(j), phi, rtol=0, atol=1e-12 * scale)
        assert torch.allclose(state.a(j), a, rtol=0, atol=1e-12 * (1.0 + a.abs().max()))


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_point_fields_are_the_derivatives_of_a_body_point(shape):
    """eqs. (45)-(46): derivative j of h [r; 1] is the j-th derivative of the body point."""
    order = 4
    t0, params, state = _case(shape, order, seed=5)
    g0 = _motion(t0, params)
    r_now = torch.randn(shape + (3,), generator=torch.Generator().manual_seed(3))
    # body coordinates of the point that is at r_now at t0
    body = (g0[..., :3, :3].mT @ (r_now - g0[..., :3, 3]).unsqueeze(-1)).squeeze(-1)

    def path(t):
        g = _motion(t, params)
        return (g[..., :3, :3] @ body.unsqueeze(-1)).squeeze(-1) + g[..., :3, 3]

    d = nested_jvp_derivatives(path, t0, order)
    hp = state.point(r_now)
    assert isinstance(hp, th.HyperTensor) and hp.order == order
    assert torch.allclose(hp.primal, r_now, atol=1e-14)
    for j in range(1, order + 1):
        assert torch.allclose(hp.derivative(j), d[j], rtol=1e-12, atol=1e-11)


def test_rotation_about_a_fixed_axis_closed_form():
    """R = exp(theta(t) (u x)): omega = theta' u, angular acceleration = theta'' u exactly."""
    u = torch.tensor([1.0, -2.0, 2.0]) / 3.0
    t0 = 0.4
    order = 3
    t = th.variable(torch.tensor(t0), order)
    theta = torch.sin(3.0 * t) + t * t  # theta' = 3 cos 3t + 2t, theta'' = -9 sin 3t + 2
    k = torch.tensor([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    rot = torch.eye(3) + torch.sin(theta) * k + (1.0 - torch.cos(theta)) * (k @ k)
    g = torch.cat([torch.cat([rot, 0.0 * rot[:, :1]], 1), th.constant(torch.eye(4)[3:], order)])
    state = HyperSE3.from_transform(g)
    w1 = 3 * math.cos(3 * t0) + 2 * t0
    w2 = -9 * math.sin(3 * t0) + 2
    assert torch.allclose(state.omega, w1 * u, atol=1e-14)
    assert torch.allclose(state.angular_acceleration, w2 * u, atol=1e-13)
    assert torch.allclose(state.velocity, torch.zeros(3), atol=1e-14)  # axis through origin


@settings(max_examples=25, deadline=None)
@given(
    shape=st.sampled_from(BATCH_SHAPES),
    order=st.integers(1, 6),
    seed=st.integers(0, 2**31 - 1),
)
def test_algebraic_identities(shape, order, seed):
    """Phi_1 skew; R~ R~^T = I as a hyper identity (eq. (30)); a_r - a_s = Phi_j (r - s)."""
    _, _, state = _case(shape, order, seed)
    phi1 = state.phi(1)
    assert torch.allclose(phi1, -phi1.mT, atol=1e-13)
    assert torch.allclose(vect(phi1), state.omega)
    # eq. (30) with HyperTensor arithmetic: every e^j coefficient of R~ R~^T - I vanishes
    g = state.transform
    rot = g[..., :3, :3]
    rrt = torch.matmul(rot, rot.mT)
    eye = torch.eye(3).expand(shape + (3, 3))
    assert torch.allclose(rrt.primal, eye, atol=1e-13)
    for j in range(1, order + 1):
        assert torch.allclose(rrt.coeff(j), torch.zeros_like(eye), atol=1e-11)
    # same identity for Phi^ itself (Phi^ is a hyper rotation), checked on plain kernels
    c = state.phi_hat.coeffs
    prod = _series.matmul(c, c.transpose(-1, -2))
    assert torch.allclose(prod[0], eye, atol=1e-13)
    assert prod[1:].abs().max() < 1e-10
    # rigid-body relation between two point fields
    gen = torch.Generator().manual_seed(seed % 1000)
    r = torch.randn(shape + (3,), generator=gen)
    s = torch.randn(shape + (3,), generator=gen)
    ar, as_ = state.point(r), state.point(s)
    for j in range(1, order + 1):
        lhs = ar.derivative(j) - as_.derivative(j)
        rhs = (state.phi(j) @ (r - s).unsqueeze(-1)).squeeze(-1)
        assert torch.allclose(lhs, rhs, rtol=1e-12, atol=1e-10)


def test_point_broadcasts_many_points_against_one_state():
    """r with more leading axes than the state (here exactly K+1 points) is broadcast safely."""
    order = 4
    _, _, state = _case((), order, seed=8)
    pts = torch.randn(order + 1, 3, generator=torch.Generator().manual_seed(0))
    many = state.point(pts)
    assert many.shape == (order + 1, 3) and many.order == order
    for i in range(order + 1):
        one = state.point(pts[i])
        assert torch.allclose(many.coeffs[:, i], one.coeffs)
    with pytest.raises(ValueError):
        _case((2,), 2, seed=1)[2].point(torch.zeros(3, 3))


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_h_layout_and_round_trip(shape):
    order = 3
    _, params, state = _case(shape, order, seed=2)
    h = state.h
    assert h.shape == shape + (4, 4) and h.order == order
    assert torch.allclose(h.primal, torch.eye(4).expand(shape + (4, 4)), atol=1e-14)
    bottom = h.coeffs[..., 3, :]
    assert torch.equal(bottom[1:], torch.zeros_like(bottom[1:]))
    # eq. (40): the blocks of h are Phi^ and a^, with coefficients Phi_j / j!, a_j / j!
    for j in range(1, order + 1):
        f = math.factorial(j)
        assert torch.allclose(h.coeff(j)[..., :3, :3] * f, state.phi(j))
        assert torch.allclose(state.a_hat.coeff(j) * f, state.a(j))
    phi, a = state.invariants()
    assert torch.allclose(phi[order - 1], state.phi(order))
    assert torch.allclose(a[0], state.a(1))
    # g~ = h g gives back the transform it was built from
    t0 = torch.zeros(shape)
    tt = th.HyperTensor.from_coeffs(torch.stack([t0, torch.ones_like(t0)] + [t0] * (order - 1)))
    g = _motion(tt, params)
    back = HyperSE3.from_transform(g).transform
    assert torch.allclose(back.coeffs, g.coeffs, atol=1e-12)


def test_validation():
    _, _, state = _case((), 2, seed=0)
    with pytest.raises(ValueError):
        state.phi(0)
    with pytest.raises(ValueError):
        state.a(3)
    with pytest.raises(TypeError):
        state.phi(1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        state.point(torch.zeros(2))
    with pytest.raises(TypeError):
        state.point(th.variable(torch.zeros(3), 2))
    with pytest.raises(TypeError):
        HyperSE3.from_transform(torch.eye(4))  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        HyperSE3.from_transform(th.constant(torch.eye(3), 2))
    with pytest.raises(ValueError):
        HyperSE3(torch.zeros(3, 3, 3), torch.eye(4))
    with pytest.raises(ValueError):
        HyperSE3(torch.zeros(3, 2, 3, 4), torch.eye(4))
    _, _, first = _case((), 1, seed=0)
    with pytest.raises(ValueError):
        _ = first.angular_acceleration


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_point_derivative_is_the_derivative_of_a_body_point(shape):
    """point_derivative(r, j) (one order, eq. (2)) against nested jvp of the body point path."""
    order = 4
    t0, params, state = _case(shape, order, seed=15)
    g0 = _motion(t0, params)
    r_now = torch.randn(shape + (3,), generator=torch.Generator().manual_seed(4))
    body = (g0[..., :3, :3].mT @ (r_now - g0[..., :3, 3]).unsqueeze(-1)).squeeze(-1)

    def path(t):
        g = _motion(t, params)
        return (g[..., :3, :3] @ body.unsqueeze(-1)).squeeze(-1) + g[..., :3, 3]

    d = nested_jvp_derivatives(path, t0, order)
    for j in range(1, order + 1):
        got = state.point_derivative(r_now, j)
        assert got.shape == shape + (3,)
        assert torch.allclose(got, d[j], rtol=1e-12, atol=1e-11)
    # more leading axes in r than in the state broadcast as in point()
    pts = torch.randn((2,) + shape + (3,), generator=torch.Generator().manual_seed(5))
    assert torch.allclose(state.point_derivative(pts, 2), state.point(pts).derivative(2))
    with pytest.raises(ValueError):
        state.point_derivative(r_now, order + 1)


@pytest.mark.parametrize("order", [21, 25, 40])
def test_invariants_at_orders_past_twenty(order):
    """phi(j), a(j), invariants() for j >= 21 (no OverflowError), against the closed form.

    Rotation about z through the origin at unit rate, R = Rz(t): R^(j) = Rz(t + j pi/2) on the
    xy block (zero z entry for j >= 1), so Phi_j = R^(j) R^T; the axis passes through the
    origin, so a_j = r^(j) - Phi_j r = 0 for the point at (1, 2, 3).
    """
    t0 = 0.3
    c = torch.zeros(order + 1, 4, 4)
    for j in range(order + 1):
        a = t0 + j * math.pi / 2
        f = math.factorial(j)
        c[j, 0, 0], c[j, 0, 1] = math.cos(a) / f, -math.sin(a) / f
        c[j, 1, 0], c[j, 1, 1] = math.sin(a) / f, math.cos(a) / f
    rz = c[0, :3, :3].clone()
    c[0, 2, 2] = c[0, 3, 3] = 1.0
    # a point at (1, 2, 3) rotating with the body: r(t) = Rz(t) r_body
    r_now = torch.tensor([1.0, 2.0, 3.0])
    c[:, :3, 3] = c[:, :3, :3] @ (rz.mT @ r_now)
    c[0, 2, 3] = 3.0
    state = HyperSE3.from_transform(th.HyperTensor.from_coeffs(c))
    for j in (1, 2, 21, order):
        a = j * math.pi / 2
        want = torch.tensor(
            [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 0.0]]
        )
        assert torch.allclose(state.phi(j), want, rtol=0, atol=1e-10)
        assert torch.allclose(state.a(j), torch.zeros(3), rtol=0, atol=1e-9)
        assert torch.allclose(state.point_derivative(r_now, j), want @ r_now, atol=1e-9)
    phi, a = state.invariants()
    assert torch.isfinite(phi).all() and torch.allclose(phi[20], state.phi(21))
