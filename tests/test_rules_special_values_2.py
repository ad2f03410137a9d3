"""Elementwise rules at special primals, second sweep: NaN primals of the selections and
activations, ``xlogy`` at tiny and non-positive ``y``, ``atan2`` at float32 subnormals.

References: nested ``torch.func.jvp`` along Horner curves ``x0 + t (x1 + t (x2 + ...))`` (no
``NaN * 0`` from a power of ``t``), first-order forward AD (``torch.func.jvp``) and backward
where they agree with it, and hard-coded mpmath values (with the expression that produced
them) where torch's float arithmetic overflows. The conventions, per op:

* ``clamp`` at a NaN input: torch's ``clamp_jvp`` (the bound's series with one tensor bound,
  the input's with two, ``max``'s where ``min > max``; a constant with number bounds);
* ``hardtanh``/``relu6`` at a NaN input: the tangent line (order 1 the input's, then 0);
* ``maximum``/``minimum`` with a NaN operand: NaN with the second operand's series (torch's
  forward rule; its backward passes the gradient to both, ``a' + b'``, neither's series);
* ``softplus`` at a NaN input: NaN derivatives, as torch;
* ``xlogy``: finite where only the ratios ``y_j / y_0`` overflow; at ``x_0 = 0``, ``y_0 <= 0``
  torch's masked ``x' log y`` (the series of ``x y' / y``); ``x'_j = 0`` terms are 0 also at
  ``y_0 = inf``;
* ``atan2`` at float32 subnormal primals: ``-inf`` where the exact derivative overflows, not NaN;
* ``pow`` with both operands varying at integer exponent primals, where torch's nested jvp is
  wrong from order 2 (its ``exponent == 0`` mask): the exact series.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch
import torch.nn.functional as F

from torch_hyper import HyperTensor
from torch_hyper.baselines import nested_jvp_derivatives

INF, NAN = math.inf, math.nan
F64, F32 = torch.float64, torch.float32
K = 4


def _h(coeffs: list[float], dtype: torch.dtype = F64) -> HyperTensor:
    return HyperTensor.from_coeffs(torch.tensor(coeffs, dtype=dtype))


def _same(got: list[float], want: list[float], rtol: float = 1e-13) -> None:
    assert len(got) == len(want), (got, want)
    for j, (g, w) in enumerate(zip(got, want)):
        if math.isnan(w) or math.isinf(w):
            assert (math.isnan(g) and math.isnan(w)) or g == w, (j, got, want)
        else:
            assert g == pytest.approx(w, rel=rtol, abs=1e-300), (j, got, want)


def _curve(c: list[float]) -> Callable[[torch.Tensor], torch.Tensor]:
    def x(t: torch.Tensor) -> torch.Tensor:
        acc = torch.zeros_like(t) + c[-1]
        for v in reversed(c[1:-1]):
            acc = v + t * acc
        return c[0] + t * acc

    return x


def _jvp(f: Callable, *cs: list[float]) -> list[float]:
    """Derivatives 0..K of ``f`` along the curves with Taylor coefficients ``cs``."""
    t = torch.tensor(0.0, dtype=F64)
    return [
        float(v) for v in nested_jvp_derivatives(lambda s: f(*[_curve(c)(s) for c in cs]), t, K)
    ]


def _forward1(f: Callable, *cs: list[float]) -> float:
    """torch's own first-order forward derivative (``torch.func.jvp``) along ``c[1]``."""
    prim = tuple(torch.tensor(c[0], dtype=F64) for c in cs)
    tang = tuple(torch.tensor(c[1], dtype=F64) for c in cs)
    return float(torch.func.jvp(f, prim, tang)[1])


def _backward1(f: Callable, *cs: list[float]) -> float:
    """torch's first derivative by backward autograd along ``c[1]``."""
    xs = [torch.tensor(c[0], dtype=F64, requires_grad=True) for c in cs]
    gs = torch.autograd.grad(f(*xs), xs)
    return sum(float(g) * c[1] for g, c in zip(gs, cs))


def _lib(f: Callable, *cs: list[float]) -> list[float]:
    return [float(v) for v in f(*[_h(c) for c in cs]).derivatives()]


X_NAN = [NAN, 1.0, 0.5, 0.0, 0.1]  # derivatives 1, 1, 0, 2.4
A = [0.0, 2.0, 1.0, 1.0, 0.2]
B = [1.0, -3.0, 0.0, 1.0, 1.0]
T = lambda v: torch.tensor(v, dtype=F64)  # noqa: E731


# ------------------------------------------------------------------ NaN primals
NAN_CASES: dict[str, tuple[Callable, list, bool]] = {
    # name: (f, operands, torch's backward agrees with its forward rule at order 1)
    "clamp-numbers": (lambda x: torch.clamp(x, 0.0, 1.0), [X_NAN], True),
    "clamp-min-number": (lambda x: torch.clamp(x, min=0.0), [X_NAN], True),
    "clamp-max-number": (lambda x: torch.clamp(x, max=0.0), [X_NAN], True),
    "clamp-nan-number": (lambda x: torch.clamp(x, min=NAN), [X_NAN], True),
    "clamp-min-plain-tensor": (lambda x: torch.clamp(x, min=T(0.0)), [X_NAN], True),
    "clamp-max-plain-tensor": (lambda x: torch.clamp(x, max=T(0.0)), [X_NAN], True),
    "clamp-two-plain-tensors": (lambda x: torch.clamp(x, T(0.0), T(1.0)), [X_NAN], False),
    "clamp-min-hyper": (lambda x, lo: torch.clamp(x, min=lo), [X_NAN, A], False),
    "clamp-max-hyper": (lambda x, hi: torch.clamp(x, max=hi), [X_NAN, B], False),
    "clamp-two-hyper": (lambda x, lo, hi: torch.clamp(x, lo, hi), [X_NAN, A, B], False),
    "clamp-min-above-max": (lambda x, lo, hi: torch.clamp(x, lo, hi), [X_NAN, B, A], True),
    "hardtanh": (F.hardtanh, [X_NAN], True),
    "relu6": (F.relu6, [X_NAN], True),
    "relu": (F.relu, [X_NAN], True),
    "softplus": (F.softplus, [X_NAN], True),
    "maximum-nan-first": (torch.maximum, [X_NAN, A], False),
    "maximum-nan-second": (torch.maximum, [A, X_NAN], False),
    "minimum-nan-first": (torch.minimum, [X_NAN, A], False),
    "minimum-nan-second": (torch.minimum, [A, X_NAN], False),
    "maximum-both-nan": (torch.maximum, [X_NAN, [NAN, 2.0, 1.0, 1.0, 0.2]], False),
}


@pytest.mark.parametrize("name", list(NAN_CASES))
def test_nan_primal_follows_torch_forward_rule(name: str) -> None:
    f, cs, backward_agrees = NAN_CASES[name]
    got, want = _lib(f, *cs), _jvp(f, *cs)
    assert math.isnan(got[0])
    _same(got[1:], want[1:])
    _same(got[1:2], [_forward1(f, *cs)])
    if backward_agrees:
        _same(got[1:2], [_backward1(f, *cs)])


def test_clamp_two_tensor_bounds_nan_bound_keeps_torch_value() -> None:
    # a NaN bound gives NaN (torch's value) although clamp_jvp selects another series
    x, lo, hi = _h([0.5, 1.0, 0.0]), _h([NAN, 2.0, 0.0]), _h([1.0, 3.0, 0.0])
    for out in (torch.clamp(x, lo, hi), torch.clamp(x, hi * 0.0, lo)):
        assert math.isnan(float(out.primal))
    got = [float(v) for v in torch.clamp(x, lo, hi).derivatives()]
    _same(
        got[1:], _jvp(lambda a, b, c: torch.clamp(a, b, c), [0.5, 1.0], [NAN, 2.0], [1.0, 3.0])[1:3]
    )


# ------------------------------------------------------------------ xlogy
@pytest.mark.parametrize(
    "x, y, dtype, want",
    [
        # mpmath: log(float32(1e-40)) + 1 (the order-1 derivative of (y0 + t) log(y0 + t))
        ([1e-40, 1.0], [1e-40, 1.0], F32, [None, -91.103409109664877]),
        # mpmath (dps 1500): derivatives of (1e-300 + t) log(1e-300 + t) at 0
        ([1e-300, 1.0, 0.0], [1e-300, 1.0, 0.0], F64, [None, -689.77552789821371, 1e300]),
        # mpmath (dps 1500): derivatives of 1e-300 log(1e-300 + t) at 0 (a hyper constant x)
        ([1e-300, 0.0, 0.0], [1e-300, 1.0, 0.0], F64, [None, 1.0, -1e300]),
    ],
)
def test_xlogy_tiny_y(x: list, y: list, dtype: torch.dtype, want: list) -> None:
    xp, yp = torch.tensor(x[0], dtype=dtype), torch.tensor(y[0], dtype=dtype)
    want = [float(torch.xlogy(xp, yp))] + want[1:]  # torch's primal
    got = [float(v) for v in torch.xlogy(_h(x, dtype), _h(y, dtype)).derivatives()]
    _same(got, want, 1e-6 if dtype == F32 else 1e-13)
    if x[1:] == [0.0] * (len(x) - 1):  # the same x as a plain tensor
        plain = torch.xlogy(xp, _h(y, dtype)).derivatives()
        _same([float(v) for v in plain], want, 1e-13)


@pytest.mark.parametrize("y0", [-1.0, -INF, INF, 0.0, NAN, 2.0])
@pytest.mark.parametrize("hyper", ["both", "x", "y"])
def test_xlogy_zero_x_follows_torch(y0: float, hyper: str) -> None:
    cx, cy = [0.0, 1.0, 0.5, 0.0, 0.0], [y0, -3.0, 1.0, 0.5, 0.0]
    if hyper == "both":
        got, want = _lib(torch.xlogy, cx, cy), _jvp(torch.xlogy, cx, cy)
    elif hyper == "x":
        yp = torch.tensor(y0, dtype=F64)
        got = [float(v) for v in torch.xlogy(_h(cx), yp).derivatives()]
        want = _jvp(lambda a: torch.xlogy(a, yp), cx)
    else:
        xp = torch.tensor(0.0, dtype=F64)
        got = [float(v) for v in torch.xlogy(xp, _h(cy)).derivatives()]
        want = _jvp(lambda b: torch.xlogy(xp, b), cy)
    _same(got, want)


def test_xlogy_zero_tangent_of_x_at_infinite_y() -> None:
    # x = 0 + e + e^2/2: x''' = 0, and torch's xlogy(0, inf) = 0 leaves order 3 at 0 (not NaN)
    got = _lib(torch.xlogy, [0.0, 1.0, 0.5, 0.0, 0.0], [INF, 1.0, 0.0, 0.0, 0.0])
    assert got[1:] == [INF, INF, 0.0, 0.0]


# ------------------------------------------------------------------ atan2
@pytest.mark.parametrize(
    "y, x, want",
    [
        # (x y' - y x') / (x^2 + y^2) = -1e40 at y0 = float32(1e-40), x0 = 0: overflows
        ([1e-40, -3.0], [0.0, 1.0], [None, -INF]),
        # mpmath: d/dt atan2(float32(1e-30) - 3t, float32(2e-30) + t) at 0
        ([1e-30, -3.0, 0.0], [2e-30, 1.0, 0.0], [None, -1.3999999955604924e30, -INF]),
    ],
)
def test_atan2_float32_tiny_primals(y: list, x: list, want: list) -> None:
    want = [float(torch.atan2(torch.tensor(y[0]), torch.tensor(x[0])))] + want[1:]
    got = [float(v) for v in torch.atan2(_h(y, F32), _h(x, F32)).derivatives()]
    _same(got, want, 2e-6)


# ------------------------------------------------------------------ pow, both varying
@pytest.mark.parametrize(
    "a, b, want",
    [
        # mpmath: derivatives of exp((t + t^2/2) log(1 + t)) at 0; torch's nested jvp: 1, 0, 1, 1, 2
        ([1.0, 1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.5, 0.0, 0.0], [1.0, 0.0, 2.0, 0.0, 14.0]),
        # mpmath: derivatives of exp((1 + t) log(2 + t)) at 0; torch's order 3: 7.2663
        (
            [2.0, 1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0, 0.0],
            [2.0, 2.3862943611198906, 4.3472003889562935, 7.7662914290921351],
        ),
    ],
)
def test_pow_both_varying_at_integer_exponent(a: list, b: list, want: list) -> None:
    got = [float(v) for v in torch.pow(_h(a), _h(b)).derivatives()]
    _same(got, want, 1e-13)
