"""Reverse mode of the frame-tree kernel (issue 10): the wrench adjoint, two ways.

The backward reads the frames' hyper poses off the outputs when they hold every parent frame
(:mod:`torch_hyper.pk._tree_wrench`), and otherwise reruns the forward per chunk
(:class:`torch_hyper.pk._tree_grad._BackPlan`). Both are checked here where the tests of
tests/test_pk_tree.py do not reach: every order 0..5 over several chunks, prismatic-only and
revolute-only trees, fixed frames, joints shared by several frames (pk's joint indices, as a
mimic joint with multiplier 1 would be), results edited in place, a second backward. References:
autograd through the out-of-place twin ``TreeKernel.run``, nested ``torch.func.jvp`` through
pk's real-valued FK and central differences in float64.
"""

from __future__ import annotations

from collections import Counter

import pytest
import pytorch_kinematics as pk
import torch
from torch import Tensor

import torch_hyper.pk as thpk
from tests._refs import assert_grads_match_central
from tests._trees import close as _close
from tests._trees import kernel_grad, tree_case, twin_grad
from tests.pk_models import Trajectory, named_chain
from torch_hyper import HyperTensor, losses
from torch_hyper.baselines import nested_jvp_derivatives
from torch_hyper.pk import _bridge, _tree, _tree_grad, _tree_wrench

#: a tree of prismatic joints only (and fixed frames): the adjoint's prismatic-only branch
PRISMATIC_URDF = """<robot name="slides">
  <link name="base"/><link name="a"/><link name="b"/><link name="c"/><link name="d"/>
  <link name="tip"/>
  <joint name="ja" type="prismatic"><parent link="base"/><child link="a"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.4 -0.1 0.7"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="jb" type="prismatic"><parent link="a"/><child link="b"/>
    <origin xyz="0.2 0.1 -0.1" rpy="-0.3 0.5 0.2"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="jc" type="fixed"><parent link="a"/><child link="c"/>
    <origin xyz="0.0 0.3 0.2" rpy="0.1 0.2 0.3"/><axis xyz="0 0 0"/></joint>
  <joint name="jd" type="prismatic"><parent link="c"/><child link="d"/>
    <origin xyz="-0.1 0.2 0.1" rpy="0.3 -0.6 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="jt" type="fixed"><parent link="d"/><child link="tip"/>
    <origin xyz="0.05 0.0 0.1" rpy="0 0.2 0"/></joint>
</robot>"""


def _chain(name: str) -> pk.Chain:
    if name == "prismatic":
        return thpk.build_chain_from_urdf(PRISMATIC_URDF)
    if name == "shared":  # two frames moved by one joint (as a mimic joint, multiplier 1)
        chain = named_chain("random1")
        ji = chain.joint_indices.clone()
        f_src, f_dst = [f for f in range(chain._num_frames) if chain.joint_type_indices[f] != 0][:2]
        ji[f_dst] = ji[f_src]
        chain.joint_indices = ji
        chain._joint_indices_clamped = ji.clamp(min=0)
        return chain
    return named_chain(name)


@pytest.fixture
def taken(monkeypatch: pytest.MonkeyPatch) -> Counter[str]:
    """Counts the chunks each adjoint ran (``"outputs"``: from the results, ``"rerun"``,
    ``"frames"``: from the results frame by frame)."""
    seen: Counter[str] = Counter()
    routes = (
        (_tree_wrench._OutputAdjoint, "run", "outputs"),
        (_tree_grad._BackPlan, "run", "rerun"),
        (_tree_wrench._OutputAdjoint, "run_frames", "frames"),
    )
    for cls, attr, key in routes:
        run = getattr(cls, attr)

        def spy(
            self: object, *args: object, run: object = run, key: str = key, **kw: object
        ) -> None:
            seen[key] += 1
            run(self, *args, **kw)  # type: ignore[operator]

        monkeypatch.setattr(cls, attr, spy)
    return seen


CHAINS = ["iiwa7", "random0", "random2", "branched", "mjcf", "sdf", "humanoid", "prismatic"]


@pytest.mark.parametrize("name", [*CHAINS, "shared"])
def test_backward_from_the_outputs_every_order_over_chunks(
    name: str, taken: Counter[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # all frames, 75 samples in chunks of 32 (the last one short): the outputs route, against
    # autograd through the twin, orders 0..5
    monkeypatch.setattr(_tree, "CHUNK", 32)
    chain = _chain(name)
    kern = _tree.tree_kernel(chain)
    frames = list(range(chain._num_frames))
    g = torch.Generator().manual_seed(21)
    for order in range(6):
        qc, w = tree_case(order, 75, chain.n_joints, len(frames), g)
        got = kernel_grad(kern, qc, frames, w)
        _close(got, twin_grad(kern, qc, frames, w), 1e-12, f"{name} order {order}")
    assert taken["outputs"] == 6 * 3 and taken["rerun"] == 0


@pytest.mark.parametrize("name", [*CHAINS, "shared"])
def test_dense_cotangents_frame_by_frame_over_chunks(name: str, taken: Counter[str]) -> None:
    # every frame with a cotangent of its own per sample, from 512 samples: the results and
    # cotangents are read frame by frame where they lie (_OutputAdjoint.run_frames), in chunks
    # of up to 2048 lanes (2100 samples: two, the last one short); frames reordered and
    # repeated (merged frames fold into their slot's first one); against the twin
    chain = _chain(name)
    kern = _tree.tree_kernel(chain)
    nf = chain._num_frames
    g = torch.Generator().manual_seed(31)
    cases = [(0, 2100, list(range(nf))), (4, 2100, list(range(nf))), (2, 600, list(range(nf)))]
    cases.append((3, 2100, [*reversed(range(nf)), nf - 1, 0, nf // 2]))
    for order, batch, frames in cases:
        qc, w = tree_case(order, batch, chain.n_joints, len(frames), g)
        got = kernel_grad(kern, qc, frames, w)
        _close(got, twin_grad(kern, qc, frames, w), 1e-12, f"{name} order {order} B {batch}")
    # a loss of every third frame only: the others have no cotangent (None)
    qc, w = tree_case(4, 2100, chain.n_joints, nf, g)
    used = [f % 3 == 1 for f in range(nf)]
    out = _tree.tree_transforms(kern, qc, list(range(nf)))
    loss = sum((o * w[:, f]).sum() for f, o in enumerate(out) if used[f])
    (got,) = torch.autograd.grad(loss, qc)
    w = w * torch.tensor(used, dtype=w.dtype)[None, :, None, None, None]
    _close(got, twin_grad(kern, qc, list(range(nf)), w), 1e-12, f"{name} some frames unused")
    assert taken["frames"] == 2 + 2 + 1 + 2 + 2 and taken["outputs"] == 0 and taken["rerun"] == 0


@pytest.mark.parametrize("name", ["branched", "humanoid"])
def test_penalties_and_sums_frame_by_frame(name: str, taken: Counter[str]) -> None:
    # on a wide tree (its all-frames chunk of results over 2 MB), origin penalties of one order
    # (every frame, or a subset: the others have no cotangent) and cotangents the same for
    # every sample read the results frame by frame too; against autograd through pk's own FK
    # on HyperTensors
    chain = _chain(name)
    g = torch.Generator().manual_seed(32)
    qc = torch.randn(5, 2100, chain.n_joints, generator=g, dtype=torch.float64)
    qc.requires_grad_(True)
    w = torch.randn(5, chain._num_frames, 1, 4, 4, generator=g, dtype=torch.float64)

    def losses_of(fk: dict[str, HyperTensor]) -> list[Tensor]:
        names = list(fk)
        some = {n: fk[n] for n in names[1::2]}
        summed = sum(
            (v.coeffs.sum(1, keepdim=True) * w[:, f]).sum() for f, v in enumerate(fk.values())
        )
        return [losses.snap_penalty(fk), losses.jerk_penalty(some), summed]

    for k in range(3):
        got_loss = losses_of(thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc)))[k]
        (got,) = torch.autograd.grad(got_loss, qc)
        ref_loss = losses_of(
            thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method="lift")
        )[k]
        (ref,) = torch.autograd.grad(ref_loss, qc)
        _close(got, ref, 1e-11, f"{name} loss {k}")
    assert taken["frames"] == 3 * 2 and taken["outputs"] == 0 and taken["rerun"] == 0


@pytest.mark.parametrize("name", ["random0", "branched", "prismatic"])
def test_one_chunk_takes_the_outputs_route_once_the_plan_ran_again(
    name: str, taken: Counter[str]
) -> None:
    # a single chunk whose forward is still in the plan's buffers takes the rerun adjoint
    # (with nothing to rerun); after another call on that plan it reads the outputs
    chain = _chain(name)
    kern = _tree.tree_kernel(chain)
    frames = list(range(chain._num_frames))
    g = torch.Generator().manual_seed(22)
    qc = torch.randn(4, 9, chain.n_joints, generator=g, dtype=torch.float64, requires_grad=True)
    w = torch.randn(4, len(frames), 9, 4, 4, generator=g, dtype=torch.float64)
    ref = twin_grad(kern, qc, frames, w)
    for other_call in (False, True):
        out = _tree.tree_transforms(kern, qc, frames)
        if other_call:
            with torch.no_grad():
                _tree.tree_transforms(kern, torch.randn_like(qc), frames)
        (got,) = torch.autograd.grad(sum((o * w[:, i]).sum() for i, o in enumerate(out)), qc)
        _close(got, ref, 1e-12, f"{name} other call {other_call}")
    assert taken == Counter(rerun=1, outputs=1)


def test_results_edited_in_place_fall_back_to_the_rerun(
    taken: Counter[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # the outputs route must not read a result the caller changed (here through a detached
    # view): the gradient, a function of q alone, is still the twin's
    monkeypatch.setattr(_tree, "CHUNK", 32)
    chain = _chain("branched")
    kern = _tree.tree_kernel(chain)
    frames = list(range(chain._num_frames))
    g = torch.Generator().manual_seed(23)
    qc = torch.randn(5, 70, chain.n_joints, generator=g, dtype=torch.float64, requires_grad=True)
    w = torch.randn(5, len(frames), 70, 4, 4, generator=g, dtype=torch.float64)
    out = _tree.tree_transforms(kern, qc, frames)
    loss = sum((o * w[:, i]).sum() for i, o in enumerate(out))
    out[3].detach()[2, 5:9].fill_(1e6)
    (got,) = torch.autograd.grad(loss, qc)
    _close(got, twin_grad(kern, qc, frames, w), 1e-12, "edited results")
    assert taken["outputs"] == 0 and taken["rerun"] == 3


def test_a_second_backward_agrees_with_the_first(taken: Counter[str]) -> None:
    chain = _chain("humanoid")
    frames = list(range(chain._num_frames))
    kern = _tree.tree_kernel(chain)
    g = torch.Generator().manual_seed(24)
    qc = torch.randn(4, 600, chain.n_joints, generator=g, dtype=torch.float64, requires_grad=True)
    w = torch.randn(4, len(frames), 600, 4, 4, generator=g, dtype=torch.float64)
    out = _tree.tree_transforms(kern, qc, frames)
    loss = sum((o * w[:, i]).sum() for i, o in enumerate(out))
    (first,) = torch.autograd.grad(loss, qc, retain_graph=True)
    (second,) = torch.autograd.grad(loss, qc)
    ref = twin_grad(kern, qc, frames, w)
    _close(first, ref, 1e-12, "first")
    _close(second, ref, 1e-12, "second")
    # the first reads the results (frame by frame: dense cotangents, 600 samples), the second
    # has none to read
    assert taken["frames"] > 0 and taken["rerun"] > 0


@pytest.mark.parametrize("name", ["prismatic", "shared"])
def test_special_trees_forward_against_nested_jvp(name: str) -> None:
    # the test trees above are what pk's own FK computes (every frame, orders 0..5)
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=8)
    times = torch.tensor([-0.4, 0.3], dtype=torch.float64)
    got = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(traj.coeffs(times, 5)))
    ref = nested_jvp_derivatives(
        lambda s: chain.forward_kinematics_tensor(traj(s), analytical_grad=False), times, 5
    )
    for k, v in got.items():
        i = chain.frame_to_idx[k]
        for j in range(6):
            _close(v.derivative(j), ref[j][i], 1e-11, f"{name}/{k} derivative {j}")


@pytest.mark.parametrize("name", ["prismatic", "shared", "mjcf"])
def test_gradients_from_the_outputs_match_central_differences(
    name: str, taken: Counter[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(_tree, "CHUNK", 16)
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=9, requires_grad=True)
    times = torch.linspace(-0.8, 0.7, 40, dtype=torch.float64)
    w = torch.linspace(0.5, 1.5, 16, dtype=torch.float64).reshape(4, 4)

    def loss(theta: Tensor, amp: Tensor) -> Tensor:
        tr = Trajectory(theta, amp, traj.omega, traj.phase)
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(tr.coeffs(times, 3)))
        return sum(
            (v.coeff(3) * w).sum() + (v.coeff(1) ** 2).sum() + v.coeff(0)[:, :3, 3].sum()
            for v in out.values()
        )

    val = loss(traj.theta, traj.amp)
    g_theta, g_amp = torch.autograd.grad(val, (traj.theta, traj.amp))
    assert taken["outputs"] == 3
    assert_grads_match_central(loss, (traj.theta, traj.amp), (g_theta, g_amp), every=3)


def test_frame_subsets_take_the_rerun_and_match_the_twin(
    taken: Counter[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # without every parent frame among the results the backward reruns the forward
    monkeypatch.setattr(_tree, "CHUNK", 32)
    chain = _chain("branched")
    kern = _tree.tree_kernel(chain)
    nf = chain._num_frames
    frames = [nf - 1, 3, nf - 1, 11]
    assert not _tree_wrench.outputs_suffice(kern, tuple(frames))
    g = torch.Generator().manual_seed(25)
    for order in (1, 3, 5):
        qc, w = tree_case(order, 50, chain.n_joints, len(frames), g)
        got = kernel_grad(kern, qc, frames, w)
        _close(got, twin_grad(kern, qc, frames, w), 1e-12, f"order {order}")
    assert taken["outputs"] == 0 and taken["rerun"] == 3 * 2


@pytest.mark.parametrize("name", ["iiwa7", "branched", "humanoid"])
def test_outputs_route_with_frames_reordered_and_repeated(
    name: str, taken: Counter[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # every frame, in reverse order and with repeats: the frames without a moving ancestor
    # are not at the ends, the parents are gathered, several results share an anchor
    monkeypatch.setattr(_tree, "CHUNK", 32)
    chain = _chain(name)
    kern = _tree.tree_kernel(chain)
    nf = chain._num_frames
    frames = [*reversed(range(nf)), nf - 1, 0, nf // 2]
    g = torch.Generator().manual_seed(26)
    for order in (0, 2, 5):
        qc, w = tree_case(order, 40, chain.n_joints, len(frames), g)
        got = kernel_grad(kern, qc, frames, w)
        _close(got, twin_grad(kern, qc, frames, w), 1e-12, f"{name} order {order}")
    assert taken["outputs"] == 3 * 2 and taken["rerun"] == 0


@pytest.mark.parametrize("dense", [False, True])
@pytest.mark.parametrize("subset", [False, True])
def test_cotangents_the_same_for_every_sample(
    subset: bool, dense: bool, taken: Counter[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # a sum over the samples hands the backward stride-0 cotangents (written once, not per
    # chunk), with unused results, on both routes; ``dense`` mixes in one of a cotangent per
    # sample (without it the outputs route forms its cyclic cotangent rows once for all chunks)
    monkeypatch.setattr(_tree, "CHUNK", 32)
    chain = _chain("random2")
    kern = _tree.tree_kernel(chain)
    nf = chain._num_frames
    frames = [nf - 1, 2, nf - 1] if subset else list(range(nf))
    g = torch.Generator().manual_seed(27)
    qc = torch.randn(4, 70, chain.n_joints, generator=g, dtype=torch.float64, requires_grad=True)
    wv = torch.randn(4, len(frames), 1, 4, 4, generator=g, dtype=torch.float64)
    dense_w = torch.randn(4, 70, 4, 4, generator=g, dtype=torch.float64) * dense
    out = _tree.tree_transforms(kern, qc, frames)
    loss = sum((o.sum(1, keepdim=True) * wv[:, i]).sum() for i, o in enumerate(out) if i != 1)
    if dense:
        loss = loss + (out[-1] * dense_w).sum()
    (got,) = torch.autograd.grad(loss, qc)
    w = wv.expand(4, len(frames), 70, 4, 4).clone()
    w[:, 1] = 0.0
    w[:, -1] += dense_w
    _close(got, twin_grad(kern, qc, frames, w), 1e-12, f"subset {subset} dense {dense}")
    assert taken["rerun" if subset else "outputs"] == 3


@pytest.mark.parametrize("name", ["iiwa7", "branched", "humanoid", "mjcf", "prismatic", "shared"])
def test_one_frame_under_reverse_mode_by_the_screw_kernel(name: str) -> None:
    # one frame on many samples with gradients takes the serial screw kernel of its path
    # (where that reproduces the tree kernel, checked once; else the tree kernel): values
    # against the lift route, gradients (a per-sample and a stride-0 cotangent) against
    # autograd through the full kernel's twin
    chain = _chain(name)
    full = _tree.tree_kernel(chain)
    nf = chain._num_frames
    f = max(range(nf), key=lambda i: (len(chain.parents_indices[i]), i))
    frame = chain.idx_to_frame[f]
    g = torch.Generator().manual_seed(31)
    b = _bridge._ONE_FRAME_SAMPLES + 40
    qc, w = tree_case(3, b, chain.n_joints, 1, g)
    out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), frames=[frame])[frame]
    route = full._screw_routes.get(f)
    if name != "shared":  # a joint moving two frames of the path: no screw chain for it
        assert route is not None
        # the iiwa 7's path moves every joint in order: the kernel reads q with no gather
        assert (route[1] is None) == (name == "iiwa7")
    with torch.no_grad():
        ref = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method="lift")[frame]
    _close(out.coeffs, ref.coeffs, 1e-11, f"{name} values")
    (got,) = torch.autograd.grad((out.coeffs * w[:, 0]).sum(), qc, retain_graph=True)
    _close(got, twin_grad(full, qc, [f], w), 1e-10, f"{name} gradient")
    (got_sum,) = torch.autograd.grad(out.coeffs.sum(), qc)
    ones = torch.ones_like(w)
    _close(got_sum, twin_grad(full, qc, [f], ones), 1e-10, f"{name} gradient of a sum")
    # second order (create_graph): a Hessian-vector product against the twin's
    out2 = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), frames=[frame])[frame]
    (gg,) = torch.autograd.grad(out2.coeffs.pow(2).sum(), qc, create_graph=True)
    (hv,) = torch.autograd.grad(gg.sum(), qc)
    top = full.run(qc.permute(0, 2, 1), [f])[:, 0].permute(0, 3, 1, 2)  # (K+1, B, 3, 4)
    (gg_ref,) = torch.autograd.grad(top.pow(2).sum(), qc, create_graph=True)
    (hv_ref,) = torch.autograd.grad(gg_ref.sum(), qc)
    _close(hv, hv_ref, 1e-9, f"{name} Hessian-vector product")


@pytest.mark.parametrize("pattern", ["mixed", "same"])
@pytest.mark.parametrize("name", ["iiwa7", "branched", "prismatic"])
def test_frames_sharing_a_slot_fold_into_one_wrench_series(
    name: str, pattern: str, taken: Counter[str]
) -> None:
    # a frame fixed to an earlier frame of its anchor slot (no joint's parent) has no wrench
    # series of its own: its cotangent folds into that frame's (T^f2 = T^f1 C, C constant).
    # Cotangents mixed: some frames the same for every sample (folded once per backward),
    # the others per sample (folded per chunk); or all the same for every sample (the
    # adjoint's cotangents then have one lane, broadcast); several chunks; against the twin
    chain = _chain(name)
    kern = _tree.tree_kernel(chain)
    nf = chain._num_frames
    frames = list(range(nf))
    g = torch.Generator().manual_seed(5)
    b = 700
    qc, w = tree_case(4, b, chain.n_joints, nf, g)
    same = [f % 2 == 0 or pattern == "same" for f in frames]
    wv = torch.randn(5, nf, 1, 4, 4, generator=g, dtype=torch.float64)
    out = _tree.tree_transforms(kern, qc, frames)
    loss = sum(
        (o.sum(1, keepdim=True) * wv[:, f]).sum() if same[f] else (o * w[:, f]).sum()
        for f, o in enumerate(out)
    )
    (got,) = torch.autograd.grad(loss, qc)
    mask = torch.tensor(same)[None, :, None, None, None]
    ref = twin_grad(kern, qc, frames, torch.where(mask, wv.expand_as(w), w))
    _close(got, ref, 1e-12, f"{name} mixed cotangents")
    # from the outputs: several all-frames chunks, or (every cotangent the same for every
    # sample, a wide tree) frame by frame
    assert taken["outputs"] > 1 or (pattern == "same" and taken["frames"] == 1)
    adj = next(reversed(kern._out_adjoints.values()))  # this call's
    assert adj.gout.shape[-1] == (1 if pattern == "same" else adj.tt.shape[-1])
    # frames merged: the iiwa 7's flange frame into link 7, the slides' tip into d (c, also in
    # a's slot, is joint jd's parent frame and keeps its own series), four in the branched tree
    merged = len(adj.g_at) - len(adj.needs_output)
    assert merged == {"iiwa7": 1, "branched": 4, "prismatic": 1}[name]


def _hvp(loss, qc: Tensor, v: Tensor) -> Tensor:  # noqa: ANN001
    """Hessian-vector product of ``loss(q)`` at ``qc`` by double reverse mode."""
    q = qc.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(loss(q), q, create_graph=True)
    (hv,) = torch.autograd.grad((g * v).sum(), q)
    return hv


@pytest.mark.parametrize(("name", "batch"), [("iiwa7", 4), ("branched", 4), ("iiwa7", 1100)])
def test_hessian_vector_products_match_the_lift_route(name: str, batch: int) -> None:
    """Second order through the kernel (``create_graph=True``: its backward differentiates the
    out-of-place twin) equals double autograd through pk's own FK on HyperTensors, for a loss
    of every frame's coefficients, the jerk penalty of the frames, that of their hyper-states
    and of the end frame alone (at 1100 samples its single-frame route is the screw kernel's),
    each with a term of its own in q: an HVP missing the kernel's part would still be nonzero.
    Order 3 (jerk); 1100 samples cross the wide chunks' depth-first plans."""
    from torch_hyper import HyperSE3, losses

    chain = named_chain(name)
    end = chain.get_frame_names()[-1]
    g = torch.Generator().manual_seed(12)
    qc = 0.5 * torch.randn(4, batch, chain.n_joints, generator=g, dtype=torch.float64)
    v = torch.randn(qc.shape, generator=g, dtype=torch.float64)

    def frames(q: Tensor, method: str, subset: list[str] | None = None) -> dict:
        return thpk.forward_kinematics(
            chain, HyperTensor.from_coeffs(q), frames=subset, method=method
        )

    def states(q: Tensor, method: str) -> dict:
        if method == "tree":
            return thpk.hyper_states(chain, HyperTensor.from_coeffs(q))
        return {k: HyperSE3.from_transform(x) for k, x in frames(q, "lift").items()}

    cases = {
        "squares": lambda q, m: sum((x.coeffs**2).sum() for x in frames(q, m).values()),
        "penalty": lambda q, m: losses.jerk_penalty(frames(q, m)),
        "states": lambda q, m: losses.jerk_penalty(states(q, m), rotation_weight=0.5),
        "end": lambda q, m: (frames(q, m, [end])[end].coeffs ** 2).sum(),
    }
    for what, loss in cases.items():
        got = _hvp(lambda q: loss(q, "tree") + (q**2).sum(), qc, v)  # noqa: B023
        ref = _hvp(lambda q: loss(q, "lift") + (q**2).sum(), qc, v)  # noqa: B023
        _close(got, ref, 1e-12, f"{name} B={batch} {what}")


def test_gradgradcheck_through_the_kernel() -> None:
    """``gradgradcheck`` (finite differences of the first derivatives) on a small tree case:
    three frames of the branched tree, two of them on different branches, order 2."""
    chain = named_chain("branched")
    kern = _tree.tree_kernel(chain)
    n = chain._num_frames
    frames = (n // 3, n // 2, n - 1)
    g = torch.Generator().manual_seed(13)
    qc = torch.randn(3, 1, chain.n_joints, generator=g, dtype=torch.float64, requires_grad=True)

    def fn(q: Tensor) -> tuple[Tensor, ...]:
        return _tree_grad.TreeFunction.apply(q, kern, frames)

    assert torch.autograd.gradgradcheck(fn, (qc,), eps=1e-6, atol=1e-6, rtol=1e-5)
