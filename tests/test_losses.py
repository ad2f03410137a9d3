"""Losses: values vs nested autograd through an independent plain FK, gradients vs central FD."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import torch

from torch_hyper import HyperSE3
from torch_hyper import losses as L
from torch_hyper.robots import iiwa7
from torch_hyper.trajectory import BSpline

from ._refs import nested_derivatives, skew

torch.set_default_dtype(torch.float64)


ROBOT = iiwa7()
CHAIN = ROBOT.screw_chain
AXES, POINTS, HOME = CHAIN.axes, CHAIN.points, CHAIN.home
T = 2.0


def _spline(seed=0, m=9, degree=7):
    g = torch.Generator().manual_seed(seed)
    return BSpline(0.8 * torch.randn(m, 7, generator=g), degree, T)


def _fk(q):
    """Plain POE written here (Rodrigues per joint, axis through a point), flange pose (4, 4)."""
    g = torch.eye(4)
    for k in range(7):
        u, p = AXES[k], POINTS[k]
        K = skew(u)
        R = torch.eye(3) + torch.sin(q[k]) * K + (1 - torch.cos(q[k])) * (K @ K)
        top = torch.cat([R, ((torch.eye(3) - R) @ p).unsqueeze(1)], 1)
        g = g @ torch.cat([top, torch.tensor([[0.0, 0.0, 0.0, 1.0]])], 0)
    return g @ HOME


def _vect(m):
    return 0.5 * torch.stack([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def _omega_fn(spl):
    """t -> spatial angular velocity vect(R' R^T), R' by autograd (graph kept for nesting)."""

    def omega(t):
        R = _fk(spl(t))[:3, :3]
        rd = torch.stack(
            [torch.autograd.grad(R.reshape(-1)[i], t, create_graph=True)[0] for i in range(9)]
        ).reshape(3, 3)
        return _vect(rd @ R.T)

    return omega


def _times(n):
    return torch.linspace(0.05, T - 0.05, n)


# ------------------------------------------------------------------ translational penalties
@pytest.mark.parametrize("j", [3, 4])
def test_translational_penalty_mean_matches_nested_autograd(j):
    spl = _spline(1)
    times = _times(3)
    state = CHAIN.hyper_state(spl.sample(times, j))
    got = L.motion_penalty(state, j)
    ref = torch.stack([nested_derivatives(lambda t: _fk(spl(t))[:3, 3], t0, j)[j] for t0 in times])
    torch.testing.assert_close(got, (ref**2).sum(-1).mean(), rtol=1e-9, atol=0)
    fn = L.jerk_penalty if j == 3 else L.snap_penalty
    torch.testing.assert_close(fn(state), got, rtol=1e-14, atol=0)
    # the same from the hyper point itself
    torch.testing.assert_close(fn(state.point(state.translation)), got, rtol=1e-14, atol=0)


def test_snap_of_another_body_point_matches_nested_autograd():
    spl = _spline(2)
    t0 = torch.tensor(0.9)
    state = CHAIN.hyper_state(spl.sample(t0.reshape(1), 4))
    g0 = _fk(spl(t0)).detach()
    b = torch.tensor([0.05, -0.02, 0.1])  # body-fixed offset in the flange frame
    r = g0[:3, :3] @ b + g0[:3, 3]
    got = L.snap_penalty(state, point=r.reshape(1, 3))

    def pos(t):
        g = _fk(spl(t))
        return g[:3, :3] @ b + g[:3, 3]

    ref = nested_derivatives(pos, t0, 4)[4]
    torch.testing.assert_close(got, (ref**2).sum(), rtol=1e-9, atol=0)


@pytest.mark.parametrize("rule", ["trapezoid", "simpson"])
def test_integrated_penalty_matches_quadrature_of_nested_autograd(rule):
    spl = _spline(3)
    times = _times(5)
    state = CHAIN.hyper_state(spl.sample(times, 3))
    got = L.jerk_penalty(state, reduction=rule, times=times)
    sq = np.array(
        [
            float((nested_derivatives(lambda t: _fk(spl(t))[:3, 3], t0, 3)[3] ** 2).sum())
            for t0 in times
        ]
    )
    integ = scipy.integrate.simpson if rule == "simpson" else np.trapezoid
    want = integ(sq, x=times.numpy())
    np.testing.assert_allclose(got.item(), want, rtol=1e-9)
    dt = float(times[1] - times[0])
    np.testing.assert_allclose(L.jerk_penalty(state, reduction=rule, dt=dt).item(), want, rtol=1e-9)


# ----------------------------------------------------------------------- rotational parts
@pytest.mark.parametrize("j", [3, 4])
def test_angular_rotation_part_matches_nested_autograd(j):
    spl = _spline(4)
    times = _times(2)
    state = CHAIN.hyper_state(spl.sample(times, j))
    got = L.motion_penalty(state, j, translation_weight=0.0, rotation_weight=2.5)
    ref = torch.stack([nested_derivatives(_omega_fn(spl), t0, j - 1)[j - 1] for t0 in times])
    torch.testing.assert_close(got, 2.5 * (ref**2).sum(-1).mean(), rtol=1e-8, atol=0)
    # angular_velocity's series itself
    w = L.angular_velocity(state)
    assert w.order == j - 1
    torch.testing.assert_close(w.derivative(j - 1), ref, rtol=1e-8, atol=1e-10)


def test_phi_rotation_part_matches_nested_autograd():
    spl = _spline(5)
    t0 = torch.tensor(1.1)
    state = CHAIN.hyper_state(spl.sample(t0.reshape(1), 4))
    got = L.snap_penalty(state, translation_weight=0.0, rotation_weight=1.0, rotation="phi")
    d = nested_derivatives(lambda t: _fk(spl(t))[:3, :3], t0, 4)
    phi4 = d[4] @ d[0].T  # eq. (3)
    torch.testing.assert_close(got, (phi4**2).sum(), rtol=1e-9, atol=0)


def test_translation_and_rotation_weights_add():
    spl = _spline(6)
    times = _times(5)
    state = CHAIN.hyper_state(spl.sample(times, 4))
    kw = {"reduction": "simpson", "times": times}
    both = L.snap_penalty(state, translation_weight=0.7, rotation_weight=0.2, **kw)
    tr = L.snap_penalty(state, translation_weight=1.0, **kw)
    rot = L.snap_penalty(state, translation_weight=0.0, rotation_weight=1.0, **kw)
    torch.testing.assert_close(both, 0.7 * tr + 0.2 * rot)
    assert tr > 0 and rot > 0


# -------------------------------------------------------------------------- joint space
@pytest.mark.parametrize("j", [3, 4])
def test_joint_penalties_match_nested_autograd(j):
    spl = _spline(7)
    times = _times(3)
    w = torch.linspace(0.5, 2.0, 7)
    q = spl.sample(times, j)
    fn = L.joint_jerk_penalty if j == 3 else L.joint_snap_penalty
    got = fn(q, weights=w)
    ref = torch.stack([nested_derivatives(spl, t0, j)[j] for t0 in times])
    torch.testing.assert_close(got, (w * ref**2).sum(-1).mean(), rtol=1e-10, atol=0)


def test_limit_penalties_match_their_formula_on_nested_autograd_derivatives():
    spl = _spline(8)
    times = _times(4)
    q = spl.sample(times, 3)
    d = torch.stack([nested_derivatives(spl, t0, 3) for t0 in times], 1)  # (4, N, 7)
    limits = {1: ROBOT.velocity_limit, 2: torch.full((7,), 4.0), 3: torch.full((7,), 40.0)}
    fns = {1: L.velocity_limit_penalty, 2: L.acceleration_limit_penalty, 3: L.jerk_limit_penalty}
    total = 0.0
    for j, lim in limits.items():
        want = (torch.relu(d[j].abs() / lim - 1.0) ** 2).sum(-1).mean()
        assert want > 0  # some samples are beyond the limit: the hinge is active
        got = fns[j](q, lim)
        torch.testing.assert_close(got, want, rtol=1e-10, atol=0)
        total = total + want
    lo, hi = ROBOT.position_lower * 0.3, ROBOT.position_upper * 0.3
    pos = (((torch.relu(d[0] - hi) + torch.relu(lo - d[0])) / (hi - lo)) ** 2).sum(-1).mean()
    assert pos > 0
    combined = L.joint_limit_penalty(
        q, position=(lo, hi), velocity=limits[1], acceleration=limits[2], jerk=limits[3]
    )
    torch.testing.assert_close(combined, total + pos, rtol=1e-10, atol=0)
    # generous limits: exactly zero
    assert L.velocity_limit_penalty(q, 1e3).item() == 0.0


# ------------------------------------------------------------------ quadrature and shapes
def test_time_integral_rules():
    g = torch.Generator().manual_seed(9)
    y = torch.randn(3, 9, generator=g)
    x = torch.linspace(0.0, 2.0, 9)
    np.testing.assert_allclose(
        L.time_integral(y, x, dim=1, rule="simpson").numpy(),
        scipy.integrate.simpson(y.numpy(), x=x.numpy(), axis=1),
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        L.time_integral(y.T, dt=0.25).numpy(), np.trapezoid(y.numpy(), dx=0.25, axis=1), rtol=1e-12
    )
    # Simpson is exact for a cubic
    torch.testing.assert_close(L.time_integral(x**3, x, rule="simpson"), torch.tensor(4.0))
    with pytest.raises(ValueError, match="odd"):
        L.time_integral(y[:, :8], x[:8], dim=1, rule="simpson")
    with pytest.raises(ValueError, match="uniform"):
        L.time_integral(x, x**2, rule="simpson")
    with pytest.raises(ValueError, match="exactly one"):
        L.time_integral(x)


def test_batch_of_trajectories_with_time_axis():
    times = torch.linspace(0.0, T, 7)
    splines = [_spline(10), _spline(11)]
    q = torch.stack([s.sample(times, 4) for s in splines])  # (2, 7, 7)
    state = CHAIN.hyper_state(q)
    kw = {"reduction": "simpson", "times": times, "rotation_weight": 0.5}
    got = L.snap_penalty(state, time_dim=1, **kw)
    each = [L.snap_penalty(CHAIN.hyper_state(s.sample(times, 4)), **kw) for s in splines]
    torch.testing.assert_close(got, (each[0] + each[1]) / 2)
    # any batch shape under "mean"
    q3 = q.reshape(2, 7, 1, 7)
    torch.testing.assert_close(
        L.joint_snap_penalty(q3), L.joint_snap_penalty(q), rtol=1e-14, atol=0
    )
    assert L.snap_penalty(CHAIN.hyper_state(q3)).ndim == 0


def test_input_errors():
    times = torch.linspace(0.0, T, 5)
    q = _spline(12).sample(times, 3)
    state = CHAIN.hyper_state(q)
    with pytest.raises(ValueError, match="order >= 4"):
        L.snap_penalty(state)
    with pytest.raises(ValueError, match="order >= 4"):
        L.joint_snap_penalty(q)
    with pytest.raises(ValueError, match="no rotation"):
        L.jerk_penalty(state.point(state.translation), rotation_weight=1.0)
    with pytest.raises(ValueError, match="reduction"):
        L.jerk_penalty(state, reduction="sum")
    with pytest.raises(ValueError, match="rotation"):
        L.jerk_penalty(state, rotation="euler")
    with pytest.raises(TypeError, match="HyperTensor"):
        L.joint_jerk_penalty(q.primal)
    with pytest.raises(ValueError, match="positive"):
        L.velocity_limit_penalty(q, -1.0)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        L.velocity_limit_penalty(q, torch.ones(3))


# ------------------------------------------------------------- gradients vs central FD
def _fd_check(loss_of_cp, cp, n_entries=12, h=1e-6, rtol=1e-5):
    cp = cp.clone().requires_grad_(True)
    loss = loss_of_cp(cp)
    (grad,) = torch.autograd.grad(loss, cp)
    g = torch.Generator().manual_seed(0)
    flat = torch.randperm(cp.numel(), generator=g)[:n_entries]
    with torch.no_grad():
        for i in flat.tolist():
            e = torch.zeros(cp.numel())
            e[i] = h
            e = e.reshape(cp.shape)
            fd = (loss_of_cp(cp + e) - loss_of_cp(cp - e)) / (2 * h)
            scale = max(1.0, float(grad.abs().max()))
            assert abs(float(fd) - float(grad.reshape(-1)[i])) <= rtol * scale, (i, fd, grad)
    assert float(grad.abs().max()) > 0


TIMES = torch.linspace(0.0, T, 7)


def _state(cp, order=4):
    return CHAIN.hyper_state(BSpline(cp, 7, T).sample(TIMES, order))


GRAD_CASES = {
    "ee_snap_simpson_with_rotation": lambda cp: L.snap_penalty(
        _state(cp), rotation_weight=0.3, reduction="simpson", times=TIMES
    ),
    "ee_jerk_trapezoid_phi": lambda cp: L.jerk_penalty(
        _state(cp, 3), rotation_weight=0.3, rotation="phi", reduction="trapezoid", times=TIMES
    ),
    "joint_snap": lambda cp: L.joint_snap_penalty(BSpline(cp, 7, T).sample(TIMES, 4)),
    "limits": lambda cp: L.joint_limit_penalty(
        BSpline(cp, 7, T).sample(TIMES, 3),
        position=(ROBOT.position_lower * 0.3, ROBOT.position_upper * 0.3),
        velocity=ROBOT.velocity_limit * 0.5,
        acceleration=4.0,
        jerk=40.0,
    ),
}


@pytest.mark.parametrize("name", list(GRAD_CASES))
def test_gradient_wrt_control_points_matches_central_differences(name):
    cp = 0.8 * torch.randn(9, 7, generator=torch.Generator().manual_seed(13))
    _fd_check(GRAD_CASES[name], cp)


# ------------------------------------------------------ plain-stack paths, high orders, torch.func
@pytest.mark.parametrize("j", [4, 21, 25])
def test_derivative_penalties_at_any_order_closed_form(j):
    """x = exp(2t) in closed form: x^(j) = 2^j exp(2t); no OverflowError for j >= 21."""
    from torch_hyper import variable

    t0 = torch.tensor([0.1, 0.4, 0.7])
    x = torch.exp(2.0 * variable(t0, 25)).unsqueeze(-1)  # (3, 1)
    want = 2.0**j * torch.exp(2.0 * t0)
    torch.testing.assert_close(L.derivative_penalty(x, j), (want**2).mean(), rtol=1e-12, atol=0)
    lim = 0.5 * float(want.min())
    torch.testing.assert_close(
        L.limit_penalty(x, j, lim), ((want / lim - 1.0) ** 2).mean(), rtol=1e-12, atol=0
    )


def test_penalty_gradients_wrt_state_and_point_match_central_differences():
    """The plain-stack penalty path (point_derivative, angular series, Simpson weights) w.r.t.
    every input it reads: hyper-state coefficients, pose and the body point, central FD."""
    g = torch.Generator().manual_seed(21)
    times = torch.linspace(0.0, T, 7)
    q = BSpline(0.8 * torch.randn(9, 7, generator=g), 7, T).sample(times, 4)
    base = CHAIN.hyper_state(torch.stack([q, q * 0.5]))  # (2, 7) batch, time along dim 1
    c0, p0 = base.coeffs.detach(), base.pose.detach()
    r0 = p0[..., :3, 3] + 0.1 * torch.randn(2, 7, 3, generator=g)
    sizes = (c0.numel(), p0.numel(), r0.numel())

    def loss_of(flat):
        c, p, r = torch.split(flat, sizes)
        state = HyperSE3(c.reshape(c0.shape), p.reshape(p0.shape))
        kw = {"reduction": "simpson", "times": times, "time_dim": 1}
        return L.snap_penalty(state, point=r.reshape(r0.shape), rotation_weight=0.3, **kw) + (
            L.jerk_penalty(state, rotation_weight=0.2, rotation="phi", **kw)
        )

    flat = torch.cat([c0.reshape(-1), p0.reshape(-1), r0.reshape(-1)]).requires_grad_(True)
    (grad,) = torch.autograd.grad(loss_of(flat), flat)
    pick = torch.randperm(flat.numel(), generator=g)[:40].tolist()
    pick += [sizes[0] + 3, sizes[0] + sizes[1] + 1]  # a pose entry and a point entry for sure
    h = 1e-6
    scale = float(grad.abs().max())
    with torch.no_grad():
        for i in pick:
            e = torch.zeros_like(flat)
            e[i] = h
            fd = (loss_of(flat + e) - loss_of(flat - e)) / (2 * h)
            assert abs(float(fd) - float(grad[i])) <= 1e-6 * scale, (i, float(fd), float(grad[i]))
    assert scale > 0


def test_readme_loss_under_torch_func_grad_and_vmap():
    """torch.func.grad of the snap loss w.r.t. control points equals autograd; vmap(grad) of a
    batch equals a loop (spline by the cached basis, penalty on plain stacks)."""
    times = torch.linspace(0.0, T, 9)

    def loss(cp):
        state = CHAIN.hyper_state(BSpline(cp, 7, T).sample(times, 4))
        return L.snap_penalty(state, reduction="simpson", dt=float(times[1] - times[0]))

    cps = 0.5 * torch.randn(2, 9, 7, generator=torch.Generator().manual_seed(22))
    leaves = [c.clone().requires_grad_(True) for c in cps]
    want = [torch.autograd.grad(loss(c), c)[0] for c in leaves]
    # joint 7 turns the flange about its own axis: its gradient is rounding noise, hence an
    # absolute tolerance relative to the largest entry
    atol = 1e-11 * float(torch.stack(want).abs().max())
    torch.testing.assert_close(torch.func.grad(loss)(cps[0]), want[0], rtol=1e-9, atol=atol)
    batched = torch.func.vmap(torch.func.grad(loss))(cps)
    torch.testing.assert_close(batched, torch.stack(want), rtol=1e-9, atol=atol)
