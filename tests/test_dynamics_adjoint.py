"""The hand-written adjoint of a revolute series-RNEA chunk (``torch_hyper/dynamics/_adjoint.py``).

References: torch's own autograd of the same formulation (``_rnea.USE_ADJOINT = False``: every
op recorded and differentiated by torch's derivative formulas), central differences in float64
(``torch.autograd.gradcheck``) and, for second order, nested autograd of the recorded ops.
Every test also checks that the adjoint really ran (or, for the fallbacks, that it did not).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from torch_hyper import dynamics as D
from torch_hyper.dynamics import _adjoint, _rnea
from torch_hyper.robots import iiwa7

from .test_dynamics import random_tree, tree_urdf

IIWA = str(iiwa7().urdf_path)


def _iiwa_damped(dtype: torch.dtype) -> D.RigidBodyModel:
    """The iiwa 7 with viscous friction on every joint and rotor inertias (every tau term)."""
    text = open(IIWA).read().replace("</joint>", '<dynamics damping="0.4"/></joint>')
    arm = [0.1, 0.2, 0.15, 0.1, 0.05, 0.05, 0.02]
    return D.from_urdf(text, dtype=dtype, damping=True, armature=arm)


def _revolute_tree(dtype: torch.dtype, seed: int = 3) -> D.RigidBodyModel:
    """A branched tree with full random inertias, every moving joint revolute."""
    desc = random_tree(seed)
    for j in desc["joints"]:
        if j["type"] == "prismatic":
            j["type"] = "revolute"
    return D.from_urdf(tree_urdf(desc), dtype=dtype)


MODELS = {"iiwa7-damped": _iiwa_damped, "revolute-tree": _revolute_tree}


def _count_adjoint(monkeypatch) -> list[int]:
    """Count the calls of the hand-written adjoint (one per chunk and backward)."""
    calls = [0]
    inner = _rnea.rnea_adjoint

    def counted(*args, **kwargs):
        calls[0] += 1
        return inner(*args, **kwargs)

    monkeypatch.setattr(_rnea, "rnea_adjoint", counted)
    return calls


def _layout(monkeypatch, layout: str, chunk: int, dtype: torch.dtype = torch.float64) -> None:
    """Chunks of ``chunk`` samples; "gathered": short-operand correlations and wrenches batched
    over the bodies; "loop": the long-operand loops and per-body wrenches."""
    # ADJOINT_CHUNK counts float64 samples (float32: twice as many)
    monkeypatch.setattr(_rnea, "ADJOINT_CHUNK", chunk * torch.finfo(dtype).bits // 64)
    if layout == "gathered":
        monkeypatch.setattr(_adjoint, "SMALL", 10**9)
        monkeypatch.setattr(_rnea, "BATCH_BODIES", 10**9)
    else:
        monkeypatch.setattr(_adjoint, "SMALL", 0)
        monkeypatch.setattr(_rnea, "BATCH_BODIES", 0)


def _grad(model, qc: torch.Tensor, w: torch.Tensor, adjoint: bool, gravity: bool = True):
    old = _rnea.USE_ADJOINT
    _rnea.USE_ADJOINT = adjoint
    try:
        x = qc.clone().requires_grad_(True)
        (g,) = torch.autograd.grad((model.inverse_dynamics_coeffs(x, gravity=gravity) * w).sum(), x)
    finally:
        _rnea.USE_ADJOINT = old
    return g


@pytest.mark.parametrize("layout", ["gathered", "loop"])
@pytest.mark.parametrize("which", list(MODELS))
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("order", [2, 3, 4, 5, 6])
def test_adjoint_matches_autograd_and_central_differences(monkeypatch, order, dtype, which, layout):
    model = MODELS[which](dtype)
    n = model.dof
    gen = torch.Generator().manual_seed(100 + order)
    qc = (0.7 * torch.randn(order + 1, 11, n, generator=gen, dtype=torch.float64)).to(dtype)
    w = torch.randn(order - 1, 11, n, generator=gen, dtype=torch.float64).to(dtype)
    calls = _count_adjoint(monkeypatch)
    _layout(monkeypatch, layout, 4, dtype)  # 11 samples: chunks of 4, 4, 3
    g_ref = _grad(model, qc, w, adjoint=False)
    assert calls[0] == 0
    g_adj = _grad(model, qc, w, adjoint=True)
    # order 2 has no series: the plain kernel (``_plain.py``) and its autograd, no adjoint
    assert calls[0] == (0 if order == 2 else 3)
    tol = 1e-12 if dtype == torch.float64 else 2e-5
    scale = g_ref.abs().max().item()
    np.testing.assert_allclose(g_adj.numpy(), g_ref.numpy(), rtol=tol, atol=tol * scale)
    if dtype == torch.float64:
        q64, w64 = qc.double(), w.double()
        h = 1e-6
        for _ in range(2):
            d = torch.randn(qc.shape, generator=gen, dtype=torch.float64)
            with torch.no_grad():
                lp = (model.inverse_dynamics_coeffs(q64 + h * d) * w64).sum()
                lm = (model.inverse_dynamics_coeffs(q64 - h * d) * w64).sum()
            fd = ((lp - lm) / (2 * h)).item()
            np.testing.assert_allclose((g_adj * d).sum().item(), fd, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("layout", ["gathered", "loop"])
def test_adjoint_without_gravity(monkeypatch, layout):
    model = _revolute_tree(torch.float64, seed=5)
    gen = torch.Generator().manual_seed(7)
    qc = 0.7 * torch.randn(5, 6, model.dof, generator=gen, dtype=torch.float64)
    w = torch.randn(3, 6, model.dof, generator=gen, dtype=torch.float64)
    calls = _count_adjoint(monkeypatch)
    _layout(monkeypatch, layout, 4)
    g_ref = _grad(model, qc, w, adjoint=False, gravity=False)
    g_adj = _grad(model, qc, w, adjoint=True, gravity=False)
    assert calls[0] == 2
    # gravity changes the gradient: the flag really reaches the adjoint
    g_grav = _grad(model, qc, w, adjoint=True)
    assert (g_grav - g_ref).abs().max().item() > 1e-3
    np.testing.assert_allclose(g_adj.numpy(), g_ref.numpy(), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("layout", ["gathered", "loop"])
@pytest.mark.parametrize("order", [3, 5])
def test_adjoint_gradcheck(monkeypatch, order, layout):
    model = _iiwa_damped(torch.float64)
    gen = torch.Generator().manual_seed(20 + order)
    qc = (0.7 * torch.randn(order + 1, 5, 7, generator=gen, dtype=torch.float64)).requires_grad_()
    calls = _count_adjoint(monkeypatch)
    _layout(monkeypatch, layout, 3)  # 5 samples: chunks of 3, 2
    assert torch.autograd.gradcheck(model.inverse_dynamics_coeffs, (qc,))
    assert calls[0] > 0


@pytest.mark.parametrize("order", [3, 4])
def test_adjoint_second_order_is_exact(monkeypatch, order):
    """Double backward through the adjoint node: its backward under ``create_graph`` records the
    plain ops, so Hessian-vector products equal those of the recorded path (nested autograd)
    and pass gradgradcheck (central differences of the gradient)."""
    model = _revolute_tree(torch.float64, seed=4)
    n = model.dof
    gen = torch.Generator().manual_seed(50 + order)
    qc = 0.7 * torch.randn(order + 1, 5, n, generator=gen, dtype=torch.float64)
    w = torch.randn(order - 1, 5, n, generator=gen, dtype=torch.float64)
    v = torch.randn(qc.shape, generator=gen, dtype=torch.float64)
    calls = _count_adjoint(monkeypatch)
    _layout(monkeypatch, "gathered", 3)

    def hvp(adjoint: bool) -> torch.Tensor:
        monkeypatch.setattr(_rnea, "USE_ADJOINT", adjoint)
        x = qc.clone().requires_grad_(True)
        (g,) = torch.autograd.grad(
            (model.inverse_dynamics_coeffs(x) * w).sum(), x, create_graph=True
        )
        (h,) = torch.autograd.grad((g * v).sum(), x)
        return h

    h_ref = hvp(False)
    n_ref = calls[0]
    h_adj = hvp(True)
    assert n_ref == 0 and calls[0] == 0  # create_graph: the recorded ops, not the adjoint
    np.testing.assert_allclose(h_adj.numpy(), h_ref.numpy(), rtol=1e-12, atol=1e-12)
    monkeypatch.setattr(_rnea, "USE_ADJOINT", True)
    x = qc[:, :2].clone().requires_grad_(True)
    assert torch.autograd.gradgradcheck(model.inverse_dynamics_coeffs, (x,))


def test_adjoint_falls_back_for_prismatic_joints(monkeypatch):
    """A prismatic joint: the autograd path (correct by the tests in test_dynamics.py)."""
    model = D.from_urdf(tree_urdf(random_tree(2)))
    gen = torch.Generator().manual_seed(9)
    qc = 0.7 * torch.randn(5, 4, model.dof, generator=gen, dtype=torch.float64)
    w = torch.randn(3, 4, model.dof, generator=gen, dtype=torch.float64)
    calls = _count_adjoint(monkeypatch)
    g = _grad(model, qc, w, adjoint=True)
    assert calls[0] == 0
    h = 1e-6
    d = torch.randn(qc.shape, generator=gen, dtype=torch.float64)
    with torch.no_grad():
        fd = model.inverse_dynamics_coeffs(qc + h * d) - model.inverse_dynamics_coeffs(qc - h * d)
    np.testing.assert_allclose((g * d).sum().item(), ((fd * w).sum() / (2 * h)).item(), rtol=1e-7)


def test_adjoint_falls_back_for_constants_with_gradients(monkeypatch):
    """Model constants that need a gradient (here the armature): the recorded path, so that
    their gradient is not dropped by a node that only differentiates the joint series."""
    model = _iiwa_damped(torch.float64)
    cst = model._consts(torch.device("cpu"))
    arm = cst.armature.clone().requires_grad_(True)
    cst = dataclasses.replace(cst, armature=arm)
    gen = torch.Generator().manual_seed(11)
    qc = 0.7 * torch.randn(4, 3, 7, generator=gen, dtype=torch.float64, requires_grad=True)
    calls = _count_adjoint(monkeypatch)
    tau = _rnea.rnea_coeffs(qc, cst)
    ga, gq = torch.autograd.grad(tau.sum(), (arm, qc))
    assert calls[0] == 0
    # tau_j gains armature_j * D(qd_j): d(sum tau)/d(armature_j) = sum of 2 q_2 and 6 q_3
    ref = (2 * qc[2] + 6 * qc[3]).detach().sum(0)
    np.testing.assert_allclose(ga.numpy(), ref.numpy(), rtol=1e-12)
    assert _rnea._adjoint_applies(qc, model._consts(torch.device("cpu")))


def test_adjoint_under_batched_gradients(monkeypatch):
    """vmap over the backward (``jacobian(vectorize=True)``: batched gradients): the node
    differentiates the recorded ops there; both Jacobians equal the recorded path's."""
    model = _iiwa_damped(torch.float64)
    gen = torch.Generator().manual_seed(13)
    qc = 0.7 * torch.randn(4, 3, 7, generator=gen, dtype=torch.float64)
    calls = _count_adjoint(monkeypatch)

    def jac(adjoint: bool, vectorize: bool) -> torch.Tensor:
        monkeypatch.setattr(_rnea, "USE_ADJOINT", adjoint)
        return torch.autograd.functional.jacobian(
            model.inverse_dynamics_coeffs, qc, vectorize=vectorize
        )

    j_ref = jac(False, False)
    assert calls[0] == 0
    j_loop = jac(True, False)  # one backward (through the adjoint) per output element
    assert calls[0] == j_ref[..., 0, 0, 0].numel()
    j_vec = jac(True, True)
    assert calls[0] == j_ref[..., 0, 0, 0].numel()
    np.testing.assert_allclose(j_loop.numpy(), j_ref.numpy(), rtol=1e-12, atol=1e-11)
    np.testing.assert_allclose(j_vec.numpy(), j_ref.numpy(), rtol=1e-12, atol=1e-11)
