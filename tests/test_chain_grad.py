"""The fast backward of Theorem 2 (issue 9): the hand-derived adjoint of the buffered plan.

References, all independent of the adjoint: reverse-mode autograd through the out-of-place twin
and through the HyperTensor POE route (``method="poe"``), central finite differences of the exact
loss in float64, ``torch.autograd.gradcheck``, Python loops for ``torch.func.vmap``, eager for
``torch.compile`` and double nested autograd through the POE route for Hessian-vector products.
"""

from __future__ import annotations

import math

import pytest
import torch

import torch_hyper as th
import torch_hyper.chain._backward as backward
from tests._chains import count_runs
from tests._chains import random_chain as _chain
from tests._chains import rel as _rel
from torch_hyper._series import sin_1mcos_nilpotent
from torch_hyper.chain import theorem2_coeffs
from torch_hyper.robots import iiwa7_paper

F64 = torch.float64


def _grads(chain, qc, wh, wp, route, chunk=None):
    """d/dqc of <hc, wh> + <pose, wp> (every coefficient of q) by one route."""
    x = qc.detach().clone().requires_grad_(True)
    if route == "fast":
        axes, points, _, consts = chain._consts(x.dtype, x.device)
        hc, pose = theorem2_coeffs(x, axes, points, chain._revolute, consts=consts, chunk=chunk)
    elif route == "twin":
        consts = chain._consts(x.dtype, x.device)[3]
        hc, pose = backward._twin(x, consts)
    else:
        s = chain.hyper_state(th.HyperTensor.from_coeffs(x), method="poe")
        hc, pose = s.coeffs, s.pose[..., :3, :]
    (g,) = torch.autograd.grad((hc * wh).sum() + (pose * wp).sum(), x)
    return g


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize("batch", [1, 7, 3000])
@pytest.mark.parametrize("save", [True, False])
def test_fast_backward_matches_autograd_twin(order, batch, save, monkeypatch):
    """Every coefficient's gradient, with random cotangents on h and the pose; both tape modes.

    B = 3000 crosses the default chunk (two chunks of 1504 lanes, stale lanes in the last).
    """
    monkeypatch.setattr(backward, "SAVE_BYTES", 1 << 40 if save else 0)
    monkeypatch.setattr(backward, "SAVE_CHUNK_BYTES", 1 << 40)
    chain = _chain(6, seed=order, prismatic=(1, 4))
    gen = torch.Generator().manual_seed(10 * order + batch)
    qc = torch.randn(order + 1, batch, 6, generator=gen, dtype=F64)
    wh = torch.randn(order + 1, batch, 3, 4, generator=gen, dtype=F64)
    wp = torch.randn(batch, 3, 4, generator=gen, dtype=F64)
    fast = _grads(chain, qc, wh, wp, "fast")
    assert _rel(fast, _grads(chain, qc, wh, wp, "twin")) < 1e-12
    if batch <= 7:
        assert _rel(fast, _grads(chain, qc, wh, wp, "poe")) < 1e-11


@pytest.mark.parametrize("chunk", [1, 3, 16])
@pytest.mark.parametrize("prismatic", [(), (0,), (0, 2, 3)])
def test_small_chunks_and_joint_mixes(chunk, prismatic):
    """Chunk boundaries at every lane count, all-revolute and prismatic-first chains."""
    chain = _chain(4, seed=7, prismatic=prismatic)
    gen = torch.Generator().manual_seed(3)
    qc = torch.randn(5, 37, 4, generator=gen, dtype=F64)
    wh = torch.randn(5, 37, 3, 4, generator=gen, dtype=F64)
    wp = torch.randn(37, 3, 4, generator=gen, dtype=F64)
    ref = _grads(chain, qc, wh, wp, "poe")
    assert _rel(_grads(chain, qc, wh, wp, "fast", chunk=chunk), ref) < 1e-11


@pytest.mark.parametrize("order", [0, 1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize("batch", [1, 7, 3000])
def test_float32_backward(order, batch):
    """float32 adjoint vs the float64 reference (and vs the float32 twin)."""
    chain = _chain(7, seed=1, prismatic=(3,))
    gen = torch.Generator().manual_seed(order)
    qc = torch.randn(order + 1, batch, 7, generator=gen, dtype=F64) * 0.5
    wh = torch.randn(order + 1, batch, 3, 4, generator=gen, dtype=F64)
    wp = torch.randn(batch, 3, 4, generator=gen, dtype=F64)
    ref = _grads(chain, qc, wh, wp, "twin")
    f32 = [t.float() for t in (qc, wh, wp)]
    fast = _grads(chain, *f32, "fast")
    assert fast.dtype == torch.float32
    assert _rel(fast.double(), ref) < 2e-5
    assert _rel(fast, _grads(chain, *f32, "twin")) < 2e-5


def _exact_loss(chain, qc):
    """sum |a_K|^2 + |Phi_K|^2 of the hyper-state (the issue's benchmark loss)."""
    s = chain.hyper_state_coeffs(qc)
    k = qc.shape[0] - 1
    return s.a(k).pow(2).sum() + s.phi(k).pow(2).sum()


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 6])
def test_gradient_of_exact_loss_matches_central_differences(order):
    chain = _chain(4, seed=20 + order, prismatic=(2,))
    gen = torch.Generator().manual_seed(order)
    qc = torch.randn(order + 1, 2, 4, generator=gen, dtype=F64) * 0.7
    x = qc.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(_exact_loss(chain, x), x)
    eps = 1e-6
    fd = torch.zeros_like(qc)
    with torch.no_grad():
        for idx in range(qc.numel()):
            e = torch.zeros(qc.numel(), dtype=F64)
            e[idx] = eps
            e = e.reshape(qc.shape)
            fd.view(-1)[idx] = (_exact_loss(chain, qc + e) - _exact_loss(chain, qc - e)) / (2 * eps)
    assert _rel(g, fd) < 1e-7


def test_gradcheck_small_case():
    chain = _chain(3, seed=5, prismatic=(1,))
    axes, points, _, consts = chain._consts(F64, torch.device("cpu"))
    qc = torch.randn(4, 3, 3, dtype=F64, generator=torch.Generator().manual_seed(0))
    qc.requires_grad_(True)

    def f(x):
        return theorem2_coeffs(x, axes, points, chain._revolute, consts=consts, chunk=2)

    assert torch.autograd.gradcheck(f, (qc,))


def test_network_upstream_of_q_gets_correct_gradients():
    """Plain parameters (a small network producing q, and a weight used after) vs the POE route."""
    chain = _chain(4, seed=11, prismatic=(3,))
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(2, 8), torch.nn.Tanh(), torch.nn.Linear(8, 5 * 4))
    net = net.to(F64)
    scale = torch.nn.Parameter(torch.tensor(1.3, dtype=F64))
    inputs = torch.randn(9, 2, dtype=F64)

    def loss(method):
        qc = net(inputs).reshape(9, 5, 4).permute(1, 0, 2)
        s = chain.hyper_state(th.HyperTensor.from_coeffs(qc), method=method)
        return scale * s.a(4).pow(2).sum() + (scale * s.phi(2)).pow(2).sum() + s.pose.sum()

    params = [*net.parameters(), scale]
    g_fast = torch.autograd.grad(loss("theorem2"), params)
    g_ref = torch.autograd.grad(loss("poe"), params)
    for a, b in zip(g_fast, g_ref, strict=True):
        assert _rel(a, b) < 1e-10


def test_torch_func_grad_and_vmap_match_a_loop():
    chain = iiwa7_paper()
    gen = torch.Generator().manual_seed(1)
    qcs = torch.randn(3, 5, 4, 7, generator=gen, dtype=F64) * 0.5  # 3 problems of 4 samples

    def loss(qc):
        return _exact_loss(chain, qc)

    loop = []
    for i in range(3):
        x = qcs[i].clone().requires_grad_(True)
        loop.append(torch.autograd.grad(loss(x), x)[0])
    loop_t = torch.stack(loop)
    assert _rel(torch.func.grad(loss)(qcs[0]), loop_t[0]) < 1e-12
    assert _rel(torch.func.vmap(torch.func.grad(loss))(qcs), loop_t) < 1e-12


def test_torch_compile_aot_eager_matches_eager():
    chain = _chain(3, seed=2, prismatic=(2,))
    qc = torch.randn(4, 6, 3, dtype=F64, generator=torch.Generator().manual_seed(4))

    def loss(x):
        return _exact_loss(chain, x) * 0.5 + x.pow(2).sum()

    compiled = torch.compile(loss, backend="aot_eager")
    x1, x2 = qc.clone().requires_grad_(True), qc.clone().requires_grad_(True)
    v1, v2 = loss(x1), compiled(x2)
    torch.testing.assert_close(v2, v1, rtol=1e-12, atol=0)
    v1.backward()
    v2.backward()
    torch.testing.assert_close(x2.grad, x1.grad, rtol=1e-12, atol=1e-14)


def test_hessian_vector_product_matches_double_nested_autograd():
    """create_graph=True through the fast path: exact second order (the backward runs the twin).

    Reference: double reverse mode through the HyperTensor POE route. Also torch.func's HVP
    (forward over reverse), which routes to the twin.
    """
    chain = _chain(4, seed=8, prismatic=(1,))
    gen = torch.Generator().manual_seed(2)
    qc = torch.randn(4, 3, 4, generator=gen, dtype=F64) * 0.6
    v = torch.randn(4, 3, 4, generator=gen, dtype=F64)

    def loss_poe(x):
        s = chain.hyper_state(th.HyperTensor.from_coeffs(x), method="poe")
        return s.a(3).pow(2).sum() + s.phi(3).pow(2).sum()

    def hvp_autograd(f):
        x = qc.clone().requires_grad_(True)
        (g,) = torch.autograd.grad(f(x), x, create_graph=True)
        (hv,) = torch.autograd.grad((g * v).sum(), x)
        return hv

    ref = hvp_autograd(loss_poe)
    assert ref.abs().max() > 1e-3
    assert _rel(hvp_autograd(lambda x: _exact_loss(chain, x)), ref) < 1e-10
    _, hv_func = torch.func.jvp(torch.func.grad(lambda x: _exact_loss(chain, x)), (qc,), (v,))
    assert _rel(hv_func, ref) < 1e-10


def test_geometry_requiring_grad_takes_the_twin():
    """Gradients w.r.t. the screw axes and points (autograd twin) vs central differences."""
    chain = _chain(3, seed=4, prismatic=(1,))
    axes = chain.axes.requires_grad_(True)
    points = chain.points.requires_grad_(True)
    qc = torch.randn(3, 2, 3, dtype=F64, generator=torch.Generator().manual_seed(5))
    rev = chain._revolute

    def f(a, p):
        hc, pose = theorem2_coeffs(qc, a, p, rev)
        return hc[2].pow(2).sum() + pose.sum()

    ga, gp = torch.autograd.grad(f(axes, points), (axes, points))
    eps = 1e-6
    with torch.no_grad():
        for g, which in ((ga, 0), (gp, 1)):
            for idx in range(9):
                e = torch.zeros(9, dtype=F64)
                e[idx] = eps
                e = e.reshape(3, 3)
                args_p = (axes + e, points) if which == 0 else (axes, points + e)
                args_m = (axes - e, points) if which == 0 else (axes, points - e)
                fd = (f(*args_p) - f(*args_m)) / (2 * eps)
                assert abs(g.view(-1)[idx] - fd) < 1e-7 * (1 + abs(fd))


def test_empty_batch_and_order_zero():
    chain = _chain(3, seed=1)
    x = torch.randn(3, 0, 3, dtype=F64).requires_grad_(True)
    (g,) = torch.autograd.grad(chain.hyper_state_coeffs(x).coeffs.sum(), x, allow_unused=True)
    assert g is None or g.shape == x.shape
    gen = torch.Generator().manual_seed(0)
    qc = torch.randn(1, 5, 3, generator=gen, dtype=F64)  # order 0: only the pose
    wh = torch.randn(1, 5, 3, 4, generator=gen, dtype=F64)
    wp = torch.randn(5, 3, 4, generator=gen, dtype=F64)
    assert _rel(_grads(chain, qc, wh, wp, "fast"), _grads(chain, qc, wh, wp, "twin")) < 1e-12


def test_nilpotent_series_kernel_matches_nested_autograd():
    """sin and 1 - cos of a nilpotent series against derivatives of sin(x(t)) by autograd."""
    from tests._refs import nested_derivatives

    order = 7
    c = torch.randn(order, dtype=F64, generator=torch.Generator().manual_seed(0))

    def x_of_t(t):  # x(t) = sum_j c_j t^j, j = 1..K: x(0) = 0
        return sum(c[j - 1] * t**j for j in range(1, order + 1))

    s, d = sin_1mcos_nilpotent(c.reshape(order, 1))
    fact = torch.tensor([float(math.factorial(j)) for j in range(1, order + 1)], dtype=F64)
    ref_s = nested_derivatives(lambda t: torch.sin(x_of_t(t)), 0.0, order)[1:] / fact
    ref_d = nested_derivatives(lambda t: 1 - torch.cos(x_of_t(t)), 0.0, order)[1:] / fact
    assert _rel(s.flatten(), ref_s) < 1e-12
    assert _rel(d.flatten(), ref_d) < 1e-12


def test_inference_mode_first_call_does_not_poison_the_caches():
    """Plans and constants built under inference_mode still serve plain and autograd calls."""
    chain = _chain(3, seed=6, prismatic=(2,))
    qc = torch.randn(3, 4, 3, dtype=F64, generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        first = chain.hyper_state_coeffs(qc).coeffs
    assert _rel(chain.hyper_state_coeffs(qc).coeffs, first.clone()) == 0.0
    wh = torch.ones(3, 4, 3, 4, dtype=F64)
    wp = torch.ones(4, 3, 4, dtype=F64)
    assert _rel(_grads(chain, qc, wh, wp, "fast"), _grads(chain, qc, wh, wp, "poe")) < 1e-11


@pytest.mark.parametrize("save", [True, False])
@pytest.mark.parametrize("batch, chunk", [(7, None), (50, 16), (3000, None)])
def test_interleaved_calls_and_retained_graph(save, batch, chunk, monkeypatch):
    """Tapes left in the plan's buffers are used only by the call that wrote them.

    Two forwards on the same plan, then their backwards in both orders and a second backward
    of a retained graph, and a forward followed by a no-grad call on the same plan before its
    backward: every gradient equals the autograd twin's (a stale or foreign tape would give
    another chunk's or call's numbers).
    """
    monkeypatch.setattr(backward, "SAVE_BYTES", 1 << 40 if save else 0)
    monkeypatch.setattr(backward, "SAVE_CHUNK_BYTES", 1 << 40)
    chain = _chain(5, seed=11, prismatic=(2,))
    gen = torch.Generator().manual_seed(batch)
    axes, points, _, consts = chain._consts(F64, torch.device("cpu"))
    calls = []
    for _ in range(2):
        qc = torch.randn(5, batch, 5, generator=gen, dtype=F64)
        wh = torch.randn(5, batch, 3, 4, generator=gen, dtype=F64)
        wp = torch.randn(batch, 3, 4, generator=gen, dtype=F64)
        x = qc.clone().requires_grad_(True)
        hc, pose = theorem2_coeffs(x, axes, points, chain._revolute, consts=consts, chunk=chunk)
        loss = (hc * wh).sum() + (pose * wp).sum()
        calls.append((x, loss, _grads(chain, qc, wh, wp, "twin"), (wh, wp)))
    for x, loss, ref, _ in reversed(calls):
        (g,) = torch.autograd.grad(loss, x, retain_graph=True)
        assert _rel(g, ref) < 1e-12
    for x, loss, ref, _ in calls:
        (g,) = torch.autograd.grad(loss, x)
        assert _rel(g, ref) < 1e-12
    x, _, ref, (wh, wp) = calls[0]
    hc, pose = theorem2_coeffs(x, axes, points, chain._revolute, consts=consts, chunk=chunk)
    with torch.no_grad():
        other = torch.randn(5, batch, 5, generator=gen, dtype=F64)
        theorem2_coeffs(other, axes, points, chain._revolute, consts=consts, chunk=chunk)
    (g,) = torch.autograd.grad((hc * wh).sum() + (pose * wp).sum(), x)
    assert _rel(g, ref) < 1e-12


def test_last_chunk_in_place_after_the_forward(monkeypatch):
    """A backward right after its forward finds its last chunk in place (no rerun) and is exact."""
    chain = _chain(4, seed=2)
    gen = torch.Generator().manual_seed(0)
    qc = torch.randn(4, 40, 4, generator=gen, dtype=F64)
    wh = torch.randn(4, 40, 3, 4, generator=gen, dtype=F64)
    wp = torch.randn(40, 3, 4, generator=gen, dtype=F64)
    ref = _grads(chain, qc, wh, wp, "twin")
    monkeypatch.setattr(backward, "SAVE_BYTES", 0)
    runs = count_runs(monkeypatch, chain, 3)
    fast = _grads(chain, qc, wh, wp, "fast", chunk=16)  # 3 chunks of 16 lanes
    assert _rel(fast, ref) < 1e-12
    # forward: 3 runs (the last taped); backward: reruns of the first two chunks only
    assert runs == [False, False, True, "rerun", "rerun"]


@pytest.mark.parametrize("batch, chunk, runs_expected", [(3000, None, 2), (50, 16, 4)])
def test_default_tape_policy_keeps_every_chunk_in_a_tape_slot(
    batch, chunk, runs_expected, monkeypatch
):
    """Default budget: every chunk's partial products stay in a tape slot of the pool (chunks of
    1504 and of 16 lanes): the backward reruns no forward and gives the twin's gradient."""
    chain = _chain(4, seed=5)
    gen = torch.Generator().manual_seed(1)
    qc = torch.randn(5, batch, 4, generator=gen, dtype=F64)
    wh = torch.randn(5, batch, 3, 4, generator=gen, dtype=F64)
    wp = torch.randn(batch, 3, 4, generator=gen, dtype=F64)
    ref = _grads(chain, qc, wh, wp, "twin")
    runs = count_runs(monkeypatch, chain, 4)  # forward runs and reruns alike
    assert _rel(_grads(chain, qc, wh, wp, "fast", chunk=chunk), ref) < 1e-12
    assert len(runs) == runs_expected


def test_hessian_vector_product_of_plain_forward_kinematics():
    """Second order through the plain (order-0) kernel, whose h stack is a constant: the twin's
    backward differentiates only what depends on q. Reference: double reverse mode through
    the HyperTensor POE route (``transform``) at order 1, its coefficient 0."""
    chain = _chain(5, seed=9, prismatic=(2,))
    gen = torch.Generator().manual_seed(3)
    q0 = torch.randn(6, 5, generator=gen, dtype=F64)
    v = torch.randn(6, 5, generator=gen, dtype=F64)

    def hvp(fk):
        x = q0.clone().requires_grad_(True)
        (g,) = torch.autograd.grad(fk(x).pow(2).sum() + x.pow(3).sum(), x, create_graph=True)
        (hv,) = torch.autograd.grad((g * v).sum(), x)
        return hv

    ref = hvp(lambda x: chain.transform(th.variable(x, 1)).coeffs[0])
    assert _rel(hvp(chain.forward_kinematics), ref) < 1e-10
