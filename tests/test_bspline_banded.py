"""The banded basis route of BSpline: against scipy, the hyper route, the dense basis and
central differences; which route "auto" takes; transforms, compile, policies, layouts."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.interpolate import BSpline as SciBSpline

import torch_hyper as th
from torch_hyper.trajectory import BASIS_CACHE, BSpline, _banded
from torch_hyper.trajectory._banded import banded_route, build_banded

from ._refs import compiled_matches_eager

torch.set_default_dtype(torch.float64)


def _gen(seed):
    return torch.Generator().manual_seed(seed)


@pytest.fixture
def routes(monkeypatch):
    """Counts the banded contractions (every call of the banded route runs one)."""
    counts = {"banded": 0}
    contract = _banded.contract_banded

    def counting(*a, **k):
        counts["banded"] += 1
        return contract(*a, **k)

    monkeypatch.setattr(_banded, "contract_banded", counting)
    return counts


@pytest.fixture
def force_banded(monkeypatch, routes):
    """``"auto"`` takes the banded route at every size (where it applies)."""
    monkeypatch.setattr(BSpline, "_prefers_banded", lambda self, t: True)
    return routes


def _times(spl, g, n=40, outside=True):
    """Random unsorted times with repeats, every knot, both ends, and outside times."""
    T = spl.duration
    t = torch.rand(n, generator=g) * T
    t = torch.cat([t, t[:5], spl.knots, torch.tensor([T, 0.0, T])])
    if outside and spl.outside != "raise":
        t = torch.cat([t, torch.tensor([-0.3, T + 0.2, -1e-9, T + 1e-9])])
    return t[torch.randperm(len(t), generator=g)]


def _scipy_reference(spl, times, j):
    """Derivative j at ``times`` by scipy, with the hold policy's constant ends."""
    cp = spl.control_points.detach().numpy()
    ref = SciBSpline(spl.knots.numpy(), cp, spl.degree)
    x = times.numpy()
    want = ref.derivative(j)(x) if j <= spl.degree else np.zeros((len(x), cp.shape[1]))
    if spl.outside == "hold":
        late, early = x > spl.duration, x < 0.0
        want[late] = cp[-1] if j == 0 else 0.0
        want[early] = cp[0] if j == 0 else 0.0
    return want


@pytest.mark.parametrize("order", range(7))  # 0: plain time
@pytest.mark.parametrize("degree", [1, 2, 3, 5, 7])
@pytest.mark.parametrize(
    "outside,side", [("raise", "right"), ("hold", "left"), ("extrapolate", "right")]
)
def test_banded_equals_scipy_and_the_hyper_route(order, degree, outside, side, force_banded):
    g = _gen(10 * degree + order)
    spl = BSpline(torch.randn(degree + 9, 3, generator=g), degree, 2.3, outside=outside, side=side)
    times = _times(spl, g)
    t = times if order == 0 else th.variable(times, order)
    got = spl(t)
    assert force_banded["banded"] == 1
    ref = spl(t, method="hyper")
    got_c = got.coeffs if order else got.unsqueeze(0)
    ref_c = ref.coeffs if order else ref.unsqueeze(0)
    scale = 1.0 + ref_c.abs().amax(dim=(1, 2), keepdim=True)
    torch.testing.assert_close(got_c / scale, ref_c / scale, rtol=0, atol=1e-13)
    for j in range(order + 1):
        mine = (got.derivative(j) if order else got).numpy()
        want = _scipy_reference(spl, times, j)
        if side == "left":
            # scipy sends knot times right; the jump of derivative d at interior knots differs
            keep = ~np.isin(times.numpy(), spl.knots[spl.degree + 1 : -spl.degree - 1].numpy())
            if j < degree:
                keep[:] = True
            mine, want = mine[keep], want[keep]
        s = max(1.0, float(np.abs(want).max()))
        np.testing.assert_allclose(mine, want, rtol=1e-10, atol=1e-11 * s)
        if j > degree:
            assert not np.any(mine), "derivatives above the degree vanish"


def test_outside_raise_gives_the_hyper_routes_error(force_banded):
    spl = BSpline(torch.randn(8, 2, generator=_gen(1)), 3, 1.0)
    t = th.variable(torch.tensor([0.2, 1.25, 0.4]), 3)
    with pytest.raises(ValueError) as hyper_err:
        spl(t, method="hyper")
    with pytest.raises(ValueError) as banded_err:
        spl(t)
    assert str(banded_err.value) == str(hyper_err.value) and "outside [0, 1.0]" in str(
        banded_err.value
    )
    assert force_banded["banded"] == 0


def test_large_grid_takes_the_banded_route_and_caches_it(routes):
    """2e5 samples, order 4, 16 control points: the dense basis (1.6e7 elements) is over the
    cache bound, where "auto" used to evaluate in hyper arithmetic."""
    g = _gen(2)
    cp = torch.randn(16, 3, generator=g)
    spl = BSpline(cp, 3, 2.0)
    times = torch.rand(200_000, generator=g) * 2.0
    times[:3] = torch.tensor([0.0, 2.0, float(spl.knots[6])])
    t = th.variable(times, 4)
    assert t.numel() * 5 * 16 > BASIS_CACHE.max_entry_elements
    BASIS_CACHE.clear()
    q = spl(t)
    assert routes["banded"] == 1
    (entry,) = BASIS_CACHE._entries
    assert entry[0][0][-1] == "banded" and isinstance(entry[2], tuple)
    hits = BASIS_CACHE.hits
    q2 = spl(th.variable(times.clone(), 4))
    assert BASIS_CACHE.hits == hits + 1 and routes["banded"] == 2
    torch.testing.assert_close(q2.coeffs, q.coeffs, rtol=0, atol=0)
    ref = SciBSpline(spl.knots.numpy(), cp.numpy(), 3)
    for j in range(5):
        want = ref.derivative(j)(times.numpy()) if j <= 3 else np.zeros((len(times), 3))
        np.testing.assert_allclose(q.derivative(j).numpy(), want, rtol=1e-10, atol=1e-10)
    hyper = spl(t, method="hyper")
    torch.testing.assert_close(q.coeffs, hyper.coeffs, rtol=1e-12, atol=1e-12)
    BASIS_CACHE.clear()


def test_policy_prefers_banded_where_measured_cheaper():
    cp = torch.zeros(16, 2)
    small, mid = th.variable(torch.rand(101), 4), th.variable(torch.rand(10_000), 4)
    assert not BSpline(cp, 7, 1.0)._prefers_banded(small)  # dense is cheaper there
    assert BSpline(cp, 7, 1.0)._prefers_banded(mid)  # m = 2(d+1): banded from 2^18 elements
    assert not BSpline(cp[:8], 7, 1.0)._prefers_banded(mid)  # m = d+1: one piece, dense
    big = th.variable(torch.rand(60_000), 4)  # dense basis 2.4e6 > 2^21 elements
    assert BSpline(cp[:8], 7, 1.0)._prefers_banded(big)


@pytest.mark.parametrize("degree", [3, 7])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_float32_and_float64(dtype, degree, force_banded):
    """Against the float64 evaluation: the banded route's rounding is at most twice that of the
    hyper route in the same dtype (plus 64 float64 ulp of the scale), and scipy agrees."""
    g = _gen(3)
    cp = torch.randn(12, 2, generator=g, dtype=dtype)
    spl = BSpline(cp, degree, 1.5, outside="hold")
    times = _times(spl, g).to(dtype)
    q = spl(th.variable(times, 4))
    assert q.dtype == dtype and force_banded["banded"] == 1
    spl64 = BSpline(cp.double(), degree, 1.5, outside="hold")
    truth = spl64(th.variable(times.double(), 4), method="hyper").coeffs
    scale = 1.0 + truth.abs().amax(dim=(1, 2), keepdim=True)
    err = ((q.coeffs.double() - truth) / scale).abs().max()
    err_hyper = (spl(th.variable(times, 4), method="hyper").coeffs.double() - truth) / scale
    eps = torch.finfo(dtype).eps
    assert err <= 2 * err_hyper.abs().max() + 64 * torch.finfo(torch.float64).eps
    # derivative `degree` jumps at interior knots, which float32 rounds to either side
    near_knot = (times.double()[:, None] - spl64.knots[None, :]).abs().amin(-1) < 1e-6
    for j in range(5):
        keep = (~near_knot if j >= degree else torch.ones_like(near_knot)).numpy()
        want = _scipy_reference(spl64, times.double(), j)[keep]
        s = max(1.0, float(np.abs(want).max()))
        got = q.derivative(j).double().numpy()[keep]
        np.testing.assert_allclose(got, want, atol=200 * eps * s)


def test_gradient_is_the_dense_basis_contraction_and_central_differences(force_banded):
    g = _gen(4)
    cp = torch.randn(14, 3, generator=g)
    spl = BSpline(cp, 7, 2.0, outside="extrapolate")
    times = _times(spl, g)
    t = th.variable(times, 5)
    w = torch.randn(6, len(times), 3, generator=g)

    def loss(c):
        return (BSpline(c, 7, 2.0, outside="extrapolate")(t).coeffs * w).sum()

    leaf = cp.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(loss(leaf), leaf)
    assert force_banded["banded"] == 1
    basis = spl.basis(t)  # the public basis stays dense
    assert basis.shape == (6, len(times), 14)
    torch.testing.assert_close(grad, torch.einsum("ktm,ktn->mn", basis, w), rtol=1e-12, atol=1e-12)
    eps, fd = 1e-3, torch.zeros_like(cp)
    for i in range(cp.shape[0]):
        for k in range(cp.shape[1]):
            e = torch.zeros_like(cp)
            e[i, k] = eps
            fd[i, k] = (loss(cp + e) - loss(cp - e)) / (2 * eps)
    torch.testing.assert_close(grad, fd, rtol=1e-8, atol=1e-8)


def test_gradcheck_small(force_banded):
    g = _gen(5)
    t = th.variable(torch.tensor([0.0, 0.3, 0.3, 0.5, 1.0, 0.71]), 3)

    def f(c):
        return BSpline(c, 3, 1.0)(t).coeffs

    cp = torch.randn(6, 2, generator=g, requires_grad=True)
    assert torch.autograd.gradcheck(f, (cp,))
    assert torch.autograd.gradgradcheck(f, (cp,))
    assert force_banded["banded"] > 0


def test_torch_func_grad_and_vmap_against_a_loop(force_banded):
    times = _times(BSpline(torch.zeros(10, 2), 7, 2.0), _gen(6), outside=False)
    cps = torch.randn(3, 10, 2, generator=_gen(7))
    w = torch.randn(5, len(times), 2, generator=_gen(8))

    def loss(cp):
        return (BSpline(cp, 7, 2.0).sample(times, 4).coeffs * w).square().sum()

    loop = []
    for c in cps:
        leaf = c.clone().requires_grad_(True)
        loop.append(torch.autograd.grad(loss(leaf), leaf)[0])
    n = force_banded["banded"]
    assert n == 3
    torch.testing.assert_close(torch.func.grad(loss)(cps[1]), loop[1], rtol=1e-12, atol=1e-12)
    vm = torch.func.vmap(torch.func.grad(loss))(cps)
    torch.testing.assert_close(vm, torch.stack(loop), rtol=1e-12, atol=1e-12)
    assert force_banded["banded"] == n + 2
    # the reference: the hyper route's gradient
    leaf = cps[2].clone().requires_grad_(True)
    q = BSpline(leaf, 7, 2.0)(th.variable(times, 4), method="hyper")
    (ref,) = torch.autograd.grad((q.coeffs * w).square().sum(), leaf)
    torch.testing.assert_close(loop[2], ref, rtol=1e-11, atol=1e-11)


def test_torch_compile_matches_eager(force_banded):
    times = _times(BSpline(torch.zeros(10, 2), 5, 2.0), _gen(9), outside=False)
    t = th.variable(times, 4)
    cp = torch.randn(10, 2, generator=_gen(10))
    w = torch.randn(5, len(times), 2, generator=_gen(11))

    def f(c):
        return (BSpline(c, 5, 2.0)(t).coeffs * w).square().sum()

    g_c, leaf = compiled_matches_eager(f, cp)
    assert force_banded["banded"] >= 3
    q = BSpline(leaf, 5, 2.0)(t, method="hyper")
    (g_h,) = torch.autograd.grad((q.coeffs * w).square().sum(), leaf)
    torch.testing.assert_close(g_c, g_h, rtol=1e-11, atol=1e-11)


def test_differentiated_batched_and_inference_mode_times_keep_their_routes(force_banded):
    g = _gen(12)
    cp = torch.randn(10, 2, generator=g)
    spl = BSpline(cp, 5, 2.0)
    ref = SciBSpline(spl.knots.numpy(), cp.numpy(), 5)
    t0 = torch.tensor([0.3, 1.1, 1.7], requires_grad=True)
    q = spl(th.variable(t0, 3))
    (d,) = torch.autograd.grad(q.derivative(2).sum(), t0)
    np.testing.assert_allclose(d.numpy(), ref.derivative(3)(t0.detach().numpy()).sum(-1))
    tt = t0.detach()
    tangent = torch.func.jvp(spl, (tt,), (torch.ones_like(tt),))[1]
    np.testing.assert_allclose(tangent.numpy(), ref.derivative(1)(tt.numpy()))
    # (a batched time needs a policy without a data-dependent check: "extrapolate")
    ext = BSpline(cp, 5, 2.0, outside="extrapolate")
    batched = torch.func.vmap(lambda x: ext(th.variable(x, 2)).coeffs)(tt.reshape(3, 1))
    np.testing.assert_allclose(batched[:, 1, 0].numpy(), ref.derivative(1)(tt.numpy()))
    with torch.inference_mode():
        qi = spl(th.variable(tt, 3))
    np.testing.assert_allclose(qi.derivative(3).numpy(), ref.derivative(3)(tt.numpy()))
    assert force_banded["banded"] == 0


@pytest.mark.parametrize("where", ["one_piece", "uniform", "two_ends"])
def test_layouts_pad_at_most_twice(where, force_banded):
    """Times crowded into one piece take chunks of the mean count; a uniform grid one chunk per
    piece. Either way the padded weights stay within twice the samples (plus one chunk a piece)."""
    g = _gen(13)
    spl = BSpline(torch.randn(20, 2, generator=g), 3, 1.0, outside="hold")
    n = 997
    times = {
        "one_piece": 0.4 + 0.05 * torch.rand(n, generator=g),
        "uniform": torch.linspace(0.0, 1.0, n),
        "two_ends": torch.cat([torch.full((n - 3,), -1.0), torch.tensor([0.5, 2.0, 1.0])]),
    }[where]
    t = th.variable(times, 2)
    weights, rows, windows = build_banded(spl, t)
    chunk = weights.shape[1] // 3
    assert weights.shape[0] * chunk <= 2 * n + spl.n_pieces * chunk
    assert rows.shape == (3 * n,) and windows.shape == (weights.shape[0], 4)
    torch.testing.assert_close(banded_route(spl, t).coeffs, spl(t, method="hyper").coeffs)


def test_empty_and_batched_time_shapes(force_banded):
    spl = BSpline(torch.randn(9, 2, generator=_gen(14)), 3, 1.0)
    assert spl(torch.zeros(0)).shape == (0, 2)
    tb = torch.rand(3, 1, 4, generator=_gen(15))
    q = spl(th.variable(tb, 3))
    assert q.shape == (3, 1, 4, 2)
    torch.testing.assert_close(q.coeffs, spl(th.variable(tb, 3), method="hyper").coeffs)
    torch.testing.assert_close(spl(tb), spl(tb, method="hyper"))
    assert force_banded["banded"] == 3


def test_forward_mode_is_the_map_itself_and_subclasses_keep_hyper(force_banded):
    """The trajectory is linear in the control points: its jvp is the trajectory of the tangent.
    A subclass with its own evaluation is not known to be linear: no banded route."""
    t = th.variable(torch.rand(30, generator=_gen(16)) * 2.0, 4)
    cp, dcp = torch.randn(2, 11, 2, generator=_gen(17))
    _, tangent = torch.func.jvp(lambda c: BSpline(c, 5, 2.0)(t).coeffs, (cp,), (dcp,))
    want = BSpline(dcp, 5, 2.0)(t, method="hyper").coeffs
    torch.testing.assert_close(tangent, want, rtol=1e-12, atol=1e-12)
    assert force_banded["banded"] == 1

    class Doubled(BSpline):
        def _evaluate(self, t):
            return 2.0 * super()._evaluate(t)

    got = Doubled(cp, 5, 2.0)(t).coeffs
    torch.testing.assert_close(got, 2.0 * BSpline(cp, 5, 2.0)(t, method="hyper").coeffs)
    assert force_banded["banded"] == 1
