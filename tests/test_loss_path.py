"""The loss path around the chain kernel (issue 9): the fused point penalty without autograd
recording, at every order 1..6, and the single-order accessors of a hyper-state (``phi(j)``,
``a(j)``) on their unbind route, against the op-by-op route, closed forms, central differences,
gradcheck, double backward, ``torch.func`` and ``torch.compile``.
"""

from __future__ import annotations

import math

import pytest
import torch

from tests._refs import autograd_node_names as _nodes
from torch_hyper import HyperSE3, HyperTensor, _se3
from torch_hyper import _quadrature as Q
from torch_hyper import losses as L
from torch_hyper.robots import iiwa7

CHAIN = iiwa7().screw_chain
DTYPES = [torch.float64, torch.float32]


def _tol(dtype):
    return 1e-12 if dtype == torch.float64 else 2e-5


def _close(a, b, dtype):
    tol = _tol(dtype)
    scale = max(float(b.abs().max()), 1e-300)
    torch.testing.assert_close(a, b, rtol=tol, atol=tol * scale)


def _state(batch, order, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    qc = 0.6 * torch.randn((order + 1, *batch, 7), generator=g, dtype=torch.float64)
    st = CHAIN.hyper_state_coeffs(qc.to(dtype))
    return st.coeffs.detach().clone(), st.pose.detach().clone()


# -- the fused point penalty ----------------------------------------------------------------


@pytest.mark.parametrize("j", range(1, 7))
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize(
    "kw",
    [
        {"reduction": "simpson", "dt": 0.125},
        {"reduction": "mean"},
        {"reduction": "trapezoid", "dt": 0.125, "time_dim": 1},
    ],
    ids=["simpson", "mean", "trapezoid-dim1"],
)
def test_point_penalty_without_grad_equals_the_op_by_op_route(op_by_op, j, dtype, kw):
    """No autograd recording (no_grad, inference mode, inputs without grad): the direct route
    gives the value of the op-by-op route, at every order, from the pose and from a point."""
    batch = (9,) if kw.get("time_dim", 0) == 0 else (2, 9)
    c, p = _state(batch, 6, dtype)
    r = (0.3 * torch.randn((*batch, 3), generator=torch.Generator().manual_seed(1))).to(dtype)
    for point in (None, r):

        def loss(point=point):
            return L.motion_penalty(HyperSE3(c, p), j, point=point, **kw)

        with op_by_op():
            want = loss()
        assert want > 0
        for ctx in (torch.no_grad, torch.inference_mode, torch.enable_grad):
            with ctx():
                got = loss()
            assert got.grad_fn is None
            _close(got, want, dtype)


@pytest.mark.parametrize("j", range(1, 7))
@pytest.mark.parametrize("dtype", DTYPES)
def test_point_penalty_gradients_at_every_order_equal_the_op_by_op_route(op_by_op, j, dtype):
    c, p = _state((2, 9), 6, dtype, seed=j)
    c.requires_grad_(True)
    p.requires_grad_(True)
    r = (0.3 * torch.randn((2, 9, 3), generator=torch.Generator().manual_seed(2))).to(dtype)
    r.requires_grad_(True)
    for point, leaves in ((None, (c, p)), (r, (c, p, r))):

        def loss(point=point):
            kw = {"reduction": "simpson", "dt": 0.125, "time_dim": 1}
            return L.motion_penalty(HyperSE3(c, p), j, point=point, **kw)

        val = loss()
        assert "_SquaredPointDerivativeBackward" in _nodes(val)
        got = torch.autograd.grad(val, leaves, allow_unused=True)
        with op_by_op():
            want = torch.autograd.grad(loss(), leaves, allow_unused=True)
        for a, b in zip(got, want, strict=True):
            assert (a is None) == (b is None)  # the pose is unused with a point given
            if a is not None:
                _close(a, b, dtype)


def test_point_penalty_against_central_differences_and_gradcheck():
    """Independent of both routes: central differences of the value (float64), and gradcheck /
    gradgradcheck of the fused Function at the highest orders."""
    c, p = _state((5,), 6, seed=3)
    w = Q.sample_weights(torch.Size([5]), "simpson", None, 0.1, 0, torch.float64, c.device)
    g = torch.Generator().manual_seed(4)
    for j in (5, 6):
        leaf_c, leaf_p = c.clone().requires_grad_(True), p.clone().requires_grad_(True)
        got = torch.autograd.grad(
            Q.squared_point_derivative_sum(leaf_c, leaf_p, j, w, from_pose=True), (leaf_c, leaf_p)
        )
        for x, gx in ((c, got[0]), (p, got[1])):
            v = torch.randn(x.shape, generator=g, dtype=torch.float64)
            h = 1e-6

            def f(xx, x=x, j=j):
                cc, pp = (xx, p) if x is c else (c, xx)
                return float(Q.squared_point_derivative_sum(cc, pp, j, w, from_pose=True))

            fd = (f(x + h * v) - f(x - h * v)) / (2 * h)
            assert math.isclose(float((gx * v).sum()), fd, rel_tol=1e-6)
        small_c = c[:, :3].clone().requires_grad_(True)
        small_r = p[:3, :3, 3].clone().requires_grad_(True)
        w3 = Q.sample_weights(torch.Size([3]), "mean", None, None, 0, torch.float64, c.device)

        def fn(cc, rr, j=j, w3=w3):
            return Q.squared_point_derivative_sum(cc, rr, j, w3, from_pose=False)

        assert torch.autograd.gradcheck(fn, (small_c, small_r))
        assert torch.autograd.gradgradcheck(fn, (small_c, small_r))


# -- the single-order accessors -------------------------------------------------------------


@pytest.fixture
def unbind_always(monkeypatch):
    """Every stack takes the unbind route of ``HyperSE3._coeff`` (small test sizes)."""
    monkeypatch.setattr(_se3, "_UNBIND_MIN", 0)


def _invariant_loss(state, j):
    return state.a(j).pow(2).sum() + state.phi(j).pow(2).sum() + state.velocity.sum()


@pytest.mark.parametrize("order", range(1, 7))
@pytest.mark.parametrize("dtype", DTYPES)
def test_accessor_gradients_on_the_unbind_route_are_the_closed_form(unbind_always, order, dtype):
    """d/dc of sum a_j^2 + sum Phi_j^2 + sum a_1 is 2 (j!)^2 c_j (+ 1 on the a_1 column): a
    closed form, independent of either route; the route is the unbind one."""
    c, p = _state((7,), order, dtype, seed=order)
    c.requires_grad_(True)
    for j in range(1, order + 1):
        state = HyperSE3(c, p)
        loss = _invariant_loss(state, j)
        assert "UnbindBackward0" in _nodes(loss)
        (got,) = torch.autograd.grad(loss, c)
        want = torch.zeros_like(c)
        want[j] = 2.0 * math.factorial(j) ** 2 * c.detach()[j]
        want[1, ..., 3] += 1.0
        _close(got, want, dtype)


def test_accessor_route_follows_the_size_threshold():
    big = torch.zeros(5, _se3._UNBIND_MIN // 60 + 1, 3, 4, dtype=torch.float64)
    big.requires_grad_(True)
    small = torch.zeros(5, 3, 3, 4, dtype=torch.float64, requires_grad=True)
    assert "UnbindBackward0" in _nodes(HyperSE3(big, torch.zeros(big.shape[1:2] + (4, 4))).a(4))
    assert "UnbindBackward0" not in _nodes(HyperSE3(small, torch.zeros(3, 4, 4)).a(4))
    with torch.no_grad():  # nothing recorded, nothing kept
        st = HyperSE3(big, torch.zeros(big.shape[1:2] + (4, 4)))
        st.a(4)
        assert st._parts is None


def test_accessors_through_the_chain_match_the_select_route_with_double_backward(
    monkeypatch,
):
    """Joint coefficients -> Theorem 2 -> invariants: gradient and a Hessian-vector product on
    the unbind route equal the plain-select route."""
    g = torch.Generator().manual_seed(7)
    qc = (0.5 * torch.randn(5, 6, 7, generator=g, dtype=torch.float64)).requires_grad_(True)
    v = torch.randn(qc.shape, generator=g, dtype=torch.float64)

    def grads(threshold):
        monkeypatch.setattr(_se3, "_UNBIND_MIN", threshold)
        state = CHAIN.hyper_state_coeffs(qc)
        loss = state.a(4).pow(2).sum() + state.phi(3).pow(2).sum() + state.phi(4).sum()
        (gr,) = torch.autograd.grad(loss, qc, create_graph=True)
        (hv,) = torch.autograd.grad((gr * v).sum(), qc)
        return gr.detach(), hv

    got, want = grads(0), grads(1 << 60)
    for a, b in zip(got, want, strict=True):
        _close(a, b, torch.float64)


def test_accessors_under_torch_func_and_compile_match_eager(unbind_always):
    c, p = _state((9,), 4, seed=9)

    def loss(c):
        return _invariant_loss(HyperSE3(c, p), 4)

    leaf = c.clone().requires_grad_(True)
    eager = torch.autograd.grad(loss(leaf), leaf)[0]
    torch.testing.assert_close(torch.func.grad(loss)(c), eager, rtol=1e-12, atol=0)
    batched = torch.func.vmap(torch.func.grad(loss))(torch.stack([c, 2 * c]))
    torch.testing.assert_close(batched[0], eager, rtol=1e-12, atol=0)
    compiled = torch.compile(loss, backend="aot_eager", fullgraph=False)
    leaf2 = c.clone().requires_grad_(True)
    got = torch.autograd.grad(compiled(leaf2), leaf2)[0]
    torch.testing.assert_close(got, eager, rtol=1e-12, atol=1e-12)


# -- the fused joint-limit hinges -----------------------------------------------------------


def _hinge_case(dtype, seed=4):
    g = torch.Generator().manual_seed(seed)
    c = torch.randn(4, 2, 9, 7, generator=g, dtype=torch.float64)
    c[0] *= 2.0  # many samples past the position limits, on both sides
    return c.to(dtype)


HINGE_LIMITS = {
    "position": (-torch.linspace(1.0, 2.0, 7), torch.linspace(0.5, 2.5, 7)),
    "velocity": torch.full((7,), 1.5),
    "acceleration": torch.linspace(1.0, 4.0, 7),
    "jerk": torch.full((7,), 10.0),
}


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize(
    "kw",
    [{"reduction": "mean"}, {"reduction": "simpson", "dt": 0.125, "time_dim": 1}],
    ids=["mean", "simpson"],
)
def test_limit_hinges_without_grad_and_with_grad_equal_the_term_by_term_route(
    monkeypatch, dtype, kw
):
    c = _hinge_case(dtype)
    lims = {
        k: (tuple(t.to(dtype) for t in v) if isinstance(v, tuple) else v.to(dtype))
        for k, v in HINGE_LIMITS.items()
    }

    def loss(x):
        return L.joint_limit_penalty(HyperTensor(x), **lims, **kw)

    leaf = c.clone().requires_grad_(True)
    fused = loss(leaf)
    assert "_LimitHingesBackward" in _nodes(fused)
    (g_fused,) = torch.autograd.grad(fused, leaf)
    with torch.no_grad():
        direct = loss(c)
    assert direct.grad_fn is None
    monkeypatch.setattr(L._limits, "_fused_limits", lambda *a: None)
    want = loss(leaf)
    (g_want,) = torch.autograd.grad(want, leaf)
    assert float(want) > 0 and float(g_want.abs().max()) > 0  # hinges active
    _close(direct, want.detach(), dtype)
    _close(fused.detach(), want.detach(), dtype)
    _close(g_fused, g_want, dtype)


def test_limit_hinges_of_one_order_limited_twice_add_up():
    """Two limits on the same order (a direct call of the fused sum) are two hinges: value and
    gradient equal the sum of the two calls with one limit each."""
    c = _hinge_case(torch.float64).requires_grad_(True)
    w = Q.sample_weights(c.shape[1:-1], "mean", None, None, 0, c.dtype, c.device)
    a, b = torch.full((7,), 1.5, dtype=c.dtype), torch.linspace(0.5, 2.0, 7, dtype=c.dtype)
    both = Q.limit_hinge_sum(c, None, [(1, a), (1, b)], w)
    apart = Q.limit_hinge_sum(c, None, [(1, a)], w) + Q.limit_hinge_sum(c, None, [(1, b)], w)
    _close(both.detach(), apart.detach(), c.dtype)
    _close(torch.autograd.grad(both, c)[0], torch.autograd.grad(apart, c)[0], c.dtype)

    def twice(x):
        return Q.limit_hinge_sum(x, None, [(1, a), (1, b)], w)

    # velocities with |d| in [2.2, 3]: both hinges active, away from their kinks (|d| = L <= 2)
    g = torch.Generator().manual_seed(5)
    x = torch.randn(2, 3, 7, generator=g, dtype=torch.float64)
    x[1] = x[1].sign() * (2.2 + 0.8 * torch.rand(3, 7, generator=g, dtype=torch.float64))
    assert torch.autograd.gradcheck(twice, (x.requires_grad_(True),))
    assert torch.autograd.gradgradcheck(twice, (x,))


@pytest.mark.parametrize("batch", [(), (1,), (3, 1, 2)])
def test_point_penalty_on_other_batch_shapes_equals_the_op_by_op_route(op_by_op, batch):
    c, p = _state(batch, 4, seed=11)
    c.requires_grad_(True)
    p.requires_grad_(True)
    r = torch.randn((*batch, 3), generator=torch.Generator().manual_seed(12), dtype=c.dtype)
    r.requires_grad_(True)
    for point in (None, r):

        def loss(point=point):
            return L.snap_penalty(HyperSE3(c, p), point=point)

        got = torch.autograd.grad(loss(), (c, p, r), allow_unused=True)
        with op_by_op():
            want = torch.autograd.grad(loss(), (c, p, r), allow_unused=True)
        for a, b in zip(got, want, strict=True):
            assert (a is None) == (b is None)
            if a is not None:
                _close(a, b, c.dtype)


@pytest.mark.parametrize("j", range(1, 7))
@pytest.mark.parametrize("dtype", DTYPES)
def test_derivative_penalty_without_grad_equals_the_op_by_op_route(op_by_op, j, dtype):
    g = torch.Generator().manual_seed(13)
    c = torch.randn(7, 2, 9, 7, generator=g, dtype=torch.float64).to(dtype)
    comp = torch.linspace(0.5, 2.0, 7, dtype=dtype)
    for w in (None, comp):

        def loss(w=w):
            kw = {"reduction": "simpson", "dt": 0.125, "time_dim": 1}
            return L.derivative_penalty(HyperTensor(c), j, weights=w, **kw)

        with op_by_op():
            want = loss()
        for ctx in (torch.no_grad, torch.inference_mode, torch.enable_grad):
            with ctx():
                got = loss()
            assert got.grad_fn is None
            _close(got, want, dtype)
