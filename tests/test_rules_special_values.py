"""Elementwise rules at special primals: the cases the special-value sweep of the rules found.

Each case is checked against something independent: nested ``torch.func.jvp`` or first-order
autograd through torch's own op where torch is right there, high-precision mpmath values
(hard-coded, with the expression that produced them) or a closed form where torch's nested
jvp overflows or cancels. The conventions, per op:

* ``logaddexp``/``logaddexp2`` with one infinite primal: the first derivative is torch's
  (the finite side's weight is 0, the infinite side's 1); the higher ones are the infinite
  side's own (the limit; torch's nested jvp gives NaN there, an ``exp(-inf) * inf``); equal
  infinite primals give NaN from order 1, as torch's ``1 / (1 + exp(nan))``.
* ``hypot``: exact where the series exists, also where ``a_0^2`` overflows or underflows;
  NaN from order 1 at ``(0, 0)`` and at an infinite primal, as torch's ``a / hypot(a, b)``.
* ``x ** r`` (non-integer ``r``) with ``x_0 ** r`` outside the normal range although ``x_0``
  is normal: the series, not ``0`` or ``inf`` times the ratios.
* ``x ** -n``: as torch's ``-n x ** (-n-1)`` at ``x_0 = +-inf`` (0) and ``0`` (signed inf).
* ``xlogy(x, y)`` with a plain ``x`` and ``y_0 < 0``: torch's derivative ``x y' / y``.
"""

from __future__ import annotations

import math

import pytest
import torch

from torch_hyper import HyperTensor
from torch_hyper.baselines import nested_jvp_derivatives

INF, NAN = math.inf, math.nan
F64, F32 = torch.float64, torch.float32


def _h(coeffs: list[float], dtype: torch.dtype = F64) -> HyperTensor:
    return HyperTensor.from_coeffs(torch.tensor(coeffs, dtype=dtype))


def _derivs(h: HyperTensor) -> list[float]:
    return [float(v) for v in h.derivatives()]


def _same(got: list[float], want: list[float], rtol: float) -> None:
    assert len(got) == len(want)
    for j, (g, w) in enumerate(zip(got, want)):
        if math.isnan(w) or math.isinf(w):
            assert (math.isnan(g) and math.isnan(w)) or g == w, (j, got, want)
        else:
            assert g == pytest.approx(w, rel=rtol, abs=0.0), (j, got, want)


def _jvp(f, x0: float, order: int, dtype: torch.dtype = F64) -> list[float]:
    """Derivatives 0..order of ``f`` along the input ``x0 + e`` (order ``order``) by nested jvp.

    The dense Horner curve ``x0 + t (1 + t (0 + ...))`` of ``tests/_sweep.py``: its exact zero
    coefficients are real zero tangents (``1 / (0 + e)``: NaN from ``inf * 0`` on, both here
    and in the library's quotient recurrence).
    """
    zero = torch.tensor(0.0, dtype=dtype)

    def curve(t: torch.Tensor) -> torch.Tensor:
        acc = zero * t
        for _ in range(order - 1):
            acc = (acc + 0.0) * t
        return f(x0 + t * (1.0 + acc))

    return [float(v) for v in nested_jvp_derivatives(curve, zero, order)]


# ------------------------------------------------------------------ logaddexp, logaddexp2
LSE = {"logaddexp": torch.logaddexp, "logaddexp2": torch.logaddexp2}


# one side infinite: the other side's weight is 0; the derivatives of a = a0 + e + e^2/2 are
# 1, 1, 0, 0 and those of b = b0 - 3e + e^3 are -3, 0, 6, 0 (order 4)
ONE_INFINITE = [
    (INF, 1.0, [INF, 1.0, 1.0, 0.0, 0.0]),
    (1.0, INF, [INF, -3.0, 0.0, 6.0, 0.0]),
    (INF, -INF, [INF, 1.0, 1.0, 0.0, 0.0]),
]
# (logaddexp2 only: logaddexp gave these before) equal infinities: torch's weight
# 1 / (1 + exp(b - a)) is exp(nan); -inf on one side
OTHERS = [
    (-INF, 1.0, [1.0, -3.0, 0.0, 6.0, 0.0]),
    (INF, INF, [INF, NAN, NAN, NAN, NAN]),
    (-INF, -INF, [-INF, NAN, NAN, NAN, NAN]),
]


@pytest.mark.parametrize(
    "name, a0, b0, want",
    [("logaddexp", *c) for c in ONE_INFINITE] + [("logaddexp2", *c) for c in ONE_INFINITE + OTHERS],
)
def test_logaddexp_infinite_primals(name: str, a0: float, b0: float, want: list[float]) -> None:
    f = LSE[name]
    if math.isfinite(want[0]):  # the primal of a finite result is torch's
        want = [float(f(torch.tensor(a0, dtype=F64), torch.tensor(b0, dtype=F64)))] + want[1:]
    got = _derivs(f(_h([a0, 1.0, 0.5, 0.0, 0.0]), _h([b0, -3.0, 0.0, 1.0, 0.0])))
    _same(got, want, 1e-15)
    # the first derivative is torch's own (autograd along the tangents (1, -3))
    a = torch.tensor(a0, dtype=F64, requires_grad=True)
    b = torch.tensor(b0, dtype=F64, requires_grad=True)
    ga, gb = torch.autograd.grad(f(a, b), (a, b))
    _same(got[1:2], [float(ga) * 1.0 + float(gb) * -3.0], 1e-15)


@pytest.mark.parametrize("dtype", [F64, F32])
def test_logaddexp2_finite_follows_nested_jvp(dtype: torch.dtype) -> None:
    f = torch.logaddexp2
    a0 = torch.tensor([0.3, 30.0, -1e3, 1e-300 if dtype == F64 else 1e-40, 5.0], dtype=dtype)
    b0 = torch.tensor([-1.2, -40.0, -1e3, 0.0, 5.0], dtype=dtype)
    ca = torch.stack([a0, a0 * 0 + 1.0, a0 * 0 + 0.5, a0 * 0 + 0.2, a0 * 0 - 0.1])
    cb = torch.stack([b0, b0 * 0 - 2.0, b0 * 0 + 0.3, b0 * 0, b0 * 0 + 0.7])
    got = f(HyperTensor.from_coeffs(ca), HyperTensor.from_coeffs(cb)).derivatives()

    def curve(c: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * c[4])))

    t = torch.zeros_like(a0)
    want = torch.stack(nested_jvp_derivatives(lambda s: f(curve(ca, s), curve(cb, s)), t, 4))
    tol = 1e-12 if dtype == F64 else 1e-5
    torch.testing.assert_close(got, want, rtol=tol, atol=tol)


# ------------------------------------------------------------------ hypot
@pytest.mark.parametrize(
    "a, b, dtype, want",
    [
        # a_0^2 underflows: mpmath (dps 800), the derivatives of
        # sqrt((1e-300 + t)^2 + (1e-300 + t + t^2/2)^2) at 0 by mpmath.taylor
        (
            [1e-300, 1.0, 0.0],
            [1e-300, 1.0, 0.5],
            F64,
            [1.4142135623730950e-300, math.sqrt(2), 0.7071067811865475],
        ),
        # the same in float32 at a subnormal primal (mpmath, dps 200, x0 = float32(1e-40))
        (
            [1e-40, 1.0, 0.0],
            [1e-40, 1.0, 0.5],
            F32,
            [1.4142059399196447e-40, math.sqrt(2), 0.7071067811865475],
        ),
        ([0.0, 1.0], [1e-40, 1.0], F32, [1e-40, 1.0]),  # (a0 a1 + b0 b1) / r0
        # an infinite primal: torch's a / hypot(a, b) is inf / inf
        ([0.0, 1.0, 0.0], [INF, 1.0, 0.5], F64, [INF, NAN, NAN]),
        ([INF, 1.0], [INF, 1.0], F64, [INF, NAN]),
    ],
)
def test_hypot_special_primals(a: list, b: list, dtype: torch.dtype, want: list) -> None:
    if math.isfinite(want[0]):  # torch's own primal (float32 rounds 1e-40)
        want = [
            float(torch.hypot(torch.tensor(a[0], dtype=dtype), torch.tensor(b[0], dtype=dtype)))
        ] + want[1:]
    got = _derivs(torch.hypot(_h(a, dtype), _h(b, dtype)))
    _same(got, want, 1e-14 if dtype == F64 else 2e-6)


# ------------------------------------------------------------------ real powers
@pytest.mark.parametrize(
    "x0, r, dtype, want",
    [
        # r (r-1) ... x0 ** (r-j): mpmath 1.5 * mpf('1e-300') ** 0.5
        (1e-300, 1.5, F64, [0.0, 1.5e-150]),
        # mpmath 2.5 * 1.5 * mpf('1e-300') ** 0.5 (coefficient 1 is 2.5 * 1e-450, 0 in float64)
        (1e-300, 2.5, F64, [0.0, 0.0, 3.75e-150]),
        # mpmath 1.5 * mpf('1e300') ** 0.5 (the primal overflows)
        (1e300, 1.5, F64, [INF, 1.5e150]),
        # mpmath 1.5 * mpf(float(numpy.float32(1e-30))) ** 0.5
        (1e-30, 1.5, F32, [1e-45, 1.5000000023783076e-15]),
    ],
)
@pytest.mark.parametrize("exponent", ["float", "tensor"])
def test_power_outside_the_normal_range(
    x0: float, r: float, dtype: torch.dtype, want: list, exponent: str
) -> None:
    e = r if exponent == "float" else torch.full((1,), r, dtype=dtype)
    want = [float(torch.tensor(x0, dtype=dtype) ** r)] + want[1:]  # torch's primal
    got = _derivs(_h([x0, 1.0] + [0.0] * (len(want) - 2), dtype) ** e)
    _same(got, want, 1e-14 if dtype == F64 else 2e-6)


def test_power_of_a_huge_constant_is_constant() -> None:
    # (1e300 + 0 e) ** 1.5: the derivatives of a constant are 0 (nested jvp too), not 0 * inf
    got = _derivs(_h([1e300, 0.0, 0.0]) ** 1.5)
    assert got[0] == INF and got[1:] == [0.0, 0.0]


@pytest.mark.parametrize("x0", [INF, -INF, 0.0, 3e38])
@pytest.mark.parametrize("n", [-2, -3])
def test_negative_integer_power_follows_nested_jvp(x0: float, n: int) -> None:
    dtype = F32 if x0 == 3e38 else F64  # 3e38 ** 2 overflows float32
    got = _derivs(_h([x0, 1.0, 0.0, 0.0, 0.0], dtype) ** n)
    want = _jvp(lambda x: x**n, x0, 4, dtype)
    _same(got, want, 1e-6 if dtype == F32 else 1e-14)


# ------------------------------------------------------------------ xlogy
@pytest.mark.parametrize("y0", [-1.0, -2.5])
def test_xlogy_plain_x_outside_the_domain(y0: float) -> None:
    # torch's derivative of xlogy(2, y) is 2 / y wherever y != 0 (the value is NaN for y < 0)
    x = torch.tensor(2.0, dtype=F64)
    got = _derivs(torch.xlogy(x, _h([y0, 1.0, 0.0, 0.0, 0.0])))
    want = _jvp(lambda y: torch.xlogy(x, y), y0, 4)
    assert math.isnan(got[0]) and all(math.isfinite(v) for v in want[1:])
    _same(got[1:], want[1:], 1e-14)
