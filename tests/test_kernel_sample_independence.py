"""Sample independence and non-finite inputs of the fast kernels, forward and backward.

A sample's result and gradient depend on that sample's inputs and cotangent alone: one sample
of ``q`` (any coefficient) or of a cotangent set to NaN, +-inf or a huge value changes no
other sample's value or gradient (bit for bit), at batch sizes on both sides of the fused
small-batch path (512 lanes) and of the chunk boundaries (2048). The poisoned sample gives
what an independent reference gives (the POE route on HyperTensors, pk's own FK on
HyperTensors: NaN where they give NaN). Cotangents that are the same in every sample by
structure (stride 0) and ones that merely happen to be equal in all samples but one give what
per-sample calls give. Results and gradients held from one call (numpy views, detached views,
slices, autograd graphs) survive later calls, pending backwards interleave, double backward
agrees with nested autograd of the reference route, and threads get their own answers.
"""

from __future__ import annotations

import functools
import gc
import threading

import numpy as np
import pytest
import torch

import torch_hyper as th
import torch_hyper.pk as thpk
from torch_hyper import dynamics as D
from torch_hyper.chain import ScrewChain
from torch_hyper.robots import iiwa7
from torch_hyper.robots._generate import branched_tree_urdf

from .test_dynamics import random_tree, tree_urdf

F64, F32 = torch.float64, torch.float32
IIWA = iiwa7()
#: a short serial chain for the batch sizes past one chunk (cheap per sample)
SMALL = ScrewChain(
    [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
    [[0.0, 0.0, 0.0], [0.0, 0.0, 0.3], [0.2, 0.0, 0.5]],
    ["revolute", "revolute", "prismatic"],
)
_TREE_URDF = branched_tree_urdf(3)


@functools.cache
def _pk_chain(which: str, dtype: torch.dtype):
    """A pk chain of its own per dtype (pk's ``Chain.to`` converts in place: a float32 copy
    of a shared chain would send the float64 tests to the lift route)."""
    chain = iiwa7().chain if which == "iiwa" else thpk.build_chain_from_urdf(_TREE_URDF)
    return chain.to(dtype=dtype)


def _huge(dtype: torch.dtype) -> float:
    return 1e300 if dtype == F64 else 3e38


def _poisons(dtype: torch.dtype) -> list[float]:
    return [float("nan"), float("inf"), -float("inf"), _huge(dtype)]


def _same(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Bit for bit, NaN where NaN."""
    return torch.equal(a.isnan(), b.isnan()) and torch.equal(
        torch.nan_to_num(a, 0.0, 1.0, -1.0), torch.nan_to_num(b, 0.0, 1.0, -1.0)
    )


def _close(a: torch.Tensor, b: torch.Tensor, tol: float) -> bool:
    """Equal to ``tol`` (relative to the larger magnitude), with NaN and inf where the other has
    them."""
    if not torch.equal(a.isnan(), b.isnan()) or not torch.equal(a.isinf(), b.isinf()):
        return False
    fin = torch.isfinite(a)
    if not torch.equal(a[~fin & ~a.isnan()], b[~fin & ~b.isnan()]):
        return False
    x, y = a[fin], b[fin]
    scale = max(1.0, float(y.abs().max())) if y.numel() else 1.0
    return bool(((x - y).abs() <= tol * scale).all())


def _others(batch: int, p: int) -> torch.Tensor:
    m = torch.ones(batch, dtype=torch.bool)
    m[p] = False
    return m


def _state(chain: ScrewChain, qc: torch.Tensor, w: torch.Tensor, wp: torch.Tensor, method: str):
    """(hc, pose, dL/dqc) of ``L = <hc, w> + <pose, wp>`` by ``method``."""
    x = qc.clone().requires_grad_(True)
    if method == "theorem2":
        st = chain.hyper_state_coeffs(x)
    else:
        st = chain.hyper_state(th.HyperTensor(x), method="poe")
    (g,) = torch.autograd.grad([st.coeffs, st.pose], x, [w, wp])
    return st.coeffs.detach().clone(), st.pose.detach().clone(), g.clone()


# -- the serial chain: poisoned q ---------------------------------------------------------------

_CHAIN_CASES = [(IIWA.screw_chain, b) for b in (1, 2, 511, 512, 513)] + [
    (SMALL, b) for b in (2047, 2048, 2049, 4097)
]


@pytest.mark.parametrize("dtype", [F64, F32])
@pytest.mark.parametrize(("chain", "batch"), _CHAIN_CASES, ids=lambda v: str(v)[:12])
def test_chain_poisoned_sample_changes_no_other(chain, batch, dtype):
    gen = torch.Generator().manual_seed(batch)
    n = chain.dof
    for order in (0, 1, 4, 5) if batch < 2048 else (0, 4):
        qc = torch.randn(order + 1, batch, n, generator=gen, dtype=F64).to(dtype)
        w = torch.randn(order + 1, batch, 3, 4, generator=gen, dtype=F64).to(dtype)
        wp = torch.randn(batch, 4, 4, generator=gen, dtype=F64).to(dtype)
        h0, p0, g0 = _state(chain, qc, w, wp, "theorem2")
        for val in _poisons(dtype):
            for p in sorted({0, batch // 2, batch - 1}):
                q2 = qc.clone()
                j = int(torch.randint(0, order + 1, (), generator=gen))
                q2[j, p, int(torch.randint(0, n, (), generator=gen))] = val
                h1, p1, g1 = _state(chain, q2, w, wp, "theorem2")
                m = _others(batch, p)
                assert _same(h0[:, m], h1[:, m]) and _same(p0[m], p1[m])
                assert _same(g0[:, m], g1[:, m])
                if abs(val) == _huge(dtype):
                    continue  # both routes round huge products differently: no reference value
                if order == 0:  # no HyperTensor of order 0: the plain pose's NaN pattern
                    pr = chain.forward_kinematics(q2[0, p])
                    assert torch.equal(p1[p].isfinite(), pr.isfinite())
                    continue
                # the poisoned sample: non-finite where the POE route is (a single sample)
                hr, pr, gr = _state(chain, q2[:, p : p + 1], w[:, p : p + 1], wp[p : p + 1], "poe")
                # (entries that are structural constants, h's coefficient 0 = [I | 0] and the
                # zero diagonal of a skew block, stay exact where the reference's h = g~ g^-1
                # spreads the NaN to every entry: compared are the tensors' non-finiteness
                # and the entries finite in both)
                for a, b in ((h1[:, p], hr[:, 0]), (p1[p], pr[0]), (g1[:, p], gr[:, 0])):
                    fin = a.isfinite() & b.isfinite()
                    assert _close(a[fin], b[fin], 1e-4 if dtype == F32 else 1e-9)


def _chain_inputs(batch: int, seed: int):  # noqa: ANN202
    """(chain, q coefficients, cotangents of h and of the pose) at order 4, float64."""
    chain = IIWA.screw_chain if batch < 2048 else SMALL
    gen = torch.Generator().manual_seed(seed)
    qc = torch.randn(5, batch, chain.dof, generator=gen, dtype=F64)
    w = torch.randn(5, batch, 3, 4, generator=gen, dtype=F64)
    wp = torch.randn(batch, 4, 4, generator=gen, dtype=F64)
    return chain, qc, w, wp


@pytest.mark.parametrize("batch", [1, 511, 513, 2049])
def test_chain_batched_equals_per_sample(batch):
    chain, qc, w, wp = _chain_inputs(batch, 7)
    h0, p0, g0 = _state(chain, qc, w, wp, "theorem2")
    for p in sorted({0, batch // 2, batch - 1}):
        h, pp, g = _state(chain, qc[:, p : p + 1], w[:, p : p + 1], wp[p : p + 1], "poe")
        assert _close(h0[:, p], h[:, 0], 1e-12) and _close(p0[p], pp[0], 1e-12)
        assert _close(g0[:, p], g[:, 0], 1e-11)


@pytest.mark.parametrize("batch", [2, 513, 2049])
def test_chain_poisoned_cotangent_changes_no_other(batch):
    chain, qc, w, wp = _chain_inputs(batch, 11)
    *_, g0 = _state(chain, qc, w, wp, "theorem2")
    for val in _poisons(F64):
        for p in (0, batch - 1):
            w2, wp2 = w.clone(), wp.clone()
            w2[2, p, 1, 3] = val
            wp2[p, 0, 0] = val
            *_, g1 = _state(chain, qc, w2, wp2, "theorem2")
            assert _same(g0[:, _others(batch, p)], g1[:, _others(batch, p)])
            *_, gr = _state(chain, qc[:, p : p + 1], w2[:, p : p + 1], wp2[p : p + 1], "poe")
            assert torch.equal(g1[:, p].isfinite(), gr[:, 0].isfinite())


@pytest.mark.parametrize("batch", [3, 600, 2049])
def test_chain_cotangent_layouts(batch):
    """Stride-0, non-contiguous and numpy-backed cotangents give the per-sample gradients."""
    chain = IIWA.screw_chain if batch < 2048 else SMALL
    gen = torch.Generator().manual_seed(5)
    order, n = 3, chain.dof
    qc = torch.randn(order + 1, batch, n, generator=gen, dtype=F64)
    one = torch.randn(order + 1, 1, 3, 4, generator=gen, dtype=F64)
    onep = torch.randn(1, 4, 4, generator=gen, dtype=F64)
    odd = batch // 2
    dense = one.expand(order + 1, batch, 3, 4).clone()
    dense[:, odd] += 1.0  # equal in every sample but one, by value only
    densep = onep.expand(batch, 4, 4).clone()
    layouts = {
        "expanded": (one.expand(order + 1, batch, 3, 4), onep.expand(batch, 4, 4)),
        "equal-but-one": (dense, densep),
        "transposed": (dense.transpose(-1, -2).contiguous().transpose(-1, -2), densep.mT.mT),
        "numpy": (torch.from_numpy(dense.numpy().copy()), torch.from_numpy(densep.numpy().copy())),
    }
    for w, wp in layouts.values():
        *_, g = _state(chain, qc, w, wp, "theorem2")
        for p in sorted({0, odd, batch - 1}):
            wl, wpl = w[:, p : p + 1].contiguous(), wp[p : p + 1].contiguous()
            *_, gr = _state(chain, qc[:, p : p + 1], wl, wpl, "poe")
            assert _close(g[:, p], gr[:, 0], 1e-11)


# -- the frame-tree kernel ----------------------------------------------------------------------


def _tree_fk(chain, qc: torch.Tensor, cot, method: str = "tree"):
    """(results per frame, dL/dqc) for cotangents ``cot(i, coeffs)`` of the frames."""
    x = qc.clone().requires_grad_(True)
    out = thpk.forward_kinematics(chain, th.HyperTensor(x), method=method)
    cs = [v.coeffs for v in out.values()]
    (g,) = torch.autograd.grad(cs, x, [cot(i, c) for i, c in enumerate(cs)])
    return [c.detach().clone() for c in cs], g.clone()


_TREE_CASES = [("iiwa", b) for b in (1, 2, 511, 512, 513, 2049)] + [("tree", b) for b in (300,)]


@pytest.mark.parametrize("dtype", [F64, F32])
@pytest.mark.parametrize(("which", "batch"), _TREE_CASES)
def test_tree_poisoned_sample_changes_no_other(which, batch, dtype):
    chain = _pk_chain(which, dtype)
    n = len(chain.get_joint_parameter_names())
    gen = torch.Generator().manual_seed(batch)
    order = 4 if batch > 1000 else 3
    qc = torch.randn(order + 1, batch, n, generator=gen, dtype=F64).to(dtype)
    cache: dict[tuple[int, int], torch.Tensor] = {}

    def dense(i, c):
        if (i, c.shape[1]) not in cache:
            cache[i, c.shape[1]] = torch.randn(c.shape, generator=gen, dtype=F64).to(dtype)
        return cache[i, c.shape[1]]

    cots = {
        "dense": dense,
        "sum": lambda i, c: torch.ones((), dtype=dtype).expand(c.shape),
        "mixed": lambda i, c: dense(i, c)[:, :1].expand(c.shape) if i % 2 else dense(i, c),
    }
    for cot in cots.values():
        c0, g0 = _tree_fk(chain, qc, cot)
        for val in _poisons(dtype)[::2] if batch > 1000 else _poisons(dtype):
            for p in sorted({0, batch - 1}):
                q2 = qc.clone()
                q2[int(torch.randint(0, order + 1, (), generator=gen)), p, p % n] = val
                c1, g1 = _tree_fk(chain, q2, cot)
                m = _others(batch, p)
                assert all(_same(a[:, m], b[:, m]) for a, b in zip(c0, c1))
                assert _same(g0[:, m], g1[:, m])
    # the poisoned sample against pk's own FK on HyperTensors (one sample)
    q2 = qc[:, :1].clone()
    q2[1 % (order + 1), 0, 0] = float("nan")
    q2[0, 0, n - 1] = float("inf")
    c1, g1 = _tree_fk(chain, q2, dense)
    cr, gr = _tree_fk(chain, q2, dense, method="lift")
    for a, b in [*zip(c1, cr), (g1, gr)]:  # (constant bottom rows stay exact: see above)
        fin = a.isfinite() & b.isfinite()
        assert _close(a[fin], b[fin], 1e-4 if dtype == F32 else 1e-9)


@pytest.mark.parametrize(("which", "batch"), [("iiwa", 2), ("iiwa", 513), ("tree", 300)])
def test_tree_cotangent_structure_not_values(which, batch):
    """One-lane reading of cotangents is for stride 0 only: equal-but-one cotangents (by value),
    a NaN in one sample's cotangent, non-contiguous and numpy-backed ones give the per-sample
    gradients, and the other samples' gradients stay those of the expanded cotangent."""
    chain = _pk_chain(which, F64)
    n = len(chain.get_joint_parameter_names())
    gen = torch.Generator().manual_seed(3)
    order = 3
    qc = torch.randn(order + 1, batch, n, generator=gen, dtype=F64)
    base: dict[int, torch.Tensor] = {}

    def expanded(i, c):
        if i not in base:
            base[i] = torch.randn((c.shape[0], 1) + c.shape[2:], generator=gen, dtype=F64)
        return base[i].expand(c.shape[0], batch, *c.shape[2:])

    _, g_exp = _tree_fk(chain, qc, expanded)
    odd = batch // 2
    for val in (7.0, float("nan"), float("inf")):

        def one_differs(i, c, val=val):
            w = expanded(i, c).clone()
            if i == 1:
                w[:, odd, 0, 3] = val
            return w

        for layout in ("contiguous", "transposed", "numpy"):

            def cot(i, c, layout=layout, f=one_differs):
                w = f(i, c)
                if layout == "transposed":
                    return w.transpose(-1, -2).contiguous().transpose(-1, -2)
                if layout == "numpy":
                    return torch.from_numpy(np.ascontiguousarray(w.numpy()))
                return w

            _, g = _tree_fk(chain, qc, cot)
            m = _others(batch, odd)
            assert _same(g[:, m], g_exp[:, m])
            _, gr = _tree_fk(
                chain, qc[:, odd : odd + 1], lambda i, c, f=one_differs: f(i, c)[:, odd : odd + 1]
            )
            assert _close(g[:, odd], gr[:, 0], 1e-11)


# -- hyper inverse dynamics ---------------------------------------------------------------------


def _id_grad(model, qc: torch.Tensor, w: torch.Tensor):
    x = qc.clone().requires_grad_(True)
    tau = model.inverse_dynamics_coeffs(x)
    (g,) = torch.autograd.grad(tau, x, w)
    return tau.detach().clone(), g.clone()


@pytest.mark.parametrize("dtype", [F64, F32])
@pytest.mark.parametrize("batch", [1, 513, 2049])
def test_dynamics_poisoned_sample_changes_no_other(batch, dtype):
    model = D.from_urdf(tree_urdf(random_tree(3)), dtype=dtype)
    gen = torch.Generator().manual_seed(batch)
    n, order = model.dof, 4
    qc = torch.randn(order + 1, batch, n, generator=gen, dtype=F64).to(dtype)
    with torch.no_grad():
        shape = model.inverse_dynamics_coeffs(qc).shape
    w = torch.randn(shape, generator=gen, dtype=F64).to(dtype)
    t0, g0 = _id_grad(model, qc, w)
    for val in _poisons(dtype)[:2] + _poisons(dtype)[3:]:
        for p in sorted({0, batch - 1}):
            m = _others(batch, p)
            q2 = qc.clone()
            q2[p % (order + 1), p, p % n] = val
            t1, g1 = _id_grad(model, q2, w)
            assert _same(t0[:, m], t1[:, m]) and _same(g0[:, m], g1[:, m])
            w2 = w.clone()
            w2[:, p] = val
            _, g2 = _id_grad(model, qc, w2)
            assert _same(g0[:, m], g2[:, m])
    # a cotangent the same in every sample (stride 0) against one equal in all but one
    p = batch // 2
    we = w[:, :1].expand(shape)
    _, ge = _id_grad(model, qc, we)
    wd = we.clone()
    wd[:, p] = 3.0
    _, gd = _id_grad(model, qc, wd)
    _, gp = _id_grad(model, qc[:, p : p + 1], wd[:, p : p + 1])
    assert _same(ge[:, _others(batch, p)], gd[:, _others(batch, p)])
    assert _close(gd[:, p], gp[:, 0], 1e-10 if dtype == F64 else 1e-3)


# -- buffer reuse -------------------------------------------------------------------------------

K, B_POOL = 4, 3000  # every frame of the iiwa 7 at 3000 samples: pooled result blocks


def _lift(q: torch.Tensor) -> list[torch.Tensor]:
    out = thpk.forward_kinematics(_pk_chain("iiwa", F64), th.HyperTensor(q), method="lift")
    return [v.coeffs.clone() for v in out.values()]


@pytest.mark.parametrize("how", ["numpy", "detach", "slice", "list"])
def test_held_results_survive_later_calls(how):
    chain = _pk_chain("iiwa", F64)
    gen = torch.Generator().manual_seed(1)
    q1, q2 = (torch.randn(K + 1, B_POOL, 7, generator=gen, dtype=F64) for _ in range(2))
    ref_tree, ref_frame = _lift(q1)[-1], IIWA.screw_chain.transform(th.HyperTensor(q1)).coeffs
    c = list(thpk.forward_kinematics(chain, th.HyperTensor(q1)).values())[-1].coeffs
    f = IIWA.screw_chain.hyper_transform_coeffs(q1)
    wrap = {
        "numpy": lambda t: t.numpy(),
        "detach": lambda t: t.detach(),
        "slice": lambda t: t[:, 5:],
        "list": lambda t: [t],
    }[how]
    held = [wrap(c), wrap(f)]
    del c, f
    gc.collect()
    for _ in range(3):
        thpk.forward_kinematics(chain, th.HyperTensor(q2))
        IIWA.screw_chain.hyper_transform_coeffs(q2)
    for h, ref in zip(held, (ref_tree, ref_frame)):
        got = torch.from_numpy(h) if how == "numpy" else h[0] if how == "list" else h
        assert torch.allclose(got, ref[:, 5:] if how == "slice" else ref, atol=1e-10)


def test_held_gradients_survive_later_calls():
    sc = IIWA.screw_chain
    gen = torch.Generator().manual_seed(2)
    q1, q2 = (torch.randn(K + 1, 5000, 7, generator=gen, dtype=F64) for _ in range(2))
    w = torch.randn(K + 1, 5000, 3, 4, generator=gen, dtype=F64)
    wp = torch.zeros(5000, 4, 4, dtype=F64)
    *_, g_ref = _state(sc, q1, w, wp, "poe")
    x = q1.clone().requires_grad_(True)
    (sc.hyper_state_coeffs(x).coeffs * w).sum().backward()
    held_grad = x.grad
    x2 = q1.clone().requires_grad_(True)
    (g,) = torch.autograd.grad((sc.hyper_state_coeffs(x2).coeffs * w).sum(), x2)
    held_np = g.numpy()
    del g
    for _ in range(3):
        _state(sc, q2, w, wp, "theorem2")
    assert torch.allclose(held_grad, g_ref, atol=1e-9)
    assert torch.allclose(torch.from_numpy(held_np), g_ref, atol=1e-9)


@pytest.mark.parametrize(("ba", "bb"), [(3000, 700), (101, 101)])
def test_interleaved_pending_backwards(ba, bb):
    """Two graphs of one chain pending at once (their results kept only by autograd), each
    backward run twice with retain_graph: every gradient is the reference's."""
    sc, chain = IIWA.screw_chain, _pk_chain("iiwa", F64)
    gen = torch.Generator().manual_seed(ba + bb)
    qa = torch.randn(K + 1, ba, 7, generator=gen, dtype=F64, requires_grad=True)
    qb = torch.randn(K + 1, bb, 7, generator=gen, dtype=F64, requires_grad=True)

    def losses(q, seed, fast):
        g = torch.Generator().manual_seed(seed)
        if fast:
            st = sc.hyper_state_coeffs(q)
            fr = sc.hyper_transform_coeffs(q)
            tr = [v.coeffs for v in thpk.forward_kinematics(chain, th.HyperTensor(q)).values()]
        else:
            st = sc.hyper_state(th.HyperTensor(q), method="poe")
            fr = sc.transform(th.HyperTensor(q)).coeffs
            tr = _lift(q)
        ts = [st.coeffs, st.pose, fr, *tr]
        return [(t * torch.randn(t.shape, generator=g, dtype=F64)).sum() for t in ts]

    refs_a = [torch.autograd.grad(L, qa, retain_graph=True)[0] for L in losses(qa, 1, False)]
    refs_b = [torch.autograd.grad(L, qb, retain_graph=True)[0] for L in losses(qb, 2, False)]
    la, lb = losses(qa, 1, True), losses(qb, 2, True)
    for _ in range(2):
        for i in range(len(la)):
            (gb,) = torch.autograd.grad(lb[i], qb, retain_graph=True)
            (ga,) = torch.autograd.grad(la[i], qa, retain_graph=True)
            assert torch.allclose(ga, refs_a[i], atol=1e-9)
            assert torch.allclose(gb, refs_b[i], atol=1e-9)


@pytest.mark.parametrize("batch", [3, 513])
@pytest.mark.parametrize("route", ["chain", "frame", "tree"])
def test_double_backward_matches_reference(route, batch):
    sc, chain = IIWA.screw_chain, _pk_chain("iiwa", F64)
    gen = torch.Generator().manual_seed(batch)
    order = 4 if batch < 10 else 2  # the reference's double backward is slow
    q = torch.randn(order + 1, batch, 7, generator=gen, dtype=F64, requires_grad=True)
    v = torch.randn(order + 1, batch, 7, generator=gen, dtype=F64)

    def loss(fast: bool) -> torch.Tensor:
        if route == "chain":
            st = sc.hyper_state(th.HyperTensor(q), method="theorem2" if fast else "poe")
            return (st.coeffs**2).sum() + (st.pose**2).sum()
        if route == "frame":
            c = sc.hyper_transform_coeffs(q) if fast else sc.transform(th.HyperTensor(q)).coeffs
            return (c**2).sum()
        out = thpk.forward_kinematics(chain, th.HyperTensor(q), method="tree" if fast else "lift")
        return sum((o.coeffs**2).sum() for o in out.values())  # type: ignore[return-value]

    hvps = []
    for fast in (True, False):
        (g,) = torch.autograd.grad(loss(fast), q, create_graph=True)
        (hv,) = torch.autograd.grad((g * v).sum(), q)
        hvps.append(hv)
    assert torch.allclose(hvps[0], hvps[1], rtol=1e-9, atol=1e-8)


# -- threads ------------------------------------------------------------------------------------


@pytest.mark.parametrize("route", ["chain", "frame", "tree"])
def test_threads_get_their_own_answers(route):
    sc, chain = IIWA.screw_chain, _pk_chain("iiwa", F64)

    def job(q, w):
        x = q.clone().requires_grad_(True)
        if route == "chain":
            c = sc.hyper_state_coeffs(x).coeffs
        elif route == "frame":
            c = sc.hyper_transform_coeffs(x)[:, :, :3]
        else:
            c = list(thpk.forward_kinematics(chain, th.HyperTensor(x)).values())[-1].coeffs[
                :, :, :3
            ]
        (g,) = torch.autograd.grad((c * w).sum(), x)
        return c.detach().clone(), g.clone()

    gen = torch.Generator().manual_seed(9)
    cases = []
    for batch in (100, 700, 2600, 2600):  # two threads on one shape share nothing either
        q = torch.randn(K + 1, batch, 7, generator=gen, dtype=F64)
        w = torch.randn(K + 1, batch, 3, 4, generator=gen, dtype=F64)
        cases.append((q, w, job(q, w)))
    errors: list[str] = []

    def worker(i: int) -> None:
        q, w, (c_ref, g_ref) = cases[i]
        for _ in range(6):
            c, g = job(q, w)
            if not (torch.equal(c, c_ref) and torch.equal(g, g_ref)):
                errors.append(f"thread {i}")

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(len(cases))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
