"""Motion penalties of a frame's origin straight from its hyper transform (``losses`` on a
HyperTensor (..., 4, 4), and on a HyperSE3 built by ``from_transform``): one node whose
backward writes a cotangent zero but one column, in lazily zeroed memory
(torch_hyper/_origin.py, torch_hyper/_reuse.py).

References: the op-by-op penalty of the translation column indexed as a HyperTensor (autograd
through the indexing), the hyper-state's point route (``h [r; 1]``), ``gradcheck``, central
differences through the pk tree kernel.
"""

from __future__ import annotations

import math

import pytest
import torch

import torch_hyper.pk as thpk
from tests._refs import assert_grads_match_central
from tests.pk_models import Trajectory, named_chain
from torch_hyper import HyperSE3, HyperTensor, losses
from torch_hyper import _origin as O
from torch_hyper import _quadrature as Q

KW = [
    {},
    {"reduction": "simpson", "dt": 0.01},
    {"reduction": "trapezoid", "times": "grid"},
]


def _frames(name: str, b: int, seed: int = 0) -> tuple[object, torch.Tensor]:
    chain = named_chain(name)
    times = torch.linspace(-1.0, 1.0, b, dtype=torch.float64)
    qc = Trajectory.random(chain.n_joints, seed=seed).coeffs(times, 4).detach()
    return chain, qc.requires_grad_(True)


def _kw(kw: dict, b: int) -> dict:
    if kw.get("times") == "grid":
        return {**kw, "times": torch.linspace(-1.0, 1.0, b, dtype=torch.float64) ** 3}
    return kw


@pytest.mark.parametrize("b", [1, 7, 601])
@pytest.mark.parametrize("kw", KW, ids=["mean", "simpson", "trapezoid"])
def test_origin_penalties_of_every_frame_match_the_indexed_translation(b: int, kw: dict) -> None:
    """Every frame of a branched tree, snap and jerk of each (two cotangents per frame, summed
    by autograd): value and gradient against the op-by-op penalty of ``T[..., :3, 3]``."""
    if b == 1 and kw:
        b = 3  # an integrating rule needs samples along time
    chain, qc = _frames("branched", b)
    kw = _kw(kw, b)

    def total(fused: bool) -> tuple[torch.Tensor, torch.Tensor]:
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
        if fused:
            val = sum(
                losses.snap_penalty(t, **kw) + losses.jerk_penalty(t, **kw) for t in out.values()
            )
        else:
            val = sum(
                losses.derivative_penalty(t[..., :3, 3], 4, **kw)
                + losses.derivative_penalty(t[..., :3, 3], 3, **kw)
                for t in out.values()
            )
        (g,) = torch.autograd.grad(val, qc)
        return val.detach(), g

    val, grad = total(True)
    ref, ref_grad = total(False)
    torch.testing.assert_close(val, ref, rtol=1e-12, atol=0)
    torch.testing.assert_close(grad, ref_grad, rtol=1e-11, atol=1e-11 * float(ref_grad.abs().max()))
    # again (fresh cotangents, the gradient memory pooled) and with a held gradient in between
    again = total(True)
    torch.testing.assert_close(again[1], grad, rtol=0, atol=0)


@pytest.mark.parametrize("b", [3, 600])
def test_a_state_from_a_transform_takes_its_origin_from_it(b: int) -> None:
    """``snap_penalty(HyperSE3.from_transform(T))`` (the origin, read from T) against the
    hyper-state's own point route (``point=`` the origin: ``h [r; 1]``)."""
    chain, qc = _frames("iiwa7", b, seed=1)
    out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), "iiwa_link_ee")
    state = HyperSE3.from_transform(out["iiwa_link_ee"])
    assert state._source is not None
    val = losses.snap_penalty(state)
    ref = losses.snap_penalty(state, point=state.translation)
    torch.testing.assert_close(val, ref, rtol=1e-12, atol=0)
    (g,) = torch.autograd.grad(val, qc, retain_graph=True)
    (g_ref,) = torch.autograd.grad(ref, qc)
    torch.testing.assert_close(g, g_ref, rtol=1e-9, atol=1e-9 * float(g_ref.abs().max()))
    # hyper_states hands out such states at every batch size
    for st in thpk.hyper_states(chain, HyperTensor.from_coeffs(qc)).values():
        assert st._source is not None


def test_a_rotation_weight_normalises_the_transform_first() -> None:
    chain, qc = _frames("iiwa7", 9, seed=2)
    t = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), "iiwa_link_7")["iiwa_link_7"]
    for rotation in ("angular", "phi"):
        got = losses.motion_penalty(t, 3, rotation_weight=0.3, rotation=rotation)
        ref = losses.motion_penalty(
            HyperSE3.from_transform(t), 3, rotation_weight=0.3, rotation=rotation
        )
        torch.testing.assert_close(got, ref, rtol=1e-13, atol=0)


def test_gradcheck_and_double_backward() -> None:
    g = torch.Generator().manual_seed(3)
    stack = torch.randn(5, 5, 4, 4, generator=g, dtype=torch.float64, requires_grad=True)
    w = Q.sample_weights(torch.Size([5]), "simpson", None, 0.1, 0, torch.float64, stack.device)

    def f(s: torch.Tensor) -> torch.Tensor:
        return O.squared_origin_derivative_sum(s, 3, w)

    assert torch.autograd.gradcheck(f, (stack,))
    assert torch.autograd.gradgradcheck(f, (stack,))


def test_gradient_through_the_tree_kernel_matches_central_differences() -> None:
    chain = named_chain("random1")
    traj = Trajectory.random(chain.n_joints, seed=4, requires_grad=True)
    times = torch.linspace(-0.5, 0.5, 5, dtype=torch.float64)

    def loss(theta: torch.Tensor, amp: torch.Tensor) -> torch.Tensor:
        tr = Trajectory(theta, amp, traj.omega, traj.phase)
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(tr.coeffs(times, 4)))
        return sum(losses.snap_penalty(t, reduction="simpson", dt=0.25) for t in out.values())

    val = loss(traj.theta, traj.amp)
    grads = torch.autograd.grad(val, (traj.theta, traj.amp))
    assert_grads_match_central(loss, (traj.theta, traj.amp), grads, every=5)


def test_under_torch_func_the_op_by_op_route_runs() -> None:
    chain, qc = _frames("iiwa7", 4, seed=5)
    qc = qc.detach()

    def f(x: torch.Tensor) -> torch.Tensor:
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(x), "iiwa_link_ee")
        return losses.snap_penalty(out["iiwa_link_ee"])

    got = torch.func.grad(f)(qc)
    x = qc.clone().requires_grad_(True)
    (ref,) = torch.autograd.grad(f(x), x)
    torch.testing.assert_close(got, ref, rtol=1e-11, atol=1e-11 * float(ref.abs().max()))


def test_bad_input_is_refused_with_a_message() -> None:
    chain, qc = _frames("iiwa7", 3, seed=6)
    t = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), "iiwa_link_ee")["iiwa_link_ee"]
    with pytest.raises(ValueError, match="point= is only meaningful"):
        losses.snap_penalty(t, point=torch.zeros(3, 3, dtype=torch.float64))
    low = HyperTensor.from_coeffs(t.coeffs[:3])
    with pytest.raises(ValueError, match="order 2; this penalty needs >= 4"):
        losses.snap_penalty(low)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\) \(or a hyper transform"):
        losses.snap_penalty(HyperTensor.from_coeffs(t.coeffs[..., :2]))
    with pytest.raises(ValueError, match="j must be an int"):
        losses.motion_penalty(t, 0)
    assert math.isfinite(float(losses.snap_penalty(t)))


def test_a_state_whose_transform_was_edited_keeps_its_own_coefficients() -> None:
    """Edited in place after the state was built, the transform no longer describes it: the
    origin penalty then comes from the state's own ``h`` (as before the edit), not the edit."""
    chain, qc = _frames("iiwa7", 4, seed=7)
    with torch.no_grad():
        t = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), "iiwa_link_ee")
        stack = t["iiwa_link_ee"].coeffs.clone()
        state = HyperSE3.from_transform(HyperTensor.from_coeffs(stack))
        before = losses.snap_penalty(state)
        assert state._origin_source() is stack
        stack[4] *= 2.0
        assert state._origin_source() is None
        after = losses.snap_penalty(state)
    ref = losses.snap_penalty(state, point=state.translation)
    torch.testing.assert_close(after, before, rtol=1e-12, atol=0)
    torch.testing.assert_close(after, ref, rtol=1e-12, atol=0)


@pytest.mark.parametrize("time_dim", [0, 1, -1])
def test_a_batch_of_trajectories_reduces_along_its_time_axis(time_dim: int) -> None:
    """(3, 5) samples: Simpson along ``time_dim`` (odd length there), mean over the other."""
    chain = named_chain("iiwa7")
    g = torch.Generator().manual_seed(8)
    shape = (5, 3) if time_dim == 0 else (3, 5)
    qc = torch.randn((5,) + shape + (7,), generator=g, dtype=torch.float64).requires_grad_(True)
    t = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), "iiwa_link_ee")["iiwa_link_ee"]
    kw = {"reduction": "simpson", "dt": 0.1, "time_dim": time_dim}
    val = losses.snap_penalty(t, **kw)
    ref = losses.derivative_penalty(t[..., :3, 3], 4, **kw)
    torch.testing.assert_close(val, ref, rtol=1e-12, atol=0)
    (g1,) = torch.autograd.grad(val, qc, retain_graph=True)
    (g2,) = torch.autograd.grad(ref, qc)
    torch.testing.assert_close(g1, g2, rtol=1e-10, atol=1e-10 * float(g2.abs().max()))


def _mixed_total(chain: object, qc: torch.Tensor, fused: bool, hook: bool = False) -> torch.Tensor:
    """One loss per frame of the branched tree, of four kinds in turn: an origin snap penalty
    alone (its cotangent zero but one column), a dense per-sample loss, an origin jerk penalty
    plus a dense loss (cotangents summed by autograd), no loss at all. ``fused`` False: the
    origin penalties op by op on the indexed translation."""
    out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
    total = qc.new_zeros(())
    for i, t in enumerate(out.values()):
        if hook and i % 4 == 0:
            t.coeffs.register_hook(lambda g: g.add_(0.25))  # edits the cotangent in place

        def origin(j: int, t: HyperTensor = t) -> torch.Tensor:
            if fused:
                return losses.motion_penalty(t, j)
            return losses.derivative_penalty(t[..., :3, 3], j)

        dense = (t.coeffs[2, ..., :3, :] ** 2).sum() * 0.1
        total = total + [origin(4), dense, origin(3) + dense, 0.0 * qc.sum()][i % 4]
    return total


@pytest.mark.parametrize("b", [1, 7, 601])
def test_the_tree_reads_an_origin_cotangent_by_its_column(b: int) -> None:
    """The tree kernel's backward reads an origin penalty's cotangent (zero but coefficient
    j's translation column) by that column alone, chunk by chunk (B = 601 makes several
    backward chunks), next to dense, summed and missing cotangents; a hook that edits the
    cotangent in place makes it an ordinary dense one (its version changed). Gradients
    against the op-by-op penalties, in turn without and with the hook (the same buffers: a
    column read after a dense one must not see its leftovers) and again warm."""
    chain, qc = _frames("branched", b, seed=3)
    first = None
    for hook in (False, True, False):
        val = _mixed_total(chain, qc, True, hook)
        (g,) = torch.autograd.grad(val, qc)
        ref = _mixed_total(chain, qc, False, hook)
        (g_ref,) = torch.autograd.grad(ref, qc)
        torch.testing.assert_close(val, ref, rtol=1e-12, atol=0)
        torch.testing.assert_close(g, g_ref, rtol=1e-11, atol=1e-11 * float(g_ref.abs().max()))
        if first is None:
            first = g
    assert first is not None
    torch.testing.assert_close(g, first, rtol=0, atol=0)


def test_an_origin_cotangent_is_marked_until_it_is_edited() -> None:
    """``origin_column`` names coefficient j of an origin penalty's cotangent as written, and
    nothing once it was edited in place or for any other tensor."""
    stack = torch.randn(5, 300, 4, 4, dtype=torch.float64, requires_grad=True)
    seen: list[int | None] = []

    def grab(g: torch.Tensor) -> None:
        seen.append(O.origin_column(g))
        g.add_(0.0)
        seen.append(O.origin_column(g))

    view = stack * 1.0
    view.register_hook(grab)
    O.squared_origin_derivative_sum(view, 3, torch.ones((), dtype=torch.float64)).backward()
    assert seen == [3, None]
    assert O.origin_column(torch.zeros(5, 300, 4, 4)) is None
    # zero but that column: the mark's promise, checked on the gradient autograd delivered
    g = stack.grad
    assert g is not None and bool((g[3, :, :3, 3] != 0).all())
    g = g.clone()
    g[3, :, :3, 3] = 0.0
    assert bool((g == 0).all())


def _own(state: HyperSE3) -> HyperSE3:
    """The same state without its source transform (its origin penalty takes the point route)."""
    return HyperSE3(state.coeffs, state.pose)


def _indexed_sum(bodies: list, j: int, kw: dict) -> torch.Tensor:
    """The reference: each body's origin penalty op by op on its indexed translation."""
    total = torch.zeros((), dtype=torch.float64)
    for x in bodies:
        t = x.point(x.translation) if isinstance(x, HyperSE3) else x[..., :3, 3]
        total = total + losses.derivative_penalty(t, j, **kw)
    return total


@pytest.mark.parametrize("b", [1, 7, 601])
@pytest.mark.parametrize("kw", KW, ids=["mean", "simpson", "trapezoid"])
@pytest.mark.parametrize("form", ["frames", "list", "states", "mixed"])
def test_the_penalty_of_every_frame_at_once_is_the_sum_of_each(b: int, kw: dict, form: str) -> None:
    """``snap_penalty(frames)`` (a mapping, list or tuple of hyper transforms, of
    ``hyper_states`` states, or a mix with states that have no source transform): one node
    for the origins; value and gradient against the sum of every body's op-by-op penalty."""
    if b == 1 and kw:
        b = 3
    chain, qc = _frames("branched", b, seed=5)
    kw = _kw(kw, b)

    def bodies() -> object:
        q = HyperTensor.from_coeffs(qc)
        if form == "frames":
            return thpk.forward_kinematics(chain, q)
        if form == "list":
            return tuple(thpk.forward_kinematics(chain, q).values())
        if form == "states":
            return thpk.hyper_states(chain, q)
        frames = list(thpk.forward_kinematics(chain, q).values())
        # every third body a state of its own h (no source: the point route)
        return [_own(HyperSE3.from_transform(t)) if i % 3 == 0 else t for i, t in enumerate(frames)]

    x = bodies()
    val = losses.snap_penalty(x, **kw)
    (g,) = torch.autograd.grad(val, qc)
    y = bodies()  # a second forward: the first graph is spent
    ref = _indexed_sum(list(y.values()) if isinstance(y, dict) else list(y), 4, kw)
    (g_ref,) = torch.autograd.grad(ref, qc)
    torch.testing.assert_close(val, ref, rtol=1e-12, atol=0)
    torch.testing.assert_close(g, g_ref, rtol=1e-11, atol=1e-11 * float(g_ref.abs().max()))


MIXES = ["all", "jerk", "reversed", "split", "plus-sum", "hole", "twice", "subset"]


def _mixed_loss(mix: str, frames: list, indexed: bool) -> torch.Tensor:
    """Origin penalties of the tree's frames combined as ``mix``: the fused calls, or each
    term's op-by-op reference (``indexed``)."""

    def snap(x: list) -> torch.Tensor:
        return _indexed_sum(x, 4, {}) if indexed else losses.snap_penalty(x)

    def jerk(x: list) -> torch.Tensor:
        return _indexed_sum(x, 3, {}) if indexed else losses.jerk_penalty(x)

    half = len(frames) // 2
    if mix in ("all", "subset"):
        return snap(frames)
    if mix == "jerk":  # coefficient 3 of an order-4 forward: coefficient 4 of R is zero
        return jerk(frames)
    if mix == "reversed":
        return snap(frames[::-1])
    if mix == "split":  # two penalties, two coefficients, on disjoint frames
        return snap(frames[:half]) + 3.0 * jerk(frames[half:])
    if mix == "plus-sum":  # one frame's cotangent the same for every sample
        return snap(frames[1:]) + frames[0].coeffs.sum()
    if mix == "hole":  # one frame's cotangent summed from an origin's and a sum's
        return snap(frames) + frames[half].coeffs.sum()
    assert mix == "twice"  # every frame's cotangent a sum of two origin cotangents
    return snap(frames) + 0.5 * snap(frames)


@pytest.mark.parametrize("b", [7, 601])
@pytest.mark.parametrize("mix", MIXES)
def test_origin_penalties_mixed_in_one_backward_match_op_by_op(b: int, mix: str) -> None:
    """The tree kernel's backward copies one penalty's columns from their shared block (with
    a sum's cotangent on another frame), per frame where the block does not serve (two
    penalties, a frame whose cotangent is summed), and densely where a cotangent is summed;
    over chunk boundaries (601 samples: three backward chunks), with frames merged into their
    slot's first (the branched tree has fixed frames) and on a subset of frames (the backward
    reruns the forward). Value and gradient against the same terms op by op, autograd through
    the indexing."""
    chain, qc = _frames("branched", b, seed=3)
    names = list(chain.frame_to_idx)
    subset = names[::2] if mix == "subset" else None

    def frames() -> list:
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), frames=subset)
        return list(out.values())

    # a dense loss first: the adjoint's cached buffers then hold another call's numbers,
    # which the routes below must overwrite or zero
    torch.autograd.grad(sum(t.coeffs.square().sum() for t in frames()), qc)
    val = _mixed_loss(mix, frames(), indexed=False)
    (g,) = torch.autograd.grad(val, qc)
    ref = _mixed_loss(mix, frames(), indexed=True)
    (g_ref,) = torch.autograd.grad(ref, qc)
    torch.testing.assert_close(val, ref, rtol=1e-12, atol=0)
    torch.testing.assert_close(g, g_ref, rtol=1e-11, atol=1e-11 * float(g_ref.abs().max()))


def test_several_bodies_with_rotation_or_mixed_shapes_go_one_by_one() -> None:
    """A rotational term (each transform normalised) and bodies of different batch shapes
    take the body-by-body route: the same value as the sum of single calls."""
    chain, qc = _frames("branched", 9, seed=2)
    out = list(thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc)).values())
    kw = {"rotation_weight": 0.3, "translation_weight": 2.0}
    both = losses.jerk_penalty(out, **kw)
    torch.testing.assert_close(
        both, sum(losses.jerk_penalty(t, **kw) for t in out), rtol=1e-12, atol=0
    )
    short = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc[:, :4]))
    mixed = [out[0], next(iter(short.values()))]
    torch.testing.assert_close(
        losses.snap_penalty(mixed), sum(losses.snap_penalty(t) for t in mixed), rtol=1e-12, atol=0
    )


def test_several_bodies_refuse_bad_input_with_a_message() -> None:
    chain, qc = _frames("branched", 5)
    out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc))
    with pytest.raises(ValueError, match="no bodies"):
        losses.snap_penalty({})
    with pytest.raises(ValueError, match="one body's point"):
        losses.snap_penalty(out, point=torch.zeros(5, 3, dtype=torch.float64))
    low = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc[:4]))  # order 3
    with pytest.raises(ValueError, match="order 3"):
        losses.snap_penalty(low)
    with pytest.raises(TypeError):
        losses.snap_penalty([out["base"], "not a body"])


@pytest.mark.parametrize("b", [6, 20000])
def test_the_sums_node_hands_back_marked_cotangents(b: int) -> None:
    """Each stack's cotangent from ``squared_origin_derivative_sums`` is marked with its
    coefficient and its place in one block of columns (views of one zeroed tensor, lazily
    zeroed memory for large stacks), zero but that column, and a stack that needs no
    gradient gets none; ``gradcheck`` and ``gradgradcheck`` on a small case."""
    w = Q.sample_weights(torch.Size([b]), "mean", None, None, 0, torch.float64, torch.device("cpu"))
    stacks = [torch.randn(5, b, 4, 4, dtype=torch.float64, requires_grad=True) for _ in range(3)]
    const = torch.randn(5, b, 4, 4, dtype=torch.float64)
    seen: list[int | None] = []
    views = [s * 1.0 for s in stacks]
    blocks: list[tuple[torch.Tensor, int] | None] = []
    for v in views:
        v.register_hook(lambda g: seen.append(O.origin_column(g)))
        v.register_hook(lambda g: blocks.append(O.origin_block(g)))
    val = O.squared_origin_derivative_sums([*views, const], 3, w)
    val.backward()
    assert seen == [3, 3, 3]
    # one block (3, 4, b) of the four stacks' columns, each cotangent's at its own place
    assert all(bk is not None for bk in blocks)
    assert len({id(bk[0]) for bk in blocks if bk}) == 1
    assert sorted(bk[1] for bk in blocks if bk) == [0, 1, 2]
    first = blocks[0]
    assert first is not None and first[0].shape == (3, 4, b)
    ref = sum(O.squared_origin_derivative_sum(s.detach(), 3, w) for s in [*stacks, const])
    torch.testing.assert_close(val, ref, rtol=1e-12, atol=0)
    for k, s in enumerate(stacks):
        g = s.grad
        assert g is not None
        torch.testing.assert_close(g[3, :, :3, 3], 2 * 36 * float(w) * s.detach()[3, :, :3, 3])
        torch.testing.assert_close(first[0][:, k].mT, g[3, :, :3, 3], rtol=0, atol=0)
        rest = g.clone()
        rest[3, :, :3, 3] = 0.0
        assert bool((rest == 0).all())
    if b < 100:
        small = [torch.randn(4, 3, 4, 4, dtype=torch.float64, requires_grad=True) for _ in range(2)]
        w3 = torch.tensor([0.2, 0.5, 0.3], dtype=torch.float64)

        def fn(a: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
            return O.squared_origin_derivative_sums([a, c], 2, w3)

        assert torch.autograd.gradcheck(fn, tuple(small))
        assert torch.autograd.gradgradcheck(fn, tuple(small))


def test_several_bodies_under_torch_func_match_eager() -> None:
    """Under ``torch.func.grad`` (and ``vmap`` of it) the bodies go one by one, op by op: the
    same gradient as the fused node's in eager mode."""
    stacks = torch.randn(3, 5, 7, 4, 4, dtype=torch.float64)

    def total(x: torch.Tensor) -> torch.Tensor:
        return losses.snap_penalty([HyperTensor.from_coeffs(s) for s in x.unbind(0)])

    eager = stacks.clone().requires_grad_(True)
    (g_ref,) = torch.autograd.grad(total(eager), eager)
    torch.testing.assert_close(torch.func.grad(total)(stacks), g_ref, rtol=1e-12, atol=0)
    batched = torch.func.vmap(torch.func.grad(total))(stacks[None].expand(2, *stacks.shape))
    torch.testing.assert_close(batched[1], g_ref, rtol=1e-12, atol=0)
