"""The end pose formed inside the fast backward's Function (home pose included), every route.

``ScrewChain.hyper_state_coeffs`` builds ``[top; 0 0 0 1] @ home`` inside the
``autograd.Function`` of the fast backward; references: the ordinary POE route on HyperTensors
(``method="poe"``, plain autograd), central differences in float64, double nested autograd,
``torch.func`` and ``torch.compile``.
"""

from __future__ import annotations

import pytest
import torch

import torch_hyper as th
from torch_hyper import ScrewChain

F64 = torch.float64


def _chain(home: bool) -> ScrewChain:
    g = torch.Generator().manual_seed(3)
    axes = torch.randn(4, 3, generator=g, dtype=F64)
    points = torch.randn(4, 3, generator=g, dtype=F64)
    h = None
    if home:
        rot = torch.linalg.matrix_exp(
            torch.tensor([[0.0, -0.3, 0.2], [0.3, 0.0, -0.5], [-0.2, 0.5, 0.0]], dtype=F64)
        )
        h = torch.eye(4, dtype=F64)
        h[:3, :3] = rot
        h[:3, 3] = torch.tensor([0.1, -0.2, 0.35], dtype=F64)
    return ScrewChain(axes, points, ["revolute", "prismatic", "revolute", "revolute"], home=h)


def _loss(chain, qc, wh, wp, method):
    s = chain.hyper_state(th.HyperTensor.from_coeffs(qc), method=method)
    return (s.coeffs * wh).sum() + (s.pose * wp).sum()


def _data(order, batch, seed):
    gen = torch.Generator().manual_seed(seed)
    qc = 0.6 * torch.randn(order + 1, batch, 4, generator=gen, dtype=F64)
    wh = torch.randn(order + 1, batch, 3, 4, generator=gen, dtype=F64)
    wp = torch.randn(batch, 4, 4, generator=gen, dtype=F64)
    return qc, wh, wp


@pytest.mark.parametrize("home", [False, True])
@pytest.mark.parametrize("batch", [1, 7])
def test_gradient_matches_poe_route_and_pose_values(home, batch):
    chain = _chain(home)
    qc, wh, wp = _data(3, batch, seed=batch)
    grads = {}
    for method in ("theorem2", "poe"):
        x = qc.clone().requires_grad_(True)
        (grads[method],) = torch.autograd.grad(_loss(chain, x, wh, wp, method), x)
    torch.testing.assert_close(grads["theorem2"], grads["poe"], rtol=1e-10, atol=1e-10)
    s = chain.hyper_state(th.HyperTensor.from_coeffs(qc))
    ref = chain.forward_kinematics(qc[0])
    torch.testing.assert_close(s.pose, ref, rtol=1e-12, atol=1e-12)
    assert torch.equal(
        s.pose[..., 3, :], torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=F64).expand(batch, 4)
    )


def test_gradient_with_home_matches_central_differences():
    chain = _chain(True)
    qc, wh, wp = _data(2, 2, seed=9)
    x = qc.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(_loss(chain, x, wh, wp, "theorem2"), x)
    fd = torch.zeros_like(qc)
    eps = 1e-6
    for i in range(qc.numel()):
        e = torch.zeros_like(qc)
        e.view(-1)[i] = eps
        fd.view(-1)[i] = (
            _loss(chain, qc + e, wh, wp, "theorem2") - _loss(chain, qc - e, wh, wp, "theorem2")
        ) / (2 * eps)
    torch.testing.assert_close(g, fd, rtol=1e-7, atol=1e-7)


def test_hessian_vector_product_with_home_matches_double_nested_autograd():
    chain = _chain(True)
    qc, wh, wp = _data(3, 3, seed=4)
    v = torch.randn(qc.shape, dtype=F64, generator=torch.Generator().manual_seed(8))

    def hvp(method):
        x = qc.clone().requires_grad_(True)
        s = chain.hyper_state(th.HyperTensor.from_coeffs(x), method=method)
        loss = (s.coeffs * wh).pow(2).sum() + (s.pose * wp).pow(2).sum()
        (g,) = torch.autograd.grad(loss, x, create_graph=True)
        (hv,) = torch.autograd.grad((g * v).sum(), x)
        return hv

    ref = hvp("poe")
    assert ref.abs().max() > 1e-3
    torch.testing.assert_close(hvp("theorem2"), ref, rtol=1e-10, atol=1e-10)


def test_torch_func_and_compile_with_home():
    chain = _chain(True)
    qc, wh, wp = _data(2, 4, seed=5)

    def loss(x):
        return _loss(chain, x, wh, wp, "theorem2")

    x = qc.clone().requires_grad_(True)
    (ref,) = torch.autograd.grad(loss(x), x)
    torch.testing.assert_close(torch.func.grad(loss)(qc), ref, rtol=1e-12, atol=1e-12)
    x2 = qc.clone().requires_grad_(True)
    compiled = torch.compile(loss, backend="aot_eager")
    compiled(x2).backward()
    torch.testing.assert_close(x2.grad, ref, rtol=1e-12, atol=1e-12)


def test_gradcheck_with_home():
    chain = _chain(True)
    qc = 0.5 * torch.randn(3, 2, 4, dtype=F64, generator=torch.Generator().manual_seed(1))
    qc.requires_grad_(True)

    def f(x):
        s = chain.hyper_state_coeffs(x)
        return s.coeffs, s.pose

    assert torch.autograd.gradcheck(f, (qc,))
