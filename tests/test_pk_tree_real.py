"""The frame-tree kernel and its fast backward on real robot trees, against the lift route.

The vendored URDFs of ``tests/data`` (see test_real_urdf_models.py for their sources) at orders
4 and 5, on one sample and on 1500 (several forward chunks and backward chunks, the frame-wise
adjoint, the serial screw route of one frame under reverse mode). Reference: pk's own FK run on
HyperTensors (``method="lift"``) and plain autograd through it. Checked: every frame's
coefficients, and the gradients w.r.t. the joint coefficients (every order) of

* a dense per-sample loss over every frame (and again on the same graph: the rerun route),
* the same over a subset of frames (a deep frame alone, a middle frame and leaves),
* origin penalties of every frame (the cotangents of one coefficient's translation columns),
* a snap penalty of the hyper-states of every frame, translation and rotation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pytest
import pytorch_kinematics as pk
import torch
from torch import Tensor

import torch_hyper.pk as thpk
from tests._trees import close
from torch_hyper import HyperTensor, losses

DATA = Path(__file__).parent / "data"

#: id -> (file, a middle frame); what each brings
MODELS = {
    "kinova": ("kinova/kinova.urdf", "j2s6s200_link_3"),  # continuous joints, two fingers
    "panda": ("panda/panda.urdf", "panda_link4"),  # prismatic fingers, fixed tool frames
    "talos_left_arm": ("talos_left_arm/talos_left_arm.urdf", "arm_left_4_link"),  # gripper
    "ur5": ("ur5/ur5.urdf", "forearm_link"),  # a serial chain with fixed end frames
    "wx250s": ("wx250s/wx250s.urdf", "upper_forearm_link"),  # gripper, many fixed frames
}

#: float64 tolerance relative to max(1, |reference|)
RTOL = 1e-12


def _chain(name: str) -> pk.Chain:
    return thpk.build_chain_from_urdf(DATA / MODELS[name][0])


def _q(order: int, batch: int, n: int, g: torch.Generator) -> Tensor:
    """Joint coefficients: angles over a full turn, higher coefficients of order one."""
    qc = 0.7 * torch.randn(order + 1, batch, n, generator=g, dtype=torch.float64)
    qc[0] = math.pi * (2 * torch.rand(batch, n, generator=g, dtype=torch.float64) - 1)
    return qc


def _subsets(chain: pk.Chain, middle: str) -> dict[str, list[str]]:
    """A deepest frame alone, and a middle frame with the leaves of the tree."""
    parent = [int(p) for p in chain._direct_parent_idx.tolist()]
    depth = [0] * len(parent)
    for f in range(len(parent)):  # pk's frames are in breadth-first order: parents first
        depth[f] = 0 if parent[f] < 0 or parent[f] == f else depth[parent[f]] + 1
    leaves = [f for f in range(len(parent)) if f not in set(parent)]
    deep = max(range(len(parent)), key=depth.__getitem__)
    names = chain.idx_to_frame
    return {"deep": [names[deep]], "leaves": [middle] + [names[f] for f in leaves]}


def _dense(order: int, w: dict[str, Tensor]) -> Callable[[dict[str, HyperTensor]], Tensor]:
    """sum_f <translation of coefficient K, w_f> + the sum of every coefficient of f."""

    def loss(out: dict[str, HyperTensor]) -> Tensor:
        return sum(
            (t.coeffs[order, :, :3, 3] * w[f]).sum() + t.coeffs.sum() for f, t in out.items()
        )

    return loss


@pytest.mark.parametrize("batch", [1, 1500])
@pytest.mark.parametrize("name", list(MODELS))
def test_real_tree_values_and_gradients(name: str, batch: int) -> None:
    chain = _chain(name)
    n = chain.n_joints
    frames = chain.get_frame_names(exclude_fixed=False)
    order = 5 if batch == 1 else 4
    g = torch.Generator().manual_seed(7 * n + batch)
    qc = _q(order, batch, n, g)
    w = {f: torch.randn(batch, 3, generator=g, dtype=torch.float64) for f in frames}
    loss = _dense(order, w)

    ql = qc.clone().requires_grad_(True)
    ref = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(ql), method="lift")
    qt = qc.clone().requires_grad_(True)
    got = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qt))
    assert list(got) == list(ref) == frames
    for f in frames:
        close(got[f].coeffs.detach(), ref[f].coeffs.detach(), RTOL, f"{name} {f}")

    (g_ref,) = torch.autograd.grad(loss(ref), ql, retain_graph=True)
    lt = loss(got)
    (g_got,) = torch.autograd.grad(lt, qt, retain_graph=True)
    close(g_got, g_ref, RTOL, f"{name}: dense loss over every frame")
    (g_again,) = torch.autograd.grad(lt, qt)  # the results no longer held: the rerun route
    close(g_again, g_ref, RTOL, f"{name}: second backward")

    for what, sub in _subsets(chain, MODELS[name][1]).items():
        (g_ref,) = torch.autograd.grad(loss({f: ref[f] for f in sub}), ql, retain_graph=True)
        qs = qc.clone().requires_grad_(True)
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qs), frame_names=sub)
        (g_got,) = torch.autograd.grad(loss(out), qs)
        close(g_got, g_ref, RTOL, f"{name}: dense loss over the {what} frames")

    (g_ref,) = torch.autograd.grad(losses.motion_penalty(ref, order), ql)
    qt = qc.clone().requires_grad_(True)
    out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qt))
    (g_got,) = torch.autograd.grad(losses.motion_penalty(out, order), qt)
    close(g_got, g_ref, RTOL, f"{name}: origin penalties of order {order}")


@pytest.mark.parametrize("batch", [1, 1500])
@pytest.mark.parametrize("name", ["panda", "talos_left_arm"])
def test_real_tree_state_snap_gradients(name: str, batch: int) -> None:
    chain = _chain(name)
    g = torch.Generator().manual_seed(batch)
    qc = _q(4, batch, chain.n_joints, g)
    grads = []
    for method, q in (("lift", qc.clone()), ("tree", qc.clone())):
        q.requires_grad_(True)
        states = thpk.hyper_states(chain, HyperTensor.from_coeffs(q), method=method)
        (gq,) = torch.autograd.grad(losses.snap_penalty(states, rotation_weight=0.5), q)
        grads.append(gq)
    close(grads[1], grads[0], RTOL, f"{name}: snap penalty of every hyper-state")
