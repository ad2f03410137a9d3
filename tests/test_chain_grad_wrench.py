"""The wrench adjoint of Theorem 2 and its tape (issue 9): short chains, low orders, the tape.

The adjoint pairs a joint-independent wrench series with each joint's hyper screw
``Ad_(H^(k)(e)) J_k``, kept on the tape by the taped forward. References, independent of the
plan and the adjoint: reverse-mode autograd through the out-of-place twin, central differences
of the exact loss in float64, and (for the tape itself) the screws recovered from forward-mode
derivatives of the twin (``dP_n/dq0_k = J_k P_n``, ``dH/dq0_k = Jh_k H - H J_k``).
"""

from __future__ import annotations

import pytest
import torch

import torch_hyper.chain._adjoint as adjoint
import torch_hyper.chain._backward as backward
import torch_hyper.chain._plan as plan_mod
from tests._chains import random_chain as _chain
from tests._chains import rel as _rel
from torch_hyper.chain import theorem2_coeffs

F64 = torch.float64


def _problem(chain, order, batch, seed, dtype=F64):
    gen = torch.Generator().manual_seed(seed)
    n = chain.dof
    qc = torch.randn(order + 1, batch, n, generator=gen, dtype=F64).to(dtype)
    wh = torch.randn(order + 1, batch, 3, 4, generator=gen, dtype=F64).to(dtype)
    wp = torch.randn(batch, 3, 4, generator=gen, dtype=F64).to(dtype)
    return qc, wh, wp


def _grad(chain, qc, wh, wp, route, chunk=None):
    x = qc.clone().requires_grad_(True)
    axes, points, _, consts = chain._consts(x.dtype, x.device)
    if route == "fast":
        hc, pose = theorem2_coeffs(x, axes, points, chain._revolute, consts=consts, chunk=chunk)
    else:
        hc, pose = backward._twin(x, consts)
    (g,) = torch.autograd.grad((hc * wh).sum() + (pose * wp).sum(), x)
    return g


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("order", [0, 1, 2, 4])
@pytest.mark.parametrize(
    "n, prismatic", [(1, ()), (1, (0,)), (2, ()), (2, (0,)), (2, (0, 1)), (3, (0, 2))]
)
@pytest.mark.parametrize("save", [True, False])
def test_short_chains_low_orders_every_route(fused, order, n, prismatic, save, monkeypatch):
    """n = 1, 2, 3 (prismatic first joint, all prismatic), K = 0, 1, 2, 4, both layouts of plan
    and adjoint; 10 samples in chunks of 4 (two slots or reruns, then the last chunk in place
    with 2 of 4 lanes), then a second backward of the same graph (everything rerun)."""
    monkeypatch.setattr(plan_mod, "FUSE_LANES", 1 << 30 if fused else 0)
    monkeypatch.setattr(adjoint, "FUSE_LANES", 1 << 30 if fused else 0)
    monkeypatch.setattr(backward, "SAVE_BYTES", 1 << 40 if save else 0)
    chain = _chain(n, seed=10 * n + order, prismatic=prismatic)  # fresh chain: fresh plans
    qc, wh, wp = _problem(chain, order, 10, seed=order + n)
    ref = _grad(chain, qc, wh, wp, "twin")
    x = qc.clone().requires_grad_(True)
    axes, points, _, consts = chain._consts(F64, torch.device("cpu"))
    hc, pose = theorem2_coeffs(x, axes, points, chain._revolute, consts=consts, chunk=4)
    loss = (hc * wh).sum() + (pose * wp).sum()
    (g1,) = torch.autograd.grad(loss, x, retain_graph=True)
    (g2,) = torch.autograd.grad(loss, x)
    assert _rel(g1, ref) < 1e-12
    assert _rel(g2, ref) < 1e-12
    assert consts.plan(order, 4).fused == fused


@pytest.mark.parametrize("order", [1, 2, 4])
@pytest.mark.parametrize("prismatic", [(0,), (0, 1)])
def test_prismatic_first_joint_matches_central_differences(order, prismatic):
    """d/dq of the exact loss by central differences (float64), prismatic first joint."""
    chain = _chain(3, seed=order, prismatic=prismatic)
    qc, wh, wp = _problem(chain, order, 3, seed=order)
    axes, points, _, consts = chain._consts(F64, torch.device("cpu"))

    def loss(q: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            hc, pose = theorem2_coeffs(q, axes, points, chain._revolute, consts=consts)
        return (hc * wh).sum() + (pose * wp).sum()

    fast = _grad(chain, qc, wh, wp, "fast")
    step = 1e-5
    fd = torch.zeros_like(qc)
    for idx in range(qc.numel()):
        e = torch.zeros(qc.numel(), dtype=F64)
        e[idx] = step
        e = e.view_as(qc)
        fd.view(-1)[idx] = (loss(qc + e) - loss(qc - e)) / (2 * step)
    assert _rel(fast, fd) < 1e-7


@pytest.mark.parametrize("float32", [False, True])
def test_float32_short_chain(float32):
    """K = 1, n = 2 in float32 against the float32 twin."""
    dtype = torch.float32 if float32 else F64
    chain = _chain(2, seed=3, prismatic=(0,))
    qc, wh, wp = _problem(chain, 1, 9, seed=5, dtype=dtype)
    tol = 2e-5 if float32 else 1e-12
    assert _rel(_grad(chain, qc, wh, wp, "fast", chunk=4), _grad(chain, qc, wh, wp, "twin")) < tol


def _hyper_screws_by_jvp(chain, qc):
    """(n, K+1, 2, 3, B) ``Ad_(H^(k)(e)) J_k`` and (B, 3, 4) ``P_n`` from jvps of the twin."""
    order, batch, n = qc.shape
    order -= 1
    consts = chain._consts(F64, torch.device("cpu"))[3]
    hc, pose = backward._twin(qc, consts)
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=F64).expand(batch, 1, 4)
    p44 = torch.cat([pose, bottom], 1)
    h44 = torch.cat([hc, torch.zeros(order + 1, batch, 1, 4, dtype=F64)], 2)
    h44[0, :, 3, 3] = 1.0
    out = torch.zeros(n, order + 1, 2, 3, batch, dtype=F64)
    for k in range(n):
        tangent = torch.zeros_like(qc)
        tangent[0, :, k] = 1.0
        _, (dh, dp) = torch.func.jvp(lambda q: backward._twin(q, consts), (qc,), (tangent,))
        dp44 = torch.cat([dp, torch.zeros(batch, 1, 4, dtype=F64)], 1)
        j = dp44 @ torch.linalg.inv(p44)  # dP_n = J_k P_n
        dh44 = torch.cat([dh, torch.zeros(order + 1, batch, 1, 4, dtype=F64)], 2)
        # dH = Jh H - H J: Jh_a = (dH + H J)_a - sum_(b>=1) Jh_(a-b) H_b  (H_0 = I)
        jh: list[torch.Tensor] = []
        for a in range(order + 1):
            x = dh44[a] + h44[a] @ j
            for b in range(1, a + 1):
                x = x - jh[a - b] @ h44[b]
            jh.append(x)
        for a, x in enumerate(jh):
            out[k, a, 0] = torch.stack([x[:, 2, 1], x[:, 0, 2], x[:, 1, 0]], 0)
            out[k, a, 1] = x[:, :3, 3].T
    return out, pose


@pytest.mark.parametrize("fused", [True, False])
@pytest.mark.parametrize("order", [0, 1, 3])
def test_tape_holds_hyper_screws_and_pose_at_slot_boundaries(fused, order, monkeypatch):
    """After a taped forward of 10 samples in chunks of 4, slot c holds lanes 4c..4c+3 and the
    root plan the last 2 (in its first lanes): hyper screws and ``P_n`` of those samples."""
    monkeypatch.setattr(plan_mod, "FUSE_LANES", 1 << 30 if fused else 0)
    chain = _chain(4, seed=order, prismatic=(0, 2))
    qc, _, _ = _problem(chain, order, 10, seed=order)
    want_sh, want_pose = _hyper_screws_by_jvp(chain, qc)
    axes, points, _, consts = chain._consts(F64, torch.device("cpu"))
    stamp = object()
    _, _, slots = backward._forward_chunks(qc, consts, 4, stamp)
    root = consts.plan(order, 4)
    assert len(slots) == 2 and root.stamp is stamp
    for c, p in enumerate([*slots, root]):
        lanes = slice(4 * c, min(4 * c + 4, 10))
        r = lanes.stop - lanes.start
        assert _rel(p.sh_tape[..., :r], want_sh[..., lanes]) < 1e-12
        assert _rel(p.pose_tape[..., :r], want_pose[lanes].permute(1, 2, 0)) < 1e-12
        assert p.sh_tape.data_ptr() != root.sh_tape.data_ptr() or p is root


@pytest.mark.parametrize("order", [1, 4, 6])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_sweep_of_long_chunks_without_slots(order, dtype, monkeypatch):
    """Long chunks (not fused) beyond the slot budget take the sweep: 7 joints, two prismatic,
    2 chunks of 608 lanes (the last short), float64 and float32 against the float64 twin."""
    monkeypatch.setattr(backward, "SAVE_BYTES", 0)
    chain = _chain(7, seed=order, prismatic=(0, 4))
    qc, wh, wp = _problem(chain, order, 1200, seed=order)
    qc = 0.5 * qc
    ref = _grad(chain, qc, wh, wp, "twin")
    low = [t.to(dtype) for t in (qc, wh, wp)]
    calls = []
    orig = plan_mod._Plan.recompute
    monkeypatch.setattr(plan_mod._Plan, "recompute", lambda self: calls.append(1) or orig(self))
    fast = _grad(chain, *low, "fast", chunk=1024)
    assert len(calls) == 1  # the first chunk (the last is in place)
    lanes = backward._lanes(1200, 1024)
    assert (
        lanes == 608 and not chain._consts(dtype, torch.device("cpu"))[3].plan(order, lanes).fused
    )
    assert _rel(fast.double(), ref) < (1e-12 if dtype == F64 else 2e-5)
