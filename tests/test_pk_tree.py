"""The frame-tree kernel behind torch_hyper.pk.forward_kinematics (issue 10).

References: pk's own FK run on HyperTensors (the lift route), nested ``torch.func.jvp`` through
pk's real-valued FK, and central differences in float64 for gradients.
"""

from __future__ import annotations

import warnings

import pytest
import pytorch_kinematics as pk
import torch

import torch_hyper.pk as thpk
from tests._refs import assert_grads_match_central
from tests._trees import close as _close
from tests._trees import kernel_grad, tree_case, twin_grad
from tests.pk_models import (
    SDF_MODEL,
    Trajectory,
    branched_tree_urdf,
    named_chain,
    random_tree_urdf,
)
from torch_hyper import HyperTensor, losses
from torch_hyper.baselines import nested_jvp_derivatives
from torch_hyper.pk import _tree, _tree_grad

TIMES = torch.tensor([-0.7, 0.05, 0.6], dtype=torch.float64)


_chain = named_chain


CHAINS = ["iiwa7", "random0", "random1", "random2", "branched", "mjcf", "sdf", "humanoid"]


@pytest.mark.parametrize("name", CHAINS)
def test_tree_kernel_matches_lift_route_and_nested_jvp(name: str) -> None:
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=3)
    order = 5
    qc = traj.coeffs(TIMES, order)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the kernel covers these chains: no fallback
        tree = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
    lift = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method="lift")
    assert list(tree) == list(lift) == chain.get_frame_names(exclude_fixed=False)
    ref = nested_jvp_derivatives(
        lambda s: chain.forward_kinematics_tensor(traj(s), analytical_grad=False), TIMES, order
    )
    for k, g in tree.items():
        i = chain.frame_to_idx[k]
        assert g.shape == (len(TIMES), 4, 4) and g.order == order
        _close(g.coeffs, lift[k].coeffs, 1e-12, f"{name}/{k} vs lift")
        for j in range(order + 1):  # every order 0..5, against nested jvp
            _close(g.derivative(j), ref[j][i], 1e-9, f"{name}/{k} derivative {j} vs jvp")


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_every_order_on_random_trees(order: int) -> None:
    for seed in range(3):
        chain = thpk.build_chain_from_urdf(branched_tree_urdf(seed))
        qc = Trajectory.random(chain.n_joints, seed=seed).coeffs(TIMES, order)
        tree = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
        lift = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method="lift")
        for k in lift:
            _close(tree[k].coeffs, lift[k].coeffs, 1e-12, f"seed {seed}/{k}")


def test_chunks_batch_shapes_and_frame_subsets(monkeypatch: pytest.MonkeyPatch) -> None:
    chain = _chain("random0")
    g = torch.Generator().manual_seed(0)
    qc = torch.randn(4, 75, chain.n_joints, generator=g, dtype=torch.float64)
    ref = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method="lift")
    monkeypatch.setattr(_tree, "CHUNK", 32)  # 3 chunks of 32 lanes, the last one short
    got = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
    for k in ref:
        _close(got[k].coeffs, ref[k].coeffs, 1e-12, k)
    sub = thpk.forward_kinematics(
        chain, HyperTensor.from_coeffs(qc.reshape(4, 3, 25, -1)), frame_names=["tool_b", "base"]
    )
    assert list(sub) == ["tool_b", "base"]
    for k, v in sub.items():
        assert v.shape == (3, 25, 4, 4)
        _close(v.coeffs.reshape(4, 75, 4, 4), ref[k].coeffs, 1e-12, k)
    one = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc[:, 4]), frames="link_6")
    assert one["link_6"].shape == (4, 4)
    _close(one["link_6"].coeffs, ref["link_6"].coeffs[:, 4], 1e-12, "0-d batch")
    stacked = thpk.forward_kinematics_tensor(chain, HyperTensor.from_coeffs(qc))
    for k in ref:
        _close(stacked[chain.frame_to_idx[k]].coeffs, ref[k].coeffs, 1e-12, k)


@pytest.mark.parametrize("name", ["humanoid", "branched", "random2"])
def test_a_subset_of_frames_runs_only_their_moving_ancestors(name: str) -> None:
    # frames= runs a kernel pruned to the requested frames' moving ancestors: values against the
    # lift route (pk's FK on hyper numbers), gradients against autograd through the full
    # kernel's twin, the pruned kernel's joint count against the ancestors counted by hand
    chain = _chain(name)
    full = _tree.tree_kernel(chain)
    nf = chain._num_frames
    parent = chain._direct_parent_idx.tolist()
    moving = chain.joint_type_indices.tolist()
    g = torch.Generator().manual_seed(11)
    deepest = max(range(nf), key=lambda f: len(chain.parents_indices[f]))
    roots = [f for f in range(nf) if all(moving[a] == 0 for a in chain.parents_indices[f].tolist())]
    subsets = [[deepest], [deepest, deepest, 0], roots[:2], list(range(0, nf, 3))]
    qc = torch.randn(3, 20, chain.n_joints, generator=g, dtype=torch.float64)
    ref = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method="lift")
    for frames in subsets:
        ancestors = set()
        for f in frames:
            while f >= 0:
                if moving[f]:
                    ancestors.add(f)
                f = parent[f]
        kern = _tree.tree_kernel(chain, frames)
        assert kern.nm == len(ancestors) and (kern is full) == (len(ancestors) == full.nm)
        names = [chain.idx_to_frame[f] for f in frames]
        got = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), frames=names)
        for k in names:
            _close(got[k].coeffs, ref[k].coeffs, 1e-12, f"{name}/{k} of {names}")
        q = qc.clone().requires_grad_(True)
        w = torch.randn(3, len(frames), 20, 4, 4, generator=g, dtype=torch.float64)
        out = _tree.tree_transforms(kern, q, frames)
        (got_g,) = torch.autograd.grad(sum((o * w[:, i]).sum() for i, o in enumerate(out)), q)
        ref_g = twin_grad(full, q, frames, w) if ancestors else torch.zeros_like(q)
        _close(got_g, ref_g, 1e-12, f"{name} gradient of {names}")
    if full.nm > _tree.tree_kernel(chain, [deepest]).nm:
        other = next(f for f in range(nf) if not _tree.tree_kernel(chain, [deepest]).covered[f])
        with pytest.raises(ValueError, match="not in this pruned kernel"):
            _tree.tree_transforms(_tree.tree_kernel(chain, [deepest]), qc, [other])


def test_hyper_states_by_the_tree_kernel() -> None:
    chain = _chain("random1")
    q = HyperTensor.from_coeffs(Trajectory.random(chain.n_joints, seed=1).coeffs(TIMES, 4))
    a = thpk.hyper_states(chain, q)
    b = thpk.hyper_states(chain, q, method="lift")
    for k in b:
        _close(a[k].coeffs, b[k].coeffs, 1e-11, k)


def test_gradients_match_central_differences() -> None:
    chain = _chain("random0")
    traj = Trajectory.random(chain.n_joints, seed=4, requires_grad=True)
    w = torch.linspace(0.5, 1.5, 16, dtype=torch.float64).reshape(4, 4)

    def loss(theta: torch.Tensor, amp: torch.Tensor) -> torch.Tensor:
        tr = Trajectory(theta, amp, traj.omega, traj.phase)
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(tr.coeffs(TIMES, 4)))
        return sum((v.coeff(4) * w).sum() + (v.coeff(2) ** 2).sum() for v in out.values())

    val = loss(traj.theta, traj.amp)
    g_theta, g_amp = torch.autograd.grad(val, (traj.theta, traj.amp))
    # the no-grad calls take the fast preallocated plan
    assert_grads_match_central(loss, (traj.theta, traj.amp), (g_theta, g_amp), every=7)


def test_forward_mode_ad_through_the_kernel() -> None:
    chain = _chain("iiwa7")
    qc = Trajectory.random(7, seed=2).coeffs(TIMES, 3)
    tangent = torch.randn_like(qc)

    def f(c: torch.Tensor) -> torch.Tensor:
        return thpk.forward_kinematics(chain, HyperTensor.from_coeffs(c))["iiwa_link_ee"].coeffs

    def f_lift(c: torch.Tensor) -> torch.Tensor:
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(c), method="lift")
        return out["iiwa_link_ee"].coeffs

    _, jt = torch.func.jvp(f, (qc,), (tangent,))
    _, jl = torch.func.jvp(f_lift, (qc,), (tangent,))
    _close(jt, jl, 1e-11, "jvp")


def test_uncovered_chain_falls_back_with_one_line_warning() -> None:
    # pk's own SDF reader normalises axes in float32: not unit in a float64 chain, so Theorem 2's
    # closed form would differ from pk's FK by ~1e-8; the lift route is taken and named
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float32)
    try:
        chain = pk.build_chain_from_sdf(SDF_MODEL).to(dtype=torch.float64)
    finally:
        torch.set_default_dtype(previous)
    q = HyperTensor.from_coeffs(Trajectory.random(chain.n_joints, seed=1).coeffs(TIMES, 2))
    with pytest.warns(UserWarning, match=r"tree kernel not used \(joint 'j1' has an axis") as rec:
        got = thpk.forward_kinematics(chain, q)
    assert len(rec) == 1 and "\n" not in str(rec[0].message)
    ref = thpk.forward_kinematics(chain, q, method="lift")
    for k in ref:
        assert torch.equal(got[k].coeffs, ref[k].coeffs)


def test_chain_to_rebuilds_the_kernel() -> None:
    chain = thpk.build_chain_from_urdf(random_tree_urdf(0))
    qc = Trajectory.random(chain.n_joints, seed=0).coeffs(TIMES, 2)
    a = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
    chain32 = chain.to(dtype=torch.float32)
    b = thpk.forward_kinematics(chain32, HyperTensor.from_coeffs(qc))
    for k in a:
        assert b[k].dtype == torch.float32
        _close(b[k].coeffs.double(), a[k].coeffs, 1e-4, k)


@pytest.mark.parametrize("name", ["iiwa7", "random0", "branched", "mjcf", "sdf"])
def test_hand_derived_backward_matches_autograd_of_the_twin(name: str) -> None:
    # the reverse-mode Function (preallocated plan + adjoint) against plain autograd through the
    # out-of-place formulation (taken for forward AD / torch.func), every order 0..5
    chain = _chain(name)
    kern = _tree.tree_kernel(chain)
    frames = list(range(chain._num_frames))
    g = torch.Generator().manual_seed(5)
    for order in range(6):
        qc, w = tree_case(order, 5, chain.n_joints, len(frames), g)
        g_fn = kernel_grad(kern, qc, frames, w)
        g_ref = twin_grad(kern, qc, frames, w)
        _close(g_fn, g_ref, 1e-12, f"{name} order {order}")


@pytest.mark.parametrize("wide", [False, True])
@pytest.mark.parametrize("name", ["random0", "branched", "humanoid"])
def test_planned_backward_over_chunks_subsets_and_reused_plans(
    name: str, wide: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    # several chunks (recomputed in the backward), unused outputs (None gradients), a frame
    # subset with repeats, and other calls on the same plan between forward and backward: the
    # gradient must still match autograd through the out-of-place twin
    chain = _chain(name)
    kern = _tree.tree_kernel(chain)
    monkeypatch.setattr(_tree, "CHUNK", 32)  # 75 samples: 3 chunks of 32 lanes, the last short
    if wide:  # the many-lanes variants of the backward's ops, at 32 lanes
        monkeypatch.setattr(_tree_grad, "_WIDE", 1)
    nf = chain._num_frames
    g = torch.Generator().manual_seed(7)
    for order, frames in ((4, list(range(nf))), (2, [nf - 1, 0, nf // 2, nf - 1]), (0, [nf - 1])):
        qc, w = tree_case(order, 75, chain.n_joints, len(frames), g)
        out = _tree.tree_transforms(kern, qc, frames)
        used = range(0, len(frames), 2) if len(frames) > 1 else [0]
        loss = sum((out[i] * w[:, i]).sum() for i in used)
        other = torch.randn_like(qc)
        _tree.tree_transforms(kern, other.requires_grad_(True), frames)  # reruns the same plan
        with torch.no_grad():
            _tree.tree_transforms(kern, other, frames)
        (g_fn,) = torch.autograd.grad(loss, qc)
        top = kern.run(qc.permute(0, 2, 1), frames)  # (K+1, F, 3, 4, B), autograd
        wt = w[..., :3, :].permute(0, 1, 3, 4, 2)
        (g_ref,) = torch.autograd.grad(sum((top[:, i] * wt[:, i]).sum() for i in used), qc)
        _close(g_fn, g_ref, 1e-12, f"{name} order {order} frames {frames}")


@pytest.mark.parametrize("grad", [False, True])
def test_reused_result_memory_never_overwrites_a_held_result(grad: bool) -> None:
    # results dropped by the caller may have their memory reused by the next call; results
    # still held (directly, as a view, through numpy) must keep their values, and a reused
    # block must not carry edits the caller made before dropping it
    chain = _chain("random0")
    g = torch.Generator().manual_seed(11)
    qs = [torch.randn(3, 40, chain.n_joints, generator=g, dtype=torch.float64) for _ in range(4)]

    def fk(qc: torch.Tensor) -> dict[str, HyperTensor]:
        return thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc.requires_grad_(grad)))

    refs = [thpk.forward_kinematics(chain, HyperTensor.from_coeffs(q), method="lift") for q in qs]
    held = fk(qs[0])
    view = fk(qs[1])["link_6"].coeffs[1, 3:9]
    arr = fk(qs[2])["tool_a"].coeffs.detach().numpy()
    dropped = fk(qs[3])
    for v in dropped.values():
        v.coeffs.detach().fill_(float("nan"))  # edits before dropping
    del dropped
    again = fk(qs[3])
    fresh = fk(qs[0])
    for k in refs[0]:
        _close(held[k].coeffs.detach(), refs[0][k].coeffs, 1e-12, f"held {k}")
        _close(fresh[k].coeffs.detach(), refs[0][k].coeffs, 1e-12, f"fresh {k}")
        _close(again[k].coeffs.detach(), refs[3][k].coeffs, 1e-12, f"reused {k}")
    _close(view.detach(), refs[1]["link_6"].coeffs[1, 3:9], 1e-12, "view")
    _close(torch.from_numpy(arr), refs[2]["tool_a"].coeffs, 1e-12, "numpy")


@pytest.mark.parametrize("batch", [3, 300, 20000])
def test_inference_mode_calls_and_the_calls_after_them(batch: int) -> None:
    """Under ``torch.inference_mode()`` the kernel (one-block, chunked and per-frame results)
    and ``hyper_states`` give the values they give outside it, and the plans and pooled result
    blocks made there serve later calls outside it, with and without gradients (they are made
    outside inference mode: an inference tensor cannot be written outside it)."""
    chain = _chain("iiwa7")
    _tree.release()  # the first calls of this kernel are the inference-mode ones
    g = torch.Generator().manual_seed(11)
    qc = torch.randn(5, batch, chain.n_joints, generator=g, dtype=torch.float64)
    with torch.inference_mode():
        frames = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
        got = {k: v.coeffs.clone() for k, v in frames.items()}
        states = thpk.hyper_states(chain, HyperTensor.from_coeffs(qc))
        pen = float(losses.snap_penalty(states))
    del frames, states
    ref = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc[:, :3]), method="lift")
    for k, v in ref.items():
        _close(got[k][:, :3], v.coeffs, 1e-12, f"inference {k}")
    again = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
    for k, v in again.items():
        torch.testing.assert_close(v.coeffs, got[k], rtol=0, atol=0)
    assert float(losses.snap_penalty(thpk.hyper_states(chain, HyperTensor.from_coeffs(qc)))) == pen
    leaf = qc.clone().requires_grad_(True)
    losses.snap_penalty(thpk.forward_kinematics(chain, HyperTensor.from_coeffs(leaf))).backward()
    assert leaf.grad is not None and bool(torch.isfinite(leaf.grad).all())
