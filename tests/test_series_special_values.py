"""Series kernels at special primals: zeros (signed), infinities, NaN, subnormals, huge values.

Reference: nested ``torch.func.jvp`` through torch's own op (float64 or the input's dtype) on
the polynomial curve whose Taylor coefficients are the hyper input, plus mpmath where the exact
series is finite and nested jvp overflows (``log(1e300 + 1e305 e)``).

How the curve is built, and where we deliberately differ from a naive nested jvp:

* Inputs here have every higher coefficient nonzero or all zero (``HIGHER``), where the two
  ways of writing the curve agree. Where they differ (``x0 + t``, exact zeros among the higher
  coefficients), ``exp``, ``log`` and division follow the dense Horner curve of
  ``tests/_sweep.py`` (a zero coefficient is a real zero tangent: ``exp(inf + e)`` is
  ``inf, inf, nan, nan, nan``, ``inf * 0 = nan``, which nested jvp of that curve gives too; a
  check of every primal to do better would cost a host sync per op), while non-integer powers
  take the sparse one on their rare path (exact zeros absent: ``sqrt(inf + e)`` is
  ``inf, 0, 0, ...``), which their existing zero-primal check already pays for.
* A constant series (all higher coefficients zero) keeps ``0 * f'(x0)``, as ``jvp`` with a zero
  tangent: ``nan`` where ``f'(x0)`` is infinite or undefined (``exp(inf)``, ``1 / 0``), so the
  reference for a constant is the dense curve. (The sparse curve would give 0 there, a
  structural zero of functorch rather than a value: "never a silent wrong number".)
* A ``-0.0`` primal is kept by evaluating the curve at ``t = -0.0`` (``-0.0 + 0.0`` is ``+0.0``).
  torch's ``sqrt``/``rsqrt`` derivatives change sign there (``1 / (2 sqrt(-0.0)) = -inf``).
* ``x ** r`` at a zero primal (non-integer ``r``) keeps the library's leading-term rule
  (``binom(r, j) sign(x1)^j inf``, ``_series._pow_at_zero``) where nested jvp gives ``nan`` from
  ``inf - inf`` (``sqrt(t + t^2)``: the second derivative tends to ``-inf`` as ``t -> 0+``): those
  cases are compared for being infinite with the leading term's sign, not with jvp.
* Known differences, left as they were (``_known_difference``): ``x ** r`` (non-integer) at
  ``-0.0``, where torch's ``pow(-0.0, r - 1)`` takes a sign that depends on ``r``
  (``pow(-0.0, -0.5) = -inf``, ``pow(-0.0, -1.5) = +inf``), and at ``-inf`` for a constant
  (torch ``nan``, here 0); ``log`` at a zero or subnormal primal from coefficient 2 on gives
  ``nan`` where nested jvp gives ``-inf`` or ``inf`` (``inf - inf`` in the ratio recurrence):
  ``sqrt``/``rsqrt`` at a subnormal primal give ``nan`` from coefficient 2 (constant input) or
  3 on where nested jvp gives 0 or ``+-inf`` (Faa di Bruno meets ``inf - inf``, jvp's own
  formula ``x' / (2 sqrt(x))`` does not). ``nan`` is no silent wrong number, only less
  informative. ``x ** r`` losing precision where ``x_p / x_0`` is subnormal: an xfail below.
* Not covered here (left as they were): ops outside exp/log/div/reciprocal/pow/sqrt/rsqrt, see
  the report of the sweep that added this file.
"""

from __future__ import annotations

import math

import mpmath
import pytest
import torch

from torch_hyper import HyperTensor
from torch_hyper.baselines import nested_jvp_derivatives

INF = math.inf

OPS = {
    "exp": torch.exp,
    "log": torch.log,
    "reciprocal": torch.reciprocal,
    "rdiv": lambda x: 1.0 / x,
    "div": lambda x: (x + 1.0) / x,
    "sqrt": torch.sqrt,
    "rsqrt": torch.rsqrt,
    "pow0.5": lambda x: x**0.5,
    "pow-1.5": lambda x: x**-1.5,
    "powT0.5": lambda x: x ** torch.full((1,), 0.5, dtype=x.dtype),
}
PRIMALS = [0.0, -0.0, INF, -INF, math.nan, 1e-310, 1e300, -1e300, 1.0, -2.0]
HIGHER = [0.0, 1.0, 1e5, 1e-5]


def _series(x0: float, v: float, order: int, dtype: torch.dtype) -> torch.Tensor:
    if dtype == torch.float32 and math.isfinite(x0) and x0 != 0:  # float32's own extremes
        x0 = {1e-310: 1e-40, 1e300: 1e38, -1e300: -1e38}.get(x0, x0)
    c = torch.full((order + 1, 1), v, dtype=dtype)
    c[0] = x0
    return c


def _jvp(f, c: torch.Tensor) -> torch.Tensor:
    """(K+1,) derivatives of ``f`` along the curve of ``c`` by nested jvp (see module doc)."""
    order = c.shape[0] - 1
    dense = not bool((c[1:] != 0).any())
    neg0 = float(c[0, 0]) == 0 and math.copysign(1.0, float(c[0, 0])) < 0

    def g(t: torch.Tensor) -> torch.Tensor:
        # x0 + t h(t): at t = -0.0 the product is -0.0 (h(0) = x1 >= 0 here), keeping x0 = -0.0
        h = torch.zeros_like(c[0])
        for j in range(1, order + 1):
            if dense or bool((c[j] != 0).any()):
                h = h + c[j] * t ** (j - 1)
        return f(c[0] + t * h)

    t = torch.tensor(-0.0 if neg0 else 0.0, dtype=c.dtype)
    return torch.stack(nested_jvp_derivatives(g, t, order), 0)[:, 0]


def _agree(ours: float, ref: float, dtype: torch.dtype) -> bool:
    if math.isnan(ref) or math.isnan(ours):
        return math.isnan(ref) and math.isnan(ours)
    if math.isinf(ref) or math.isinf(ours):
        return ours == ref
    rtol = 1e-10 if dtype == torch.float64 else 1e-5
    # a subnormal result has an absolute resolution, not a relative one
    return (
        abs(ours - ref) <= rtol * abs(ref) + 16 * torch.finfo(dtype).tiny * torch.finfo(dtype).eps
    )


def _known_difference(name: str, c: torch.Tensor, j: int, ours: float, ref: float) -> bool:
    """Left as they are (module doc, last items): ``x ** r`` at -0.0 and -inf, ``log`` nan."""
    x0 = float(c[0, 0])
    if name.startswith("pow") and (x0 == -INF or (x0 == 0 and math.copysign(1, x0) < 0)):
        return True
    if name.startswith(("pow", "sqrt", "rsqrt")) and _ratio_underflows(c):
        return True  # see test_pow_ratio_underflow_loses_precision (xfail)
    subnormal = 0 < abs(x0) < torch.finfo(c.dtype).tiny
    if name in ("sqrt", "rsqrt") and subnormal and j >= 2 and math.isnan(ours):
        return True
    return name == "log" and j >= 2 and math.isnan(ours) and math.isinf(ref)


def _ratio_underflows(c: torch.Tensor) -> bool:
    r = (c[1:] / c[0]).abs()
    return bool(((r > 0) & (r < torch.finfo(c.dtype).tiny)).any())


def _leading_pow_at_zero(name: str, c: torch.Tensor) -> bool:
    """A zero primal of a non-integer power with x2 != 0: the leading-term rule (module doc)."""
    return name.startswith(("pow", "sqrt", "rsqrt")) and float(c[0, 0]) == 0 and c.shape[0] > 2


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("name", sorted(OPS))
def test_special_primals_follow_nested_jvp(name: str, dtype: torch.dtype) -> None:
    f = OPS[name]
    bad = []
    for x0 in PRIMALS:
        for v in HIGHER:
            for order in (1, 2, 3, 4):
                c = _series(x0, v, order, dtype)
                ours = f(HyperTensor(c.clone())).derivatives()[:, 0]
                ref = _jvp(f, c.clone())
                skip_lead = _leading_pow_at_zero(name, c) and v != 0
                for j in range(order + 1):
                    a, b = float(ours[j]), float(ref[j])
                    if skip_lead and j >= 2:
                        ok = math.isinf(a)  # leading term: infinite, never a finite number
                    else:
                        ok = _agree(a, b, dtype)
                    if not ok and not _known_difference(name, c, j, a, b):
                        bad.append(f"x0={float(c[0, 0])!r} v={v} K={order} j={j}: {a} vs {b}")
    assert not bad, f"{name} ({dtype}):\n" + "\n".join(bad[:20])


@pytest.mark.parametrize(
    ("name", "x0", "want"),
    [
        ("sqrt", INF, [INF, 0.0, 0.0, 0.0, 0.0]),  # was inf, nan, nan, nan, nan
        ("rsqrt", INF, [0.0] * 5),
        ("sqrt", -0.0, [-0.0, -INF, INF, -INF, INF]),  # torch: sqrt'(-0.0) = -inf
        ("sqrt", 1e-310, [1e-155, 5e154, -INF, INF, -INF]),  # was 1e-155, inf, nan, ...
    ],
)
def test_linear_input_closed_forms(name: str, x0: float, want: list[float]) -> None:
    """``f(x0 + e)`` at order 4 against closed forms (exact derivatives of ``f(x0 + t)``)."""
    c = torch.tensor([x0, 1.0, 0.0, 0.0, 0.0], dtype=torch.float64).reshape(5, 1)
    got = OPS[name](HyperTensor(c)).derivatives()[:, 0].tolist()
    for j, (a, b) in enumerate(zip(got, want)):
        assert _agree(a, b, torch.float64), f"{name}({x0} + e) derivative {j}: {a} vs {b}"
        assert math.copysign(1, a) == math.copysign(1, b), f"sign of derivative {j}: {a}"


@pytest.mark.parametrize("order", [2, 4, 8])
def test_log_of_huge_base_stays_finite(order: int) -> None:
    """``log(1e300 + 1e305 e)``: coefficient j is ``(-1)^(j+1) 1e5^j / j`` (mpmath), finite
    in float64 although ``y_p x_(j-p)`` overflows (it was ``-inf, inf, nan``)."""
    c = torch.zeros(order + 1, dtype=torch.float64)
    c[0], c[1] = 1e300, 1e305
    got = torch.log(HyperTensor(c)).coeffs
    mpmath.mp.dps = 40
    u = mpmath.mpf(1e305) / mpmath.mpf(1e300)
    for j in range(1, order + 1):
        want = float((-1) ** (j + 1) * u**j / j)
        assert math.isfinite(float(got[j]))
        assert float(got[j]) == pytest.approx(want, rel=1e-12), j
    assert float(got[0]) == pytest.approx(float(mpmath.log(mpmath.mpf(1e300))), rel=1e-15)


def test_constant_series_keeps_zero_times_derivative() -> None:
    """A constant keeps ``0 * f'(x0)`` (nan where f' is infinite), as jvp with a zero tangent."""
    for f, x0 in [(torch.exp, INF), (torch.reciprocal, 0.0), (torch.sqrt, INF), (torch.log, 0.0)]:
        c = torch.tensor([x0, 0.0, 0.0], dtype=torch.float64).reshape(3, 1)
        got = f(HyperTensor(c)).coeffs[1:, 0]
        x = torch.tensor(x0, dtype=torch.float64)
        want = torch.func.jvp(f, (x,), (torch.zeros_like(x),))[1]
        assert torch.equal(got.isnan(), want.isnan().expand(2)), (f, got, want)


@pytest.mark.xfail(strict=True, reason="x ** r forms x_p / x_0 first: subnormal there (not fixed)")
def test_pow_ratio_underflow_loses_precision() -> None:
    """``sqrt(1e38 + 1e-5 e)`` in float32: ``x_1 / x_0 = 1e-43`` is subnormal, so coefficient 1
    comes out 5.045e-25 instead of 5e-25 (0.9 % off) although every value is a normal number."""
    c = torch.tensor([1e38, 1e-5], dtype=torch.float32)
    got = torch.sqrt(HyperTensor(c)).coeffs[1]
    assert float(got) == pytest.approx(0.5e-5 / math.sqrt(1e38), rel=1e-5, abs=0)
