"""Functions known by their derivative, eq. (16): ``d f(x)/dt = f'(x) x'`` integrated once."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import ops, pair, wrap
from .elementary import one_plus, unary


def _one_minus_sq(c: Tensor) -> Tensor:  # 1 - x^2
    # primal as (1 - x)(1 + x): 1 - x^2 cancels near |x| = 1 (asin(1 - 2^-30): 5e-9 relative
    # error in every coefficient), while 1 - x is exact there (Sterbenz)
    sq = S.mul(c, c)
    return torch.cat([((1 - c[0]) * (1 + c[0])).unsqueeze(0), -sq[1:]], 0)


def _one_plus_sq(c: Tensor) -> Tensor:  # 1 + x^2
    return one_plus(S.mul(c, c))


def _inv_pow2_scale(a: Tensor) -> Tensor:
    """``1 / m`` for a power of two ``m`` in (a/2, a], finite: exact to multiply by.

    (``frexp`` gives exponent 0 for 0, inf and NaN: ``m = 1/2`` there, harmless; below
    ~2^-maxexp, subnormal ``a``, ``m`` stays at that bound, as ``1/m`` would overflow.)
    """
    _, e = torch.frexp(a.detach())
    top = math.frexp(torch.finfo(a.dtype).max)[1] - 1  # largest finite power of two: 2^top
    return torch.exp2((1 - e).clamp_max(top).to(a.dtype))


def _inv_pow2_mid(a: Tensor) -> Tensor:
    """A power of two ``1/m`` that brings ``a`` into ``[2^-(top/2-4), 1]``, ``2^top`` the largest
    finite power of two: ``a`` itself where it already lies there, else ``a/m`` near that end.

    ``(a/m)^2`` neither overflows nor leaves the normal range, and a primal that is small but
    squares fine is not scaled up (that would overflow products of the scaled higher
    coefficients: ``atan2(1e-40 - 3e, 0 + e)`` in float32, whose first derivative is
    ``-1e40``, i.e. ``-inf``, not NaN).
    """
    _, e = torch.frexp(a.detach())
    top = math.frexp(torch.finfo(a.dtype).max)[1] - 1
    low = -(top // 2) + 4
    return torch.exp2(((1 - e).clamp_max(0) + (low - e).clamp_min(0)).to(a.dtype))


def _scaled(c: Tensor) -> tuple[Tensor | float, Tensor, Tensor]:
    """``1/m``, ``x/m`` and ``(1 + x^2) / m^2`` (series), ``m`` a power of two ~ max(1, |x_0|).

    ``x^2`` overflows past |x| ~ 1.3e154 (inf / inf = NaN in the derivatives of atan and asinh,
    0 where ~1/|x| is representable); ``1/m^2 + (x/m)^2`` does not.
    """
    a = torch.abs(c[0])
    top = math.frexp(torch.finfo(a.dtype).max)[1] - 1  # x^2 overflows near 2^(top/2)
    if a.numel() == 0 or (S._concrete(a) and not bool(a.amax() > 2.0 ** (top // 2 - 8))):
        inv_m: Tensor | float = 1.0  # the common case: nothing to scale (saves ~8 small ops)
        xm = c
    else:
        inv_m = _inv_pow2_scale(a.clamp_min(1.0))
        xm = c * inv_m
    sq = S.mul(xm[:-1], xm[:-1])
    return inv_m, xm, torch.cat([(sq[0] + inv_m * inv_m).unsqueeze(0), sq[1:]], 0)


def _atan(c: Tensor) -> Tensor:
    # atan' x' = ((x/m)' / ((1 + x^2)/m^2)) / m, integrated once
    inv_m, xm, q = _scaled(c)
    g = S.div(S.derivative_series(xm), q)
    return S.integrate(torch.atan(c[0]), g if isinstance(inv_m, float) else g * inv_m)


def _asinh(c: Tensor) -> Tensor:
    # asinh' x' = ((1 + x^2)/m^2)^(-1/2) (x/m)', integrated once
    _, xm, q = _scaled(c)
    return S.integrate(torch.asinh(c[0]), S.mul(S.pow_scalar(q, -0.5), S.derivative_series(xm)))


unary(_atan, "atan", "arctan")
unary(
    lambda c: S.compose_derivative(
        c, torch.asin(c[0]), lambda x: S.pow_scalar(_one_minus_sq(x), -0.5)
    ),
    "asin",
    "arcsin",
)
unary(
    lambda c: S.compose_derivative(
        c, torch.acos(c[0]), lambda x: -S.pow_scalar(_one_minus_sq(x), -0.5)
    ),
    "acos",
    "arccos",
)
unary(_asinh, "asinh", "arcsinh")
unary(
    lambda c: S.compose_derivative(c, torch.atanh(c[0]), lambda x: S.reciprocal(_one_minus_sq(x))),
    "atanh",
    "arctanh",
)


@implements(*ops("atan2"), *ops("arctan2"))
def atan2(y: Any, x: Any) -> HyperTensor:
    # d atan2(y, x) = (x dy - y dx) / (x^2 + y^2), integrated once.
    cy, cx, order = pair(y, x)
    cy, cx = torch.broadcast_tensors(cy, cx)
    f0 = torch.atan2(cy[0], cx[0])
    # atan2's derivatives are homogeneous of degree 0 in (y, x): dividing both by a power of
    # two is exact and keeps x^2 + y^2 from overflowing (or underflowing)
    inv_m = _inv_pow2_mid(torch.maximum(torch.abs(cy[0]), torch.abs(cx[0])))
    cy, cx = cy * inv_m, cx * inv_m
    lo = slice(0, order)
    num = S.mul(cx[lo], S.derivative_series(cy)) - S.mul(cy[lo], S.derivative_series(cx))
    den = S.mul(cx[lo], cx[lo]) + S.mul(cy[lo], cy[lo])
    return wrap(S.integrate(f0, S.div(num, den)))
