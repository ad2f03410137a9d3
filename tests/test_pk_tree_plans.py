"""The frame-tree kernel's wide-chunk plans: level by level with one-level buffers, and fused ops.

The forward without reverse mode runs, on chunks of at least ``_tree_plan._LEVEL_LANES`` lanes,
one level at a time in buffers one level wide (:mod:`torch_hyper.pk._tree_plan`). Here that
threshold is lowered so that small test batches take that route, over several chunks, with
one result block or one block per frame, and the results are compared with the lift route
(pk's own FK on HyperTensors), nested ``torch.func.jvp`` through pk's real FK, and (gradients)
autograd through the out-of-place twin and central differences.
"""

from __future__ import annotations

import warnings

import pytest
import pytorch_kinematics as pk
import torch
from torch import Tensor

import torch_hyper.pk as thpk
from tests._refs import assert_grads_match_central
from tests._trees import close as _close
from tests._trees import kernel_grad, tree_case, twin_grad
from tests.pk_models import (
    Trajectory,
    named_chain,
)
from torch_hyper import HyperTensor
from torch_hyper.baselines import nested_jvp_derivatives
from torch_hyper.pk import _tree, _tree_plan, _tree_pool

TIMES = torch.linspace(-0.9, 0.8, 75, dtype=torch.float64)


_chain = named_chain


@pytest.fixture
def level_plans(monkeypatch: pytest.MonkeyPatch) -> None:
    """Small batches take the wide-chunk route: 75 samples in 3 chunks of 32 lanes."""
    monkeypatch.setattr(_tree_plan, "_LEVEL_LANES", 1)
    monkeypatch.setattr(_tree, "CHUNK", 32)


def _level_plan_taken(chain: pk.Chain, order: int, frames: list[int]) -> bool:
    kern = _tree.tree_kernel(chain)
    plan = kern.plan(order, 32, tuple(frames), keep=False)
    return plan.scratch or kern.nm == 0


CHAINS = ["iiwa7", "random0", "random1", "random2", "branched", "mjcf", "sdf", "humanoid"]


@pytest.mark.parametrize("per_frame", [False, True])
@pytest.mark.parametrize("name", CHAINS)
def test_level_plans_match_the_lift_route_every_order(
    name: str, per_frame: bool, level_plans: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    if per_frame:  # one result block per frame (what large results get)
        monkeypatch.setattr(_tree, "_ONE_BLOCK", 0)
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=8)
    for order in range(1, 6):
        qc = traj.coeffs(TIMES, order)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no fallback
            got = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
        assert _level_plan_taken(chain, order, [chain.frame_to_idx[k] for k in got])
        ref = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method="lift")
        assert list(got) == list(ref)
        for k in ref:
            _close(got[k].coeffs, ref[k].coeffs, 1e-12, f"{name}/{k} order {order}")


@pytest.mark.parametrize("name", ["iiwa7", "branched", "random2"])
def test_level_plans_match_nested_jvp_and_frame_subsets(name: str, level_plans: None) -> None:
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=9)
    order = 4
    qc = traj.coeffs(TIMES, order)
    got = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
    ref = nested_jvp_derivatives(
        lambda s: chain.forward_kinematics_tensor(traj(s), analytical_grad=False), TIMES, order
    )
    for k, g in got.items():
        i = chain.frame_to_idx[k]
        for j in range(order + 1):
            _close(g.derivative(j), ref[j][i], 1e-9, f"{name}/{k} derivative {j} vs jvp")
    names = list(got)
    sub = [names[-1], names[0], names[len(names) // 2], names[-1]]  # order, repeats, the root
    part = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), frames=sub)
    for k in sub:
        _close(part[k].coeffs, got[k].coeffs, 1e-13, f"{name}/{k} in a subset")


def test_level_plans_reuse_result_blocks_without_stale_values(level_plans: None) -> None:
    # a dropped result's memory is reused; edits made to it before dropping must not survive
    chain = _chain("branched")
    g = torch.Generator().manual_seed(3)
    qs = [torch.randn(4, 75, chain.n_joints, generator=g, dtype=torch.float64) for _ in range(2)]
    refs = [thpk.forward_kinematics(chain, HyperTensor.from_coeffs(q), method="lift") for q in qs]
    first = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qs[0]))
    for v in first.values():
        v.coeffs.fill_(float("nan"))
    del first, v
    again = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qs[1]))
    for k in refs[1]:
        _close(again[k].coeffs, refs[1][k].coeffs, 1e-12, k)


@pytest.mark.parametrize("name", ["iiwa7", "branched", "humanoid"])
def test_reverse_mode_after_a_level_plan_forward(name: str, level_plans: None) -> None:
    # the forward of reverse mode takes the level plan, the backward reruns the kept plan
    chain = _chain(name)
    kern = _tree.tree_kernel(chain)
    frames = list(range(chain._num_frames))
    g = torch.Generator().manual_seed(4)
    for order in (0, 1, 4):
        qc, w = tree_case(order, 75, chain.n_joints, len(frames), g)
        g_fn = kernel_grad(kern, qc, frames, w)
        g_ref = twin_grad(kern, qc, frames, w)
        _close(g_fn, g_ref, 1e-12, f"{name} order {order}")


def test_level_plan_gradients_match_central_differences(level_plans: None) -> None:
    chain = _chain("branched")
    traj = Trajectory.random(chain.n_joints, seed=6, requires_grad=True)
    w = torch.linspace(0.5, 1.5, 16, dtype=torch.float64).reshape(4, 4)

    def loss(theta: Tensor, amp: Tensor) -> Tensor:
        tr = Trajectory(theta, amp, traj.omega, traj.phase)
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(tr.coeffs(TIMES, 4)))
        return sum((v.coeff(4) * w).sum() + (v.coeff(1) ** 2).sum() for v in out.values())

    val = loss(traj.theta, traj.amp)
    g_theta, g_amp = torch.autograd.grad(val, (traj.theta, traj.amp))
    # the no-grad calls take the level plans
    assert_grads_match_central(loss, (traj.theta, traj.amp), (g_theta, g_amp), every=5)


def test_fuse_runs_ops_in_order_like_the_unfused_list() -> None:
    # fused runs must equal the ops one after the other, including ops that accumulate into
    # the same buffer and ops that read what an earlier op of the run wrote
    g = torch.Generator().manual_seed(1)

    def rand(*shape: int) -> Tensor:
        return torch.randn(*shape, generator=g, dtype=torch.float64)

    a, b, c = rand(3, 4, 8), rand(3, 1, 8), rand(1, 4, 8)
    d, e = rand(3, 4, 8), rand(3, 4, 8)

    def ops(x: Tensor, y: Tensor) -> list[_tree_pool.Op]:
        return [
            (Tensor.addcmul_, (x, b, c), {}),
            (Tensor.addcmul_, (x, x[:, :1], c), {}),  # reads the previous op's result
            (Tensor.addcmul_, (y, x, d), {}),
            (Tensor.addcmul_, (y, b, c), {"value": -0.5}),
            (Tensor.addcmul_, (x, y, c), {"value": -0.5}),
            (Tensor.add_, (x, y), {}),
            (Tensor.add_, (y, x), {}),
            (Tensor.mul_, (x, 2.0), {}),
            (Tensor.add_, (x, 1.0), {}),  # a scalar add stays as it is
            (Tensor.addcmul_, (y, x, e), {}),
        ]

    x1, y1, x2, y2 = a.clone(), e.clone(), a.clone(), e.clone()
    for f, args, kw in ops(x1, y1):
        f(*args, **kw)  # type: ignore[operator]
    fused = _tree_pool.fuse(ops(x2, y2))
    assert len(fused) == 6
    for f, args, kw in fused:
        f(*args, **kw)  # type: ignore[operator]
    assert torch.equal(x1, x2) and torch.equal(y1, y2)
