"""The fused penalties (one autograd node each, torch_hyper._quadrature) against the op-by-op
route they replace, nested autograd, gradcheck (finite differences) and double backward.

The op-by-op route is the HyperTensor/plain-stack composition of ``losses`` (select, scale,
square, reduce), reached here by turning the fused route off; it is itself checked against
nested autograd and central differences in tests/test_losses.py.
"""

from __future__ import annotations

import math

import pytest
import torch

from tests._refs import autograd_node_names as _nodes
from torch_hyper import HyperSE3, HyperTensor
from torch_hyper import _quadrature as Q
from torch_hyper import losses as L
from torch_hyper.robots import iiwa7
from torch_hyper.trajectory import BSpline

from ._refs import nested_derivatives

CHAIN = iiwa7().screw_chain
T = 2.0

#: reductions and their grid arguments, for batch shapes with time axis of length 9
REDUCTIONS = [
    {"reduction": "mean"},
    {"reduction": "trapezoid", "dt": 0.125},
    {"reduction": "simpson", "dt": 0.125},
    {"reduction": "trapezoid", "times": "uneven"},
    {"reduction": "simpson", "times": "uniform"},
]


def _kw(spec, n):
    kw = dict(spec)
    if kw.get("times") == "uneven":
        kw["times"] = torch.linspace(0.0, 1.0, n, dtype=torch.float64) ** 1.5
    elif kw.get("times") == "uniform":
        kw["times"] = torch.linspace(0.0, 1.0, n, dtype=torch.float64)
    return kw


def _state(batch, order=4, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    qc = 0.6 * torch.randn((order + 1, *batch, 7), generator=g, dtype=torch.float64)
    st = CHAIN.hyper_state_coeffs(qc.to(dtype))
    c = st.coeffs.detach().clone().requires_grad_(True)
    p = st.pose.detach().clone().requires_grad_(True)
    return c, p


def _value_and_grads(fn, leaves):
    val = fn()
    return val.detach(), torch.autograd.grad(val, leaves, allow_unused=True)


def _close(a, b, dtype):
    if a is None or b is None:
        assert a is None and b is None  # no gradient on either route (an unused input)
        return
    tol = 1e-12 if dtype == torch.float64 else 2e-5
    scale = max(float(b.abs().max()), 1e-300)
    torch.testing.assert_close(a, b, rtol=tol, atol=tol * scale, equal_nan=True)


@pytest.mark.parametrize("spec", REDUCTIONS, ids=lambda s: "-".join(str(v) for v in s.values()))
@pytest.mark.parametrize("batch,time_dim", [((9,), 0), ((2, 9), 1), ((9, 3), 0), ((2, 9), -1)])
@pytest.mark.parametrize("j", [1, 2, 4])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fused_point_penalty_equals_the_op_by_op_route(op_by_op, spec, batch, time_dim, j, dtype):
    c, p = _state(batch, dtype=dtype)
    kw = _kw(spec, 9)
    if "times" in kw:
        kw["times"] = kw["times"].to(dtype)
    kw["time_dim"] = time_dim
    r = (0.3 * torch.randn((*batch, 3), generator=torch.Generator().manual_seed(1))).to(dtype)
    r.requires_grad_(True)
    for point, leaves in ((None, (c, p)), (r, (c, p, r))):

        def loss(point=point):
            return L.motion_penalty(HyperSE3(c, p), j, point=point, translation_weight=0.7, **kw)

        assert "_SquaredPointDerivativeBackward" in _nodes(loss())
        got, g_got = _value_and_grads(loss, leaves)
        with op_by_op():
            want, g_want = _value_and_grads(loss, leaves)
        _close(got, want, dtype)
        for a, b in zip(g_got, g_want, strict=True):
            _close(a, b, dtype)


@pytest.mark.parametrize("spec", REDUCTIONS, ids=lambda s: "-".join(str(v) for v in s.values()))
@pytest.mark.parametrize("weights", [None, 2.5, "per-joint"])
def test_fused_derivative_penalty_equals_the_op_by_op_route(op_by_op, spec, weights):
    g = torch.Generator().manual_seed(3)
    c = torch.randn(5, 2, 9, 7, generator=g, dtype=torch.float64).requires_grad_(True)
    w = torch.linspace(0.5, 2.0, 7, dtype=torch.float64) if weights == "per-joint" else weights
    kw = _kw(spec, 9)

    def loss():
        return L.derivative_penalty(HyperTensor(c), 4, weights=w, time_dim=1, **kw)

    assert "_SquaredDerivativeBackward" in _nodes(loss())
    got, g_got = _value_and_grads(loss, (c,))
    with op_by_op():
        want, g_want = _value_and_grads(loss, (c,))
    _close(got, want, torch.float64)
    _close(g_got[0], g_want[0], torch.float64)


def _limit_case(seed=4, order=3):
    g = torch.Generator().manual_seed(seed)
    c = torch.randn(order + 1, 2, 9, 7, generator=g, dtype=torch.float64)
    c[0] *= 2.0  # many samples past the position limits, on both sides
    return c.requires_grad_(True)


@pytest.mark.parametrize("spec", REDUCTIONS, ids=lambda s: "-".join(str(v) for v in s.values()))
@pytest.mark.parametrize(
    "which", ["all", "position", "velocity", "acceleration+jerk", "scalar limits"]
)
def test_fused_limits_equal_the_term_by_term_route(monkeypatch, spec, which):
    c = _limit_case()
    lo = -torch.linspace(1.0, 2.0, 7, dtype=torch.float64)
    hi = torch.linspace(0.5, 2.5, 7, dtype=torch.float64)
    lims = {
        "position": (lo, hi),
        "velocity": torch.full((7,), 1.5, dtype=torch.float64),
        "acceleration": torch.linspace(1.0, 4.0, 7, dtype=torch.float64),
        "jerk": torch.full((7,), 10.0, dtype=torch.float64),
    }
    if which == "scalar limits":
        lims = {"position": (-1.0, torch.tensor(1.2)), "velocity": 1.5, "jerk": 8.0}
    elif which != "all":
        lims = {k: v for k, v in lims.items() if k in which.split("+")}
    kw = {**_kw(spec, 9), "time_dim": 1, **lims}

    def loss():
        return L.joint_limit_penalty(HyperTensor(c), **kw)

    assert "_LimitHingesBackward" in _nodes(loss())
    got, g_got = _value_and_grads(loss, (c,))
    monkeypatch.setattr(L._limits, "_fused_limits", lambda *a: None)
    want, g_want = _value_and_grads(loss, (c,))
    assert want > 0 and float(g_want[0].abs().max()) > 0  # hinges active
    _close(got, want, torch.float64)
    _close(g_got[0], g_want[0], torch.float64)


def test_fused_limits_against_their_formula_on_nested_autograd_derivatives():
    """Independent of both routes: the hinges of the derivatives taken by nested autograd."""
    g = torch.Generator().manual_seed(8)
    spl = BSpline(0.8 * torch.randn(9, 7, generator=g, dtype=torch.float64), 7, T)
    times = torch.linspace(0.05, T - 0.05, 5, dtype=torch.float64)
    d = torch.stack([nested_derivatives(spl, t0, 2) for t0 in times], 1)  # (3, N, 7)
    lo = -0.3 * torch.ones(7, dtype=torch.float64)
    hi = 0.4 * torch.ones(7, dtype=torch.float64)
    v, a = torch.full((7,), 0.8, dtype=torch.float64), torch.full((7,), 3.0, dtype=torch.float64)
    got = L.joint_limit_penalty(spl.sample(times, 2), position=(lo, hi), velocity=v, acceleration=a)
    pos = (((torch.relu(d[0] - hi) + torch.relu(lo - d[0])) / (hi - lo)) ** 2).sum(-1)
    hv = (torch.relu(d[1].abs() / v - 1.0) ** 2).sum(-1)
    ha = (torch.relu(d[2].abs() / a - 1.0) ** 2).sum(-1)
    assert float(pos.sum()) > 0 and float(hv.sum()) > 0 and float(ha.sum()) > 0
    torch.testing.assert_close(got, (pos + hv + ha).mean(), rtol=1e-10, atol=0)


def test_gradcheck_and_gradgradcheck_of_the_fused_functions():
    """Finite differences (gradcheck) and double backward (gradgradcheck), small cases."""
    g = torch.Generator().manual_seed(5)
    c = torch.randn(4, 5, 3, 4, generator=g, dtype=torch.float64, requires_grad=True)
    pose = torch.randn(5, 4, 4, generator=g, dtype=torch.float64, requires_grad=True)
    r = torch.randn(5, 3, generator=g, dtype=torch.float64, requires_grad=True)
    w = Q.sample_weights(torch.Size([5]), "simpson", None, 0.1, 0, torch.float64, c.device)

    def from_pose(c, pose):
        return Q.squared_point_derivative_sum(c, pose, 3, w, from_pose=True)

    def from_point(c, r):
        return Q.squared_point_derivative_sum(c, r, 2, w, from_pose=False)

    for fn, args in ((from_pose, (c, pose)), (from_point, (c, r))):
        assert torch.autograd.gradcheck(fn, args)
        assert torch.autograd.gradgradcheck(fn, args)
    x = torch.randn(4, 5, 3, generator=g, dtype=torch.float64, requires_grad=True)
    comp = torch.tensor([1.0, 0.5, 2.0], dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda x: Q.squared_derivative_sum(x, 3, comp, w), (x,))
    assert torch.autograd.gradgradcheck(lambda x: Q.squared_derivative_sum(x, 3, comp, w), (x,))
    # hinges: values kept away from the kinks (|s| = 0, |d| = L: the hinge is only C^1 there)
    q = 2.0 * torch.randn(4, 5, 3, generator=g, dtype=torch.float64)
    kinks = torch.tensor([1.0, 1.0, 0.0, 1.0], dtype=torch.float64).reshape(4, 1, 1)
    q = torch.where((q.abs() - kinks).abs() < 0.05, q + 0.2, q).requires_grad_(True)
    bounds = (-torch.ones(3, dtype=torch.float64), torch.ones(3, dtype=torch.float64))
    lims = [(1, torch.ones(3, dtype=torch.float64)), (3, torch.full((3,), 6.0, dtype=q.dtype))]
    assert torch.autograd.gradcheck(lambda q: Q.limit_hinge_sum(q, bounds, lims, w), (q,))
    assert torch.autograd.gradgradcheck(lambda q: Q.limit_hinge_sum(q, bounds, lims, w), (q,))


def test_hessian_vector_product_of_the_readme_loss_matches_the_op_by_op_route(op_by_op):
    """Second order through spline -> chain -> fused penalty (double backward) equals the same
    through the op-by-op penalty; both against a central difference of the gradient."""
    times = torch.linspace(0.0, T, 9, dtype=torch.float64)
    g = torch.Generator().manual_seed(6)
    cp = (0.5 * torch.randn(9, 7, generator=g, dtype=torch.float64)).requires_grad_(True)
    v = torch.randn(9, 7, generator=g, dtype=torch.float64)

    def loss(cp):
        state = CHAIN.hyper_state(BSpline(cp, 7, T).sample(times, 4))
        return L.snap_penalty(state, reduction="simpson", dt=0.25) + L.joint_limit_penalty(
            BSpline(cp, 7, T).sample(times, 1), velocity=0.3
        )

    def hvp():
        (gr,) = torch.autograd.grad(loss(cp), cp, create_graph=True)
        return torch.autograd.grad((gr * v).sum(), cp)[0]

    got = hvp()
    with op_by_op():
        want = hvp()
    torch.testing.assert_close(got, want, rtol=1e-9, atol=1e-9 * float(want.abs().max()))
    h = 1e-5
    fd = (
        torch.autograd.grad(loss(cp + h * v), cp)[0] - torch.autograd.grad(loss(cp - h * v), cp)[0]
    ) / (2 * h)
    torch.testing.assert_close(got, fd, rtol=1e-5, atol=1e-5 * float(fd.abs().max()))


def test_nan_propagates_like_the_op_by_op_route(op_by_op):
    c, p = _state((9,))
    with torch.no_grad():
        c[4, 3, 1, 2] = math.nan
    q = torch.randn(5, 9, 7, dtype=torch.float64)
    q[1, 2, 3] = math.nan  # a velocity (the limit hinge)
    q[4, 5, 6] = math.nan  # a snap
    q.requires_grad_(True)

    def both():
        return (
            L.snap_penalty(HyperSE3(c, p), reduction="simpson", dt=0.1),
            L.joint_snap_penalty(HyperTensor(q)),
            L.joint_limit_penalty(HyperTensor(q), velocity=0.5),
        )

    got = [_value_and_grads(lambda f=f: f, (c, p, q)) for f in both()]
    with op_by_op():
        want = [_value_and_grads(lambda f=f: f, (c, p, q)) for f in both()]
    for (va, ga), (vb, gb) in zip(got, want, strict=True):
        assert math.isnan(float(va)) and math.isnan(float(vb))
        for a, b in zip(ga, gb, strict=True):
            assert (a is None) == (b is None)
            if a is not None:
                assert torch.equal(a.isnan(), b.isnan())


def test_fused_route_keeps_the_errors_and_the_empty_batch(op_by_op):
    c, p = _state((8,))
    st = HyperSE3(c, p)
    q = HyperTensor(torch.randn(5, 8, 7, dtype=torch.float64))
    bad = [
        ({"reduction": "simpson", "dt": 0.1}, "odd number"),
        ({"reduction": "bogus"}, "reduction must be one of"),
        ({"reduction": "trapezoid"}, "exactly one of"),
        ({"reduction": "trapezoid", "times": torch.zeros(8)}, "strictly increasing"),
        ({"reduction": "trapezoid", "times": torch.linspace(0, 1, 7)}, "shape"),
        ({"reduction": "trapezoid", "dt": -1.0}, "finite positive"),
        ({"time_dim": 3}, "out of range"),
    ]
    for kw, msg in bad:
        for route in (None, op_by_op):
            ctx = route() if route else torch.enable_grad()
            with ctx:
                with pytest.raises(ValueError, match=msg):
                    L.snap_penalty(st, **kw)
                with pytest.raises(ValueError, match=msg):
                    L.joint_snap_penalty(q, **kw)
                with pytest.raises(ValueError, match=msg):
                    L.joint_limit_penalty(q, velocity=1.0, **kw)
    with pytest.raises(ValueError, match="limits must be positive"):
        L.joint_limit_penalty(q, position=(-1.0, 1.0), velocity=-1.0)
    with pytest.raises(ValueError, match="upper limit must exceed"):
        L.joint_limit_penalty(q, position=(1.0, -1.0), velocity=1.0)
    with pytest.raises(ValueError, match="order"):
        L.joint_limit_penalty(HyperTensor(torch.randn(2, 8, 7)), jerk=1.0)
    # an empty batch: the mean of nothing is NaN on both routes
    c0, p0 = _state((0,))
    assert math.isnan(float(L.snap_penalty(HyperSE3(c0, p0)).detach()))
    assert math.isnan(float(L.joint_snap_penalty(HyperTensor(torch.zeros(5, 0, 7)))))


@pytest.mark.parametrize("spec", REDUCTIONS, ids=lambda s: "-".join(str(v) for v in s.values()))
@pytest.mark.parametrize("shape,time_dim", [((9,), 0), ((3, 9), 1), ((9, 2, 3), 0)])
def test_sample_weights_are_the_gradient_of_the_reduction(spec, shape, time_dim):
    kw = _kw(spec, 9)
    x = torch.rand(shape, dtype=torch.float64, requires_grad=True)
    red = Q.reduce_samples(x, kw["reduction"], kw.get("times"), kw.get("dt"), time_dim)
    (want,) = torch.autograd.grad(red, x)
    w = Q.sample_weights(
        x.shape, kw["reduction"], kw.get("times"), kw.get("dt"), time_dim, x.dtype, x.device
    )
    torch.testing.assert_close(w.expand(shape), want, rtol=1e-14, atol=1e-16)
    torch.testing.assert_close((x * w).sum(), red, rtol=1e-14, atol=0)


def test_torch_func_and_forward_ad_take_the_op_by_op_route():
    """Inside torch.func the fused Functions are not used (no vmap rule): values still agree."""
    c, p = _state((9,))

    def pen(c):
        return L.snap_penalty(HyperSE3(c, p.detach()), reduction="simpson", dt=0.1)

    eager = torch.autograd.grad(pen(c), c)[0]
    torch.testing.assert_close(torch.func.grad(pen)(c.detach()), eager, rtol=1e-12, atol=0)
    batched = torch.func.vmap(torch.func.grad(pen))(torch.stack([c.detach(), 2 * c.detach()]))
    torch.testing.assert_close(batched[0], eager, rtol=1e-12, atol=0)
    tangent = torch.randn_like(c)
    _, jv = torch.func.jvp(pen, (c.detach(),), (tangent,))
    torch.testing.assert_close(jv, (eager * tangent).sum(), rtol=1e-10, atol=0)


def test_torch_compile_matches_eager():
    """Under torch.compile (aot_eager) the penalties trace op by op: same values and gradients."""
    c, p = _state((9,))
    q = torch.randn(5, 9, 7, dtype=torch.float64, requires_grad=True)

    def loss(c, p, q):
        return (
            L.snap_penalty(HyperSE3(c, p), reduction="simpson", dt=0.1)
            + L.joint_snap_penalty(HyperTensor(q), reduction="trapezoid", dt=0.1)
            + L.joint_limit_penalty(HyperTensor(q), position=(-0.5, 0.5), velocity=0.4)
        )

    want = loss(c, p, q)
    g_want = torch.autograd.grad(want, (c, p, q))
    compiled = torch.compile(loss, backend="aot_eager", fullgraph=False)
    got = compiled(c, p, q)
    g_got = torch.autograd.grad(got, (c, p, q))
    _close(got.detach(), want.detach(), torch.float64)
    for a, b in zip(g_got, g_want, strict=True):
        _close(a, b, torch.float64)
