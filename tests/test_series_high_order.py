"""High-order accuracy of the series kernels against 60-digit mpmath series arithmetic.

The rules sweep checks every rule at low orders; here orders 8..20 meet hard arguments: large
|x|, saturated functions (tanh(20), sigmoid(40)), domain edges (asin(1 - 2^-30)), tiny values,
bases near the ends of the exponent range, and input series with |x_j| ~ 1 and ~ 1e3.

The reference is computed from the float64 inputs, exactly converted, in mpmath, with formulas
other than the kernels' where possible (tanh = sinh / cosh from exp, x^r = exp(r log x),
sigmoid = 1 / (1 + e^-x), atan2 from its quotient). Every case is well conditioned in terms of
the exact inputs, so the test is the plain relative error of every coefficient in units of eps.
(Perturbing the inputs by an ulp moves some references far more, sin(1e4) by ~1e4 eps: the
kernels use the exact inputs better than that bound, and a bound that loose would miss a 10x
degradation.)
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable

import mpmath as mp
import pytest
import torch

from torch_hyper import HyperTensor

EPS = 2.0**-52
DPS = 60
FIX_TOL = 128  # eps, for the fixed defects (measured <= 44 eps; before: inf, NaN, 0, or 1e7 eps)
Series = list  # list of mp.mpf: coefficient j of e^j

# ------------------------------------------------------------------ mpmath series arithmetic


def _mul(a: Series, b: Series) -> Series:
    return [mp.fsum(a[p] * b[j - p] for p in range(j + 1)) for j in range(len(a))]


def _div(a: Series, b: Series) -> Series:
    out: Series = []
    for j in range(len(a)):
        out.append((a[j] - mp.fsum(out[p] * b[j - p] for p in range(j))) / b[0])
    return out


def _one(k: int) -> Series:
    return [mp.mpf(1)] + [mp.mpf(0)] * k


def _neg(a: Series) -> Series:
    return [-v for v in a]


def _exp(x: Series) -> Series:
    out = [mp.exp(x[0])]
    for j in range(1, len(x)):
        out.append(mp.fsum(p * x[p] * out[j - p] for p in range(1, j + 1)) / j)
    return out


def _deriv(x: Series) -> Series:
    return [(m + 1) * x[m + 1] for m in range(len(x) - 1)]


def _integ(f0: mp.mpf, g: Series) -> Series:
    return [f0] + [g[j - 1] / j for j in range(1, len(g) + 1)]


def _log(x: Series) -> Series:
    return _integ(mp.log(x[0]), _div(_deriv(x), x[:-1]))


def _pow(x: Series, r: mp.mpf) -> Series:
    y = _exp([r * v for v in _log(x)])
    return [x[0] ** r] + y[1:]


def _sinh_cosh(x: Series) -> tuple[Series, Series]:
    e, em = _exp(x), _exp(_neg(x))
    return [(a - b) / 2 for a, b in zip(e, em)], [(a + b) / 2 for a, b in zip(e, em)]


def _sin(x: Series) -> Series:
    # Im exp(i x), in complex arithmetic
    e = _exp([mp.mpc(0, 1) * v for v in x])
    return [mp.sin(x[0])] + [v.imag for v in e[1:]]


def _compose(x: Series, f0: mp.mpf, fprime: Callable[[Series], Series]) -> Series:
    return _integ(f0, _mul(fprime(x[:-1]), _deriv(x)))


def _one_minus_sq(x: Series) -> Series:
    s = _mul(x, x)
    return [1 - s[0]] + _neg(s[1:])


def _one_plus_sq(x: Series) -> Series:
    s = _mul(x, x)
    return [1 + s[0]] + s[1:]


def _sigmoid(x: Series) -> Series:
    d = _exp(_neg(x))
    return _div(_one(len(x) - 1), [1 + d[0]] + d[1:])


def _inv(x: Series) -> Series:
    return _div(_one(len(x) - 1), x)


def _atan2(y: Series, x: Series) -> Series:
    k = len(x) - 1
    num = [a - b for a, b in zip(_mul(x[:k], _deriv(y)), _mul(y[:k], _deriv(x)))]
    den = [a + b for a, b in zip(_mul(x[:k], x[:k]), _mul(y[:k], y[:k]))]
    return _integ(mp.atan2(y[0], x[0]), _div(num, den))


HALF = mp.mpf(1) / 2

REF: dict[str, Callable[[Series], Series]] = {
    "exp": _exp,
    "log": _log,
    "sqrt": lambda x: _pow(x, HALF),
    "rsqrt": lambda x: _pow(x, -HALF),
    "reciprocal": _inv,
    "sin": _sin,
    "tanh": lambda x: _div(*_sinh_cosh(x)),
    "sigmoid": _sigmoid,
    "asin": lambda x: _compose(x, mp.asin(x[0]), lambda z: _pow(_one_minus_sq(z), -HALF)),
    "acos": lambda x: _compose(x, mp.acos(x[0]), lambda z: _neg(_pow(_one_minus_sq(z), -HALF))),
    "atanh": lambda x: _compose(x, mp.atanh(x[0]), lambda z: _inv(_one_minus_sq(z))),
    "atan": lambda x: _compose(x, mp.atan(x[0]), lambda z: _inv(_one_plus_sq(z))),
    "asinh": lambda x: _compose(x, mp.asinh(x[0]), lambda z: _pow(_one_plus_sq(z), -HALF)),
}  # fmt: skip


def _check(ref: Callable[..., Series], got: torch.Tensor, *xs: list[float], tol: float) -> None:
    """Every coefficient of ``got`` (K+1,) within ``tol`` eps (relative) of ``ref`` at ``xs``.

    (Plus 1e-307 absolute: a true coefficient below float64's normal range may underflow.)
    """
    with mp.workdps(DPS):
        want = ref(*[[mp.mpf(v) for v in x] for x in xs])
    for j, (y, r) in enumerate(zip(got.reshape(-1).tolist(), want)):
        assert math.isfinite(y), f"coefficient {j}: {y}, reference {mp.nstr(r, 17)}"
        err = abs(y - r)
        assert err <= tol * EPS * abs(r) + mp.mpf(1e-307), (
            f"coefficient {j}: {y!r} vs {mp.nstr(r, 17)}: relative error "
            f"{mp.nstr(err / abs(r), 3) if r else err} > {tol} eps"
        )


def _series(x0: float, order: int, scale: float, seed: int) -> list[float]:
    rng = random.Random(seed)
    return [x0] + [scale * rng.uniform(-1.0, 1.0) for _ in range(order)]


def _apply(f: Callable[..., torch.Tensor], *xs: list[float]) -> torch.Tensor:
    hs = [HyperTensor.from_coeffs(torch.tensor(x, dtype=torch.float64)) for x in xs]
    return f(*hs).coeffs


# ------------------------------------------------------------------------------------ fixes


@pytest.mark.parametrize("order", [8, 20])
@pytest.mark.parametrize(
    "name,x0",
    [("tanh", 20.0), ("tanh", -19.0), ("tanh", -5.0), ("sigmoid", 40.0), ("sigmoid", 36.0)],
)
def test_saturated_tanh_sigmoid(name: str, x0: float, order: int) -> None:
    # 1 - tanh(20)^2 and s (1 - s) at sigmoid(40) are 0 in float64: every higher coefficient
    # was 0 (true ~1e-17), and tanh(-5) lost 3 digits to the cancellation
    for scale, seed in [(1.0, 1), (1e3, 2)]:
        x = _series(x0, order, scale, seed)
        _check(REF[name], _apply(getattr(torch, name), x), x, tol=FIX_TOL)


@pytest.mark.parametrize("order", [8, 16])
@pytest.mark.parametrize("x0", [1e300, 1e-300])
def test_pow_base_at_the_ends_of_the_range(x0: float, order: int) -> None:
    # x_p y_(j-p) overflowed (inf for sqrt(1e300 (1 + e))) or underflowed (0) before the
    # division by x_0, although every coefficient is representable
    x = _series(x0, order, x0, 3)
    _check(REF["sqrt"], _apply(torch.sqrt, x), x, tol=FIX_TOL)
    for r in (0.3, -0.7, 1 / 3):
        ref = lambda z, r=r: _pow(z, mp.mpf(r))  # noqa: E731
        _check(ref, _apply(lambda h, r=r: h**r, x), x, tol=FIX_TOL)
        tensor_r = torch.tensor([r], dtype=torch.float64)  # shape (1,): the pow_tensor kernel
        _check(ref, _apply(lambda h, r=tensor_r: torch.pow(h, r), x), x, tol=FIX_TOL)


@pytest.mark.parametrize("order", [8, 16])
def test_atan_asinh_atan2_huge_and_tiny_arguments(order: int) -> None:
    # x^2 and x^2 + y^2 overflowed past ~1.3e154 (NaN from inf / inf, or 0) or underflowed
    x = _series(1e200, order, 1e200, 4)
    _check(REF["atan"], _apply(torch.atan, x), x, tol=FIX_TOL)
    _check(REF["asinh"], _apply(torch.asinh, x), x, tol=FIX_TOL)
    x = [1e200, 1.0] + [0.0] * (order - 1)  # asinh' = 1e-200 was 0
    _check(REF["asinh"], _apply(torch.asinh, x), x, tol=FIX_TOL)
    for y0, x0 in [(1e200, 1e200), (1e-200, -1e-200), (1e160, 1.0), (1.0, -1.0)]:
        s = max(abs(x0), abs(y0))
        y, x = _series(y0, order, s, 5), _series(x0, order, s, 6)
        _check(_atan2, _apply(torch.atan2, y, x), y, x, tol=FIX_TOL)


@pytest.mark.parametrize("order", [8, 20])
@pytest.mark.parametrize(
    "name,x0", [("asin", 1 - 2**-30), ("acos", -1 + 2**-30), ("atanh", 1 - 2**-30)]
)
def test_one_minus_square_near_one(name: str, x0: float, order: int) -> None:
    # 1 - x0^2 cancelled: 5e-9 relative error in every coefficient; (1 - x0)(1 + x0) is exact
    x = _series(x0, order, 1.0, 7)
    _check(REF[name], _apply(getattr(torch, name), x), x, tol=64)


# --------------------------------------------------------------------------- regressions

# (function, torch op, x0, scale of x_1..x_K, bound in eps): hard but well-conditioned
# arguments; each bound is ~4x the worst relative error measured at orders 12 and 20
CASES = [
    ("exp", torch.exp, -30.0, 1.0, 64),
    ("exp", torch.exp, 30.0, 1e3, 600),
    ("log", torch.log, 1e-12, 1e-12, 16),
    ("log", torch.log, 1e6, 1e3, 10),
    ("sqrt", torch.sqrt, 1e-12, 1.0, 12),
    ("rsqrt", torch.rsqrt, 2.0, 1e3, 8),
    ("reciprocal", torch.reciprocal, 1e-6, 1.0, 6),
    ("sin", torch.sin, 1e4, 1.0, 5),
    ("sin", torch.sin, 1e-10, 1e3, 1300),
    ("asin", torch.asin, 0.999, 1.0, 56),
    ("acos", torch.acos, -0.999, 1.0, 44),
    ("atanh", torch.atanh, 0.999, 1.0, 56),
    ("atan", torch.atan, 1e3, 1e3, 9),
    ("asinh", torch.asinh, -1e-10, 1.0, 8),
    ("sigmoid", torch.sigmoid, -40.0, 1e3, 900),
    ("tanh", torch.tanh, 1e-10, 1.0, 34),
]


@pytest.mark.parametrize("order", [12, 20])
@pytest.mark.parametrize("name,op,x0,scale,tol", CASES, ids=[f"{c[0]}({c[2]:g})" for c in CASES])
def test_high_order_accuracy(
    name: str, op: Callable[..., torch.Tensor], x0: float, scale: float, tol: float, order: int
) -> None:
    x = _series(x0, order, scale, 11)
    _check(REF[name], _apply(op, x), x, tol=tol)
