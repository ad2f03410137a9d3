"""The fast paths of an MLP at hyper time: ``F.linear`` with plain parameters, SiLU, tanh.

Independent references: nested ``torch.func.jvp`` through the plain MLP (every derivative),
autograd through that nesting (the gradient of the snap loss to the parameters), torch's own
layers (coefficient 0, bit for bit) and torch's errors.
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

import torch_hyper as th
from torch_hyper.baselines import nested_jvp_derivatives

TOL = {torch.float64: 1e-10, torch.float32: 2e-4}


def _mlp(dtype: torch.dtype) -> nn.Sequential:
    torch.manual_seed(0)
    return nn.Sequential(
        nn.Linear(1, 16), nn.SiLU(), nn.Linear(16, 16), nn.Tanh(), nn.Linear(16, 3)
    ).to(dtype)


def _close(got: torch.Tensor, want: torch.Tensor, dtype: torch.dtype) -> None:
    scale = want.abs().max().clamp_min(1.0)
    assert ((got - want).abs().max() / scale).item() < TOL[dtype]


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("b", [1, 7, 300])
def test_mlp_snap_loss_and_gradients(dtype: torch.dtype, order: int, b: int) -> None:
    mlp = _mlp(dtype)
    params = list(mlp.parameters())
    t = torch.linspace(-1.5, 2.0, b, dtype=dtype)
    y = mlp(th.variable(t, order).unsqueeze(-1))
    # coefficient 0 is torch's own forward, bit for bit
    assert torch.equal(y.primal, mlp(t.unsqueeze(-1)))
    want = nested_jvp_derivatives(lambda s: mlp(s.unsqueeze(-1)), t, order)
    for j in range(order + 1):
        _close(y.derivative(j), want[j], dtype)
    loss = y.derivative(order).pow(2).sum(-1).mean()
    ref = want[order].pow(2).sum(-1).mean()
    _close(loss, ref, dtype)
    got = torch.autograd.grad(loss, params, allow_unused=True, materialize_grads=True)
    exp = torch.autograd.grad(ref, params, allow_unused=True, materialize_grads=True)
    for g, e in zip(got, exp):
        _close(g, e, dtype)


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5, 6])
@pytest.mark.parametrize("fn", [F.silu, torch.tanh, torch.sigmoid])
def test_activation_series_and_grad(order: int, fn) -> None:
    x0 = torch.tensor([-40.0, -3.0, -0.5, 0.0, 0.7, 2.5, 30.0], dtype=torch.float64)
    c = torch.randn(order + 1, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    c[0] = x0
    c.requires_grad_(True)
    y = fn(th.HyperTensor(c))
    assert torch.equal(y.primal, fn(x0))

    def path(s: torch.Tensor) -> torch.Tensor:  # x(s) = sum_j c_j s^j
        return fn(sum(c[j] * s**j for j in range(order + 1)))

    want = nested_jvp_derivatives(path, torch.zeros((), dtype=torch.float64), order)
    for j in range(order + 1):
        _close(y.derivative(j), want[j], torch.float64)
    w = torch.linspace(0.5, 1.5, 7, dtype=torch.float64)
    # the gradient, and double backward through the series (a plain autograd graph)
    (gg,) = torch.autograd.grad((y.derivative(order) * w).sum(), c, create_graph=True)
    (ge,) = torch.autograd.grad((want[order] * w).sum(), c, create_graph=True)
    _close(gg, ge, torch.float64)
    (h,) = torch.autograd.grad(gg.pow(2).sum(), c)
    (he,) = torch.autograd.grad(ge.pow(2).sum(), c)
    _close(h, he, torch.float64)


@pytest.mark.parametrize("fn", [F.silu, torch.tanh, torch.sigmoid])
def test_activation_gradcheck(fn) -> None:
    c = torch.randn(5, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    c.requires_grad_(True)

    def f(c: torch.Tensor) -> torch.Tensor:
        return fn(th.HyperTensor(c)).coeffs

    assert torch.autograd.gradcheck(f, (c,))
    assert torch.autograd.gradgradcheck(f, (c,))


@pytest.mark.parametrize(
    ("x_shape", "w_shape", "b_shape"),
    [((5, 4), (3, 4), (3,)), ((4,), (3, 4), (3,)), ((5, 4), (4,), None), ((2, 5, 4), (3, 4), None)],
)
def test_linear_plain_parameters(x_shape, w_shape, b_shape) -> None:
    g = torch.Generator().manual_seed(3)
    c = torch.randn((4, *x_shape), dtype=torch.float64, generator=g, requires_grad=True)
    w = torch.randn(w_shape, dtype=torch.float64, generator=g, requires_grad=True)
    b = None if b_shape is None else torch.randn(b_shape, dtype=torch.float64, generator=g)
    y = F.linear(th.HyperTensor(c), w, b)
    assert torch.equal(y.primal, F.linear(c[0], w, b))
    want = F.linear(c, w)  # linear in the input: coefficient j is W c_j (+ b at j = 0)
    torch.testing.assert_close(y.coeffs[1:], want[1:], rtol=1e-13, atol=1e-13)
    (gw,) = torch.autograd.grad((y.coeffs[1:] ** 2).sum(), w)
    (ew,) = torch.autograd.grad((want[1:] ** 2).sum(), w)
    torch.testing.assert_close(gw, ew, rtol=1e-12, atol=1e-12)


def test_linear_errors_are_torchs() -> None:
    c = torch.randn(3, 5, 4, dtype=torch.float64)
    with pytest.raises(RuntimeError) as want:
        F.linear(c[0], torch.randn(3, 5, dtype=torch.float64))
    with pytest.raises(RuntimeError) as got:
        F.linear(th.HyperTensor(c), torch.randn(3, 5, dtype=torch.float64))
    assert str(got.value) == str(want.value)
    w, b = torch.randn(2, 4, dtype=torch.float64), torch.randn(7, 2, dtype=torch.float64)
    with pytest.raises(RuntimeError) as want:
        F.linear(c[0], w, b)  # torch does not broadcast the bias past the product
    with pytest.raises(RuntimeError) as got:
        F.linear(th.HyperTensor(c), w, b)
    assert str(got.value) == str(want.value)
    with pytest.raises(RuntimeError) as want:
        F.linear(c[0], torch.randn(3, 4, dtype=torch.float32))
    with pytest.raises(RuntimeError) as got:
        F.linear(th.HyperTensor(c), torch.randn(3, 4, dtype=torch.float32))
    assert str(got.value) == str(want.value)


def test_silu_inplace_refused() -> None:
    x = th.variable(torch.tensor([0.5], dtype=torch.float64), 3)
    with pytest.raises(NotImplementedError, match="silu"):
        F.silu(x, inplace=True)
