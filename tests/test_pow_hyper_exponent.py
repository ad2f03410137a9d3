"""Powers with a hyper base and a hyper exponent at extreme primals, against mpmath.

The expected values are the exact Taylor coefficients of ``a(t) ** b(t)``, computed by mpmath
at 1000 digits as ``exp(b log a)`` on truncated series (at that precision the cancellation of
``log a``'s huge coefficients, ``(1/a_0)^j``, is harmless).
"""

from __future__ import annotations

import math

import mpmath
import pytest
import torch

from torch_hyper import HyperTensor

F64, F32 = torch.float64, torch.float32


def _mp_series_pow(a: list[float], b: list[float]) -> list[mpmath.mpf]:
    """Exact coefficients of ``a(t) ** b(t)`` (``a_0 > 0``) by mpmath, ``exp(b log a)``."""
    with mpmath.workdps(1000):
        a_ = [mpmath.mpf(v) for v in a]
        b_ = [mpmath.mpf(v) for v in b]
        n = len(a_)
        u = [v / a_[0] for v in a_]
        lg = [mpmath.log(a_[0])]
        for j in range(1, n):
            lg.append(u[j] - mpmath.fsum(mpmath.mpf(p) / j * lg[p] * u[j - p] for p in range(1, j)))
        g = [mpmath.fsum(b_[p] * lg[j - p] for p in range(j + 1)) for j in range(n)]
        y = [mpmath.exp(g[0])]
        for j in range(1, n):
            y.append(mpmath.fsum(p * g[p] * y[j - p] for p in range(1, j + 1)) / j)
        return [+v for v in y]


def _h(coeffs: list[float], dtype: torch.dtype) -> HyperTensor:
    return HyperTensor.from_coeffs(torch.tensor(coeffs, dtype=dtype))


def _seed(x0: float, order: int, slope: float = 1.0) -> list[float]:
    return [x0, slope] + [0.0] * (order - 1)


def _check(got: torch.Tensor, want: list, dtype: torch.dtype) -> None:
    fi = torch.finfo(dtype)
    rtol = 1e-9 if dtype == F64 else 1e-4
    for j, (g, w) in enumerate(zip(got.tolist(), want)):
        if abs(w) > fi.max:  # not representable: the right infinity
            assert g == math.copysign(math.inf, w), (j, g, w)
            continue
        assert math.isfinite(g), (j, g, float(w))
        assert abs(g - w) <= rtol * abs(w) + fi.tiny, (j, g, float(w))


@pytest.mark.parametrize(
    "a0, b0, order, dtype",
    [
        # the known defect: exp(b log a) was -inf at e^2 (log a has -5e599 there)
        (1e-300, 1.0, 2, F64),
        (1e-300, 0.5, 2, F64),
        (1e-250, 1.2, 2, F64),
        (1e-200, 1.0, 2, F64),
        (1e-20, 1.0, 2, F32),  # float32: (1/a_0)^2 overflows from 1e-19 on
        (1e-30, 1.0, 2, F32),
        # cancellation, not overflow: exact zeros of a ** b_0 past an integer b_0
        (1e-150, 1.0, 3, F64),
        (1e-100, 3.0, 3, F64),
        (1e-100, 2.0, 4, F64),
        (1e-15, 1.0, 3, F32),
    ],
)
def test_tiny_base_hyper_exponent(a0: float, b0: float, order: int, dtype: torch.dtype) -> None:
    a0 = float(torch.tensor(a0, dtype=dtype))  # the input as the dtype holds it
    want = _mp_series_pow(_seed(a0, order), _seed(b0, order))
    got = torch.pow(_h(_seed(a0, order), dtype), _h(_seed(b0, order), dtype)).coeffs
    assert float(got[0]) == float(torch.pow(torch.tensor(a0, dtype=dtype), b0))  # torch's
    _check(got, want, dtype)


@pytest.mark.parametrize("b0", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("a0", [1e100, 1e50, 2.0])
def test_integer_exponent_with_constant_hyper_exponent_is_exact(a0: float, b0: float) -> None:
    # (a0 + e) ** (b0 + 0 e): a polynomial; its coefficients past b0 are exact zeros
    order = 4
    want = _mp_series_pow(_seed(a0, order), _seed(b0, order, 0.0))
    got = torch.pow(_h(_seed(a0, order), F64), _h(_seed(b0, order, 0.0), F64)).coeffs
    _check(got, want, F64)
    assert got[int(b0) + 1 :].eq(0).all()


@pytest.mark.parametrize("order", [1, 2, 3, 4])
@pytest.mark.parametrize("dtype", [F64, F32])
def test_moderate_values_match_mpmath(order: int, dtype: torch.dtype) -> None:
    # general series in both operands, broadcasting (2,1) against (3,)
    ca = torch.tensor([[0.7, 3.5], [0.3, -1.2], [0.5, 0.25], [-0.2, 0.1], [0.05, 0.3]])
    cb = torch.tensor([[1.5, -0.5, 2.0], [0.4, 1.0, -0.7], [0.2, 0.1, 0.3], [0.1, 0.0, -0.2]] * 2)
    ca, cb = ca[: order + 1].to(dtype)[:, :, None], cb[: order + 1].to(dtype)[:, None, :]
    got = torch.pow(HyperTensor.from_coeffs(ca), HyperTensor.from_coeffs(cb)).coeffs
    assert got.shape == (order + 1, 2, 3)
    for i in range(2):
        for k in range(3):
            want = _mp_series_pow(ca[:, i, 0].tolist(), cb[:, 0, k].tolist())
            _check(got[:, i, k], want, dtype)


def test_backward_matches_nested_autograd() -> None:
    # reverse over Taylor: the gradient of coefficient K, against exp(b log a) by autograd
    ca = torch.tensor([[1.3, 0.4], [0.5, -0.3], [0.1, 0.2], [-0.2, 0.0]], dtype=F64)
    cb = torch.tensor([[0.7, -1.1], [0.2, 0.3], [-0.4, 0.1], [0.3, 0.2]], dtype=F64)
    ca.requires_grad_(True)
    cb.requires_grad_(True)
    out = torch.pow(HyperTensor.from_coeffs(ca), HyperTensor.from_coeffs(cb)).coeffs[3].sum()
    ga, gb = torch.autograd.grad(out, (ca, cb))

    def ref(ca: torch.Tensor, cb: torch.Tensor) -> torch.Tensor:
        # coefficient 3 of exp(b log a) at t = 0 by nested autograd on the polynomials
        t = torch.zeros((), dtype=F64, requires_grad=True)
        a = ca[0] + t * (ca[1] + t * (ca[2] + t * ca[3]))
        b = cb[0] + t * (cb[1] + t * (cb[2] + t * cb[3]))
        d = torch.exp(b * torch.log(a)).sum()
        for _ in range(3):
            (d,) = torch.autograd.grad(d, t, create_graph=True)
        return d / 6

    wa, wb = torch.autograd.grad(ref(ca, cb), (ca, cb))
    torch.testing.assert_close(ga, wa, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(gb, wb, rtol=1e-10, atol=1e-12)
