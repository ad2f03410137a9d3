"""Functions known by their derivative, eq. (16): ``d f(x)/dt = f'(x) x'`` integrated once."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import ops, pair, wrap
from .elementary import one_plus, unary


def _one_minus_sq(c: Tensor) -> Tensor:  # 1 - x^2
    sq = S.mul(c, c)
    return torch.cat([(1 - sq[0]).unsqueeze(0), -sq[1:]], 0)


def _one_plus_sq(c: Tensor) -> Tensor:  # 1 + x^2
    return one_plus(S.mul(c, c))


unary(
    lambda c: S.compose_derivative(c, torch.atan(c[0]), lambda x: S.reciprocal(_one_plus_sq(x))),
    "atan",
    "arctan",
)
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
unary(
    lambda c: S.compose_derivative(
        c, torch.asinh(c[0]), lambda x: S.pow_scalar(_one_plus_sq(x), -0.5)
    ),
    "asinh",
    "arcsinh",
)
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
    lo = slice(0, order)
    num = S.mul(cx[lo], S.derivative_series(cy)) - S.mul(cy[lo], S.derivative_series(cx))
    den = S.mul(cx[lo], cx[lo]) + S.mul(cy[lo], cy[lo])
    return wrap(S.integrate(f0, S.div(num, den)))
