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
    """Small batches take the wide-chunk route: 75 samples in 3 chunks of 32 lanes (a tree's
    depth first, unless a test sets ``_tree_pool.DEPTH_FIRST``)."""
    monkeypatch.setattr(_tree_plan, "_LEVEL_LANES", 1)
    monkeypatch.setattr(_tree_pool, "_DEPTH_FIRST_LANES", 1)
    monkeypatch.setattr(_tree, "CHUNK", 32)


def _level_plan_taken(chain: pk.Chain, order: int, frames: list[int]) -> bool:
    kern = _tree.tree_kernel(chain)
    wide = kern.wide if _tree_pool.DEPTH_FIRST else kern
    plan = wide.plan(order, 32, tuple(frames), keep=False)
    return plan.scratch or kern.nm == 0


CHAINS = ["iiwa7", "random0", "random1", "random2", "branched", "mjcf", "sdf", "humanoid"]


@pytest.mark.parametrize("depth_first", [True, False])
@pytest.mark.parametrize("per_frame", [False, True])
@pytest.mark.parametrize("name", CHAINS)
def test_level_plans_match_the_lift_route_every_order(
    name: str,
    per_frame: bool,
    depth_first: bool,
    level_plans: None,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # trees run their wide chunks depth first (TreeKernel.wide), or breadth first
    monkeypatch.setattr(_tree_pool, "DEPTH_FIRST", depth_first)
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


@pytest.mark.parametrize("grad", [False, True])
def test_reused_blocks_keep_no_edit_not_even_one_no_version_counter_saw(
    grad: bool, level_plans: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """One block per frame, reused across calls: edits a caller made before dropping its
    results, in place (version counters see them) or through numpy (they do not), bottom rows
    included, never reach the next call's results, with and without gradients."""
    monkeypatch.setattr(_tree, "_ONE_BLOCK", 0)  # one block per frame: the frame writes
    chain = _chain("branched")
    g = torch.Generator().manual_seed(5)
    qs = [torch.randn(5, 75, chain.n_joints, generator=g, dtype=torch.float64) for _ in range(4)]
    refs = [thpk.forward_kinematics(chain, HyperTensor.from_coeffs(q), method="lift") for q in qs]
    ptrs: list[set[int]] = []

    def call(i: int, edit: str | None = None) -> None:
        q = qs[i].clone().requires_grad_(grad)
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(q))
        ptrs.append({v.coeffs.data_ptr() for v in out.values()})
        for k in refs[i]:
            _close(out[k].coeffs.detach(), refs[i][k].coeffs, 1e-12, f"call {i} {k}")
        for v in out.values():
            if edit == "in place":
                with torch.no_grad():
                    v.coeffs.fill_(float("nan"))
            elif edit == "numpy":
                a = v.coeffs.detach().numpy()
                a[:, :, 3, :] = 7.0
                a[:, :, 0, 1] = float("nan")

    call(0, "numpy")
    call(1, "in place")
    call(2, "numpy")
    call(3)
    assert len(set.intersection(*ptrs)) > 0  # the same memory served every call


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


def _depth_first_frames(chain: pk.Chain) -> list[int]:
    """The moving frames of a pk chain in depth-first pre-order (children by frame index),
    walked here on pk's parent indices and joint types."""
    parent = [int(v) for v in chain._direct_parent_idx.tolist()]
    moving = [int(v) != 0 for v in chain.joint_type_indices.tolist()]
    order: list[int] = []

    def walk(f: int) -> None:
        if moving[f]:
            order.append(f)
        for c in range(len(parent)):
            if parent[c] == f:
                walk(c)

    for root in (f for f in range(len(parent)) if parent[f] < 0):
        walk(root)
    return order


@pytest.mark.parametrize("name", CHAINS)
def test_wide_kernel_is_depth_first_one_joint_per_level(name: str) -> None:
    chain = _chain(name)
    kern = _tree.tree_kernel(chain)
    wide = kern.wide
    if all(j - i == 1 for i, j, _ in kern.levels):  # a serial chain: already one per level
        assert wide is kern
        return
    assert wide is not kern and wide.dfs and not kern.dfs
    assert all(j - i == 1 for i, j, _ in wide.levels)
    # the slots' frames in depth-first order: the joints of each slot, pk's, in that order
    frames = _depth_first_frames(chain)
    jidx = [int(v) for v in chain.joint_indices.tolist()]
    assert wide.joint_of.tolist() == [jidx[f] for f in frames]
    assert sorted(wide.joint_of.tolist()) == sorted(kern.joint_of.tolist())
    # every slot's parent slot comes before it
    assert all(ps[0] <= li for li, ps in enumerate(wide.level_parents))


def _check_buffers(levels: list, parents: list) -> tuple[list, list, list]:
    """level_buffers' plan, checked by replaying it: no level's H is overwritten while a later
    level still reads it, and a level continues its parents' H in place only when it is the
    last to read them, row for row."""
    plevel, inplace, hsel = _tree_pool.level_buffers(levels, parents)
    of_slot = {s: li for li, (i, j, _) in enumerate(levels) for s in range(i + 1, j + 1)}
    holds: dict[int, int] = {}  # buffer -> level whose H it holds now
    for li, ps in enumerate(parents):
        lp = None if all(p == 0 for p in ps) else of_slot[ps[0]]
        assert plevel[li] == lp
        if lp is not None:
            assert holds[hsel[lp]] == lp, f"level {li}: its parents' H was overwritten"
        readers = [k for k, q in enumerate(plevel) if q == lp]
        if inplace[li]:
            assert lp is not None and hsel[li] == hsel[lp] and max(readers) == li
            width = levels[lp][1] - levels[lp][0]
            assert [p - levels[lp][0] - 1 for p in ps] == list(range(width))
        elif lp is not None:
            assert hsel[li] != hsel[lp]
        holds[hsel[li]] = li
    return plevel, inplace, hsel


@pytest.mark.parametrize("name", ["branched", "random0", "random1", "random2", "humanoid"])
def test_level_buffers_keep_every_h_until_its_last_reader(name: str) -> None:
    kern = _tree.tree_kernel(_chain(name))
    _, _, hsel = _check_buffers(kern.levels, kern.level_parents)
    assert max(hsel) <= 1  # breadth first: two buffers, alternating
    wide = kern.wide
    plevel, inplace, hsel = _check_buffers(wide.levels, wide.level_parents)
    # depth first: the last joint to read a joint's H continues it in place (a chain is updated
    # in place, as in the serial kernel), and buffers are reused: no more than one per root
    # child and per fork, plus one
    readers: dict[int, list[int]] = {}
    for li, lp in enumerate(plevel):
        if lp is not None:
            readers.setdefault(lp, []).append(li)
    assert inplace == [lp is not None and readers[lp][-1] == li for li, lp in enumerate(plevel)]
    forks = sum(1 for r in readers.values() if len(r) > 1)
    roots = sum(1 for lp in plevel if lp is None)
    assert max(hsel) + 1 <= roots + forks + 1 < len(wide.levels)


def test_level_buffers_refuse_a_level_with_parents_in_two_levels() -> None:
    levels = [(0, 1, None), (1, 2, None), (2, 4, None)]
    with pytest.raises(RuntimeError, match="several levels"):
        _tree_pool.level_buffers(levels, [[0], [1], [1, 2]])


def test_forward_plan_runs_wide_chunks_of_a_tree_depth_first() -> None:
    frames = {n: tuple(range(_chain(n)._num_frames)) for n in ("branched", "iiwa7")}
    tree = _tree.tree_kernel(_chain("branched"))
    wide = _tree_pool.forward_plan(tree, 4, _tree_pool._DEPTH_FIRST_LANES, frames["branched"])
    assert wide._kern is tree.wide is not tree and wide.by_level
    narrow = _tree_pool.forward_plan(tree, 4, _tree_plan._LEVEL_LANES, frames["branched"])
    assert narrow._kern is tree and narrow.by_level
    serial = _tree.tree_kernel(_chain("iiwa7"))
    plan = _tree_pool.forward_plan(serial, 4, _tree_pool._DEPTH_FIRST_LANES, frames["iiwa7"])
    assert plan._kern is serial


@pytest.mark.parametrize("order", [1, 4])
@pytest.mark.parametrize("name", [n for n in CHAINS if n != "iiwa7"])
def test_depth_first_kernel_on_a_narrow_chunk_matches_the_lift_route(
    name: str, order: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # below _LEVEL_LANES the depth-first twin runs its one-stage plan (every level at once)
    monkeypatch.setattr(_tree_pool, "_DEPTH_FIRST_LANES", 1)
    chain = _chain(name)
    qc = Trajectory.random(chain.n_joints, seed=5).coeffs(TIMES, order)
    kern = _tree.tree_kernel(chain)
    plan = _tree_pool.forward_plan(kern, order, TIMES.shape[0], tuple(range(chain._num_frames)))
    assert plan._kern is kern.wide is not kern and not plan.by_level
    got = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
    ref = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method="lift")
    for k in ref:
        _close(got[k].coeffs, ref[k].coeffs, 1e-12, f"{name}/{k} order {order}")
