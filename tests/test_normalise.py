"""``h = g~ g^-1`` as one autograd node (torch_hyper/_normalise.py) and the hyper-states of pk
frames built on it.

References: autograd through the op-by-op closed form (``normalise_reference``, the route
``torch.func`` and compile take), ``torch.autograd.gradcheck``, central differences of a loss,
the lift route of the pk bridge (pk's own FK on HyperTensors) and Theorem 2 on the screw chain.
"""

from __future__ import annotations

import math

import pytest
import torch

import torch_hyper.pk as thpk
from tests.pk_models import Trajectory, named_chain
from torch_hyper import HyperSE3, HyperTensor, losses
from torch_hyper import _normalise as N
from torch_hyper._reuse import release

# (), (1,) and (7,) take the batched-product form; (3, 205) and (600,) the samples-innermost one
BATCHES = [(), (1,), (7,), (3, 205), (600,)]


def _stack(batch: tuple[int, ...], dtype: torch.dtype, layout: str, seed: int = 0) -> torch.Tensor:
    """A real hyper pose stack (K = 4) of the iiwa 7's flange: the tree kernel's batch-last
    views (``"kernel"``) or a contiguous copy (``"contiguous"``)."""
    g = torch.Generator().manual_seed(seed)
    chain = named_chain("iiwa7") if dtype == torch.float64 else named_chain("iiwa7").to(dtype=dtype)
    qc = torch.randn((5,) + batch + (7,), generator=g, dtype=torch.float64).to(dtype)
    c = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), "iiwa_link_ee")["iiwa_link_ee"]
    c = c.coeffs.detach()
    return (c.contiguous() if layout == "contiguous" else c).requires_grad_(True)


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("layout", ["kernel", "contiguous"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_values_and_gradients_match_autograd_through_the_closed_form(
    batch: tuple[int, ...], layout: str, dtype: torch.dtype
) -> None:
    c = _stack(batch, dtype, layout)
    tol = 1e-12 if dtype == torch.float64 else 2e-5
    h, pose = N.normalise(c)
    h_ref, pose_ref = N.normalise_reference(c)
    assert h.shape == h_ref.shape and pose.shape == pose_ref.shape
    torch.testing.assert_close(h, h_ref, rtol=tol, atol=tol)
    torch.testing.assert_close(pose, pose_ref, rtol=0, atol=0)
    assert pose.data_ptr() != c.data_ptr()  # a tensor of its own, not a view of the input
    g = torch.Generator().manual_seed(1)
    gh = torch.randn(h.shape, generator=g, dtype=torch.float64).to(dtype)
    gp = torch.randn(pose.shape, generator=g, dtype=torch.float64).to(dtype)
    for with_h, with_pose in [(True, True), (True, False), (False, True)]:
        outs = [o for o, w in ((h, with_h), (pose, with_pose)) if w]
        refs = [o for o, w in ((h_ref, with_h), (pose_ref, with_pose)) if w]
        cots = [t for t, w in ((gh, with_h), (gp, with_pose)) if w]
        (got,) = torch.autograd.grad(outs, c, cots, retain_graph=True)
        (ref,) = torch.autograd.grad(refs, c, cots, retain_graph=True)
        torch.testing.assert_close(got, ref, rtol=tol, atol=tol * 10)
        assert got.shape == c.shape


def test_gradcheck_and_double_backward() -> None:
    c = _stack((2,), torch.float64, "kernel")
    assert torch.autograd.gradcheck(N.normalise, (c,))
    assert torch.autograd.gradgradcheck(N.normalise, (c,))


@pytest.mark.parametrize("batch", [(3,), (600,)])
def test_gradient_matches_central_differences(batch: tuple[int, ...]) -> None:
    c0 = _stack(batch, torch.float64, "contiguous").detach()
    g = torch.Generator().manual_seed(2)
    w = torch.randn(c0.shape[:-2] + (3, 4), generator=g, dtype=torch.float64)
    v = torch.randn(c0.shape, generator=g, dtype=torch.float64)

    def loss(c: torch.Tensor) -> torch.Tensor:
        h, pose = N.normalise(c)
        return (h * w).sum() + pose[..., :3, 3].square().sum()

    c = c0.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(loss(c), c)
    eps = 1e-6
    with torch.no_grad():
        fd = (loss(c0 + eps * v) - loss(c0 - eps * v)) / (2 * eps)
    assert math.isclose(float((grad * v).sum()), float(fd), rel_tol=1e-7)


def test_the_state_is_theorem_2s() -> None:
    """From the hyper transform of the iiwa 7's flange to the hyper-state that Theorem 2 gives
    on its screw chain directly (independent of the closed-form inverse)."""
    robot = named_chain("iiwa7")
    from torch_hyper.robots import iiwa7

    screw = iiwa7().screw_chain
    g = torch.Generator().manual_seed(3)
    for b in (4, 700):
        qc = torch.randn(5, b, 7, generator=g, dtype=torch.float64)
        state = thpk.hyper_states(robot, HyperTensor.from_coeffs(qc), "iiwa_link_ee")
        ref = screw.hyper_state(HyperTensor.from_coeffs(qc))
        torch.testing.assert_close(state["iiwa_link_ee"].coeffs, ref.coeffs, rtol=1e-11, atol=1e-11)


def test_under_torch_func_the_reference_route_runs() -> None:
    c = _stack((5,), torch.float64, "contiguous").detach()

    def f(x: torch.Tensor) -> torch.Tensor:
        h, pose = N.normalise(x)
        return h[4].square().sum() + pose.sum()

    got = torch.func.grad(f)(c)
    x = c.clone().requires_grad_(True)
    h, pose = N.normalise_reference(x)
    (ref,) = torch.autograd.grad(h[4].square().sum() + pose.sum(), x)
    torch.testing.assert_close(got, ref, rtol=1e-12, atol=1e-12)
    per = torch.func.vmap(torch.func.grad(f))(c.unsqueeze(0).expand(2, *c.shape))
    torch.testing.assert_close(per[1], ref, rtol=1e-12, atol=1e-12)


def test_an_edited_result_fails_at_backward() -> None:
    c = _stack((600,), torch.float64, "kernel")
    h, _ = N.normalise(c)
    loss = h.square().sum()
    with torch.no_grad():
        h.mul_(2.0)
    with pytest.raises(RuntimeError, match="inplace"):
        loss.backward()


def test_pooled_cotangents_held_by_the_caller_are_not_overwritten() -> None:
    """A cotangent still held (a leaf's ``.grad``) is never handed out again; a dropped one is."""
    release()
    c1 = _stack((600,), torch.float64, "contiguous", seed=4)
    c2 = _stack((600,), torch.float64, "contiguous", seed=5)
    N.normalise(c1)[0].square().sum().backward()
    first = c1.grad.clone()
    N.normalise(c2)[0].square().sum().backward()
    torch.testing.assert_close(c1.grad, first, rtol=0, atol=0)
    assert c1.grad.data_ptr() != c2.grad.data_ptr()
    (ref,) = torch.autograd.grad(N.normalise_reference(c2)[0].square().sum(), c2)
    torch.testing.assert_close(c2.grad, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["iiwa7", "branched"])
@pytest.mark.parametrize("b", [5, 600])
def test_hyper_states_snap_gradients_match_the_lift_route(name: str, b: int) -> None:
    """Every frame's hyper-state, a snap penalty on each frame origin and one on a body point:
    value and gradient by the tree kernel and the fused normalisation against pk's own FK on
    HyperTensors (the lift route, autograd throughout)."""
    chain = named_chain(name)
    times = torch.linspace(-1.0, 1.0, b, dtype=torch.float64)
    traj = Trajectory.random(chain.n_joints, seed=6)
    qc = traj.coeffs(times, 4).detach().requires_grad_(True)
    point = torch.tensor([0.01, -0.02, 0.03], dtype=torch.float64)

    def loss(method: str) -> tuple[torch.Tensor, torch.Tensor]:
        states = thpk.hyper_states(chain, HyperTensor.from_coeffs(qc), method=method)
        total = sum(losses.snap_penalty(s) for s in states.values())
        last = list(states.values())[-1]
        total = total + losses.jerk_penalty(last.point(point + last.translation))
        (grad,) = torch.autograd.grad(total, qc)
        return total.detach(), grad

    val, grad = loss("tree")
    val_ref, grad_ref = loss("lift")
    torch.testing.assert_close(val, val_ref, rtol=1e-10, atol=0)
    torch.testing.assert_close(grad, grad_ref, rtol=1e-9, atol=1e-9 * float(grad_ref.abs().max()))


def test_hyper_states_of_a_subset_are_those_of_all_frames() -> None:
    chain = named_chain("branched")
    qc = Trajectory.random(chain.n_joints, seed=7).coeffs(torch.linspace(0, 1, 9), 4)
    q = HyperTensor.from_coeffs(qc.to(torch.float64))
    every = thpk.hyper_states(chain, q)
    names = list(every)[-3:]
    some = thpk.hyper_states(chain, q, names)
    assert list(some) == names
    for n in names:
        assert isinstance(some[n], HyperSE3)
        torch.testing.assert_close(some[n].coeffs, every[n].coeffs, rtol=1e-13, atol=1e-13)
        torch.testing.assert_close(some[n].pose, every[n].pose, rtol=0, atol=0)
