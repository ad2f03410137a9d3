"""The one-read paths of GELU (both approximations), Mish, softplus and the ELU family.

Independent references: nested ``torch.func.jvp`` through torch's own op on the polynomial
``x(t) = sum_j c_j t^j`` (every coefficient, ``f^(j)(0) / j!``), autograd through that nesting
(the gradient of a coefficient-4 loss to every input coefficient), torch's op on the primal
(coefficient 0, bit for bit) and torch's errors.
"""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

import torch_hyper as th
from torch_hyper.baselines import nested_jvp_derivatives

TOL = {torch.float64: 1e-10, torch.float32: 3e-4}

OPS = {
    "gelu": F.gelu,
    "gelu_tanh": lambda x: F.gelu(x, approximate="tanh"),
    "mish": F.mish,
    "softplus": F.softplus,
    "softplus_beta": lambda x: F.softplus(x, 2.0, 3.0),
    "elu": lambda x: F.elu(x, 0.7),
    "celu": lambda x: F.celu(x, 0.5),
    "selu": F.selu,
}


def _coeffs(order: int, dtype: torch.dtype) -> torch.Tensor:
    g = torch.Generator().manual_seed(order)
    c = torch.randn((order + 1, 7), generator=g, dtype=torch.float64) * 0.5
    # both pieces of the piecewise ones (and softplus's identity piece past its threshold)
    c[0] = torch.tensor([-2.5, -0.8, -0.1, 0.3, 1.2, 2.7, 12.0], dtype=torch.float64)
    return c.to(dtype)


def _reference(f, c: torch.Tensor) -> list[torch.Tensor]:
    """Coefficients ``f^(j)(0) / j!`` of ``f(x(t))`` by nested jvp (differentiable in ``c``)."""

    def path(t: torch.Tensor) -> torch.Tensor:
        return sum(c[j] * t**j for j in range(c.shape[0]))

    t0 = torch.zeros((), dtype=c.dtype)
    ds = nested_jvp_derivatives(lambda t: f(path(t)), t0, c.shape[0] - 1)
    return [d / math.factorial(j) for j, d in enumerate(ds)]


def _close(got: torch.Tensor, want: torch.Tensor, dtype: torch.dtype) -> None:
    scale = want.abs().max().clamp_min(1.0)
    assert ((got - want).abs().max() / scale).item() < TOL[dtype]


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("name", list(OPS))
def test_values_match_nested_jvp(name: str, order: int, dtype: torch.dtype) -> None:
    f = OPS[name]
    c = _coeffs(order, dtype)
    got = f(th.HyperTensor(c))._coeffs
    assert torch.equal(got[0], f(c[0]))  # torch's own value, bit for bit
    for j, want in enumerate(_reference(f, c)):
        _close(got[j], want, dtype)


@pytest.mark.parametrize("name", list(OPS))
def test_coefficient4_gradient_matches_autograd_through_nested_jvp(name: str) -> None:
    f, dtype = OPS[name], torch.float64
    c = _coeffs(4, dtype)
    x = c.clone().requires_grad_(True)
    (got,) = torch.autograd.grad((f(th.HyperTensor(x))._coeffs[4] ** 2).sum(), x)
    r = c.clone().requires_grad_(True)
    (want,) = torch.autograd.grad((_reference(f, r)[4] ** 2).sum(), r)
    _close(got, want, dtype)


def test_special_primals_keep_their_conventions() -> None:
    # at elu's kink and at softplus's threshold: the tangent line (each coefficient is the
    # first derivative times the input's); at an infinite or NaN primal coefficient 0 is torch's
    c = torch.tensor([[0.0, 20.0, math.inf, math.nan], [1.5] * 4, [0.5] * 4], dtype=torch.float64)
    e = F.elu(th.HyperTensor(c))._coeffs
    assert e[1:, 0].tolist() == [1.5, 0.5]
    s = F.softplus(th.HyperTensor(c))._coeffs
    w = torch.sigmoid(torch.tensor(20.0, dtype=torch.float64)).item()
    assert s[1:, 1].tolist() == [w * 1.5, w * 0.5] and s[1:, 2].tolist() == [1.5, 0.5]
    for f in (F.gelu, F.mish, F.softplus, F.elu, F.selu):
        assert torch.equal(f(th.HyperTensor(c))._coeffs[0, :3], f(c[0])[:3])
        assert torch.isnan(f(th.HyperTensor(c))._coeffs[0, 3])


@pytest.mark.parametrize(
    "call",
    [
        lambda x: F.gelu(x, approximate="cubic"),
        lambda x: F.celu(x, 0.0),
        lambda x: F.softplus(x, beta="2"),
    ],
)
def test_errors_are_torchs(call) -> None:
    c = _coeffs(2, torch.float64)
    with pytest.raises(Exception) as want:
        call(c[0])
    with pytest.raises(type(want.value)) as got:
        call(th.HyperTensor(c))
    assert str(got.value) == str(want.value)


def test_inplace_is_refused() -> None:
    x = th.HyperTensor(_coeffs(2, torch.float64))
    for f in (F.elu, F.celu, F.selu, F.mish):
        with pytest.raises(NotImplementedError, match="inplace"):
            f(x, inplace=True)
