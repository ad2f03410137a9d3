"""Elementary functions with a series kernel in ``_series`` (exp, log, trig, hyperbolic, roots).

``torch.special``'s spellings of the same functions (``expm1``, ``exp2``, ``log1p``,
``expit``) are function objects of their own: each is registered with its rule.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

from .. import _riccati as R
from .. import _series as S
from .._tensor import implements
from ._common import ops, wrap


def unary(kernel: Callable[[Tensor], Tensor], *names: str, special: str | None = None) -> None:
    """Register ``kernel`` (coefficient stack -> stack) for ``torch.name`` and ``Tensor.name``
    (and ``torch.special.<special>``, a function object of its own, where given)."""
    funcs = [f for n in names for f in ops(n)]
    if special is not None:
        funcs.append(getattr(torch.special, special))
    implements(*funcs)(lambda a: wrap(kernel(a._coeffs)))


def with_primal(kernel: Callable[[Tensor], Tensor], primal: Callable[[Tensor], Tensor]):
    """A series kernel whose primal is recomputed by a more accurate real function."""

    def k(c: Tensor) -> Tensor:
        out = kernel(c)
        return torch.cat([primal(c[0]).unsqueeze(0), out[1:]], 0)

    return k


def one_plus(c: Tensor) -> Tensor:
    return torch.cat([(c[0] + 1).unsqueeze(0), c[1:]], 0)


def _sign_times(c: Tensor) -> Tensor:
    # |x| = sign(x0) x away from 0; at x0 == 0 torch's sign is 0, so every coefficient is 0
    # (torch's subgradient convention for abs at 0). A NaN primal stays NaN (sign(nan) = nan).
    return c * torch.sign(c[0])


unary(S.exp, "exp")
unary(with_primal(S.exp, torch.expm1), "expm1", special="expm1")
unary(with_primal(lambda c: S.exp(c * math.log(2.0)), torch.exp2), "exp2", special="exp2")
unary(S.log, "log")
unary(with_primal(lambda c: S.log(one_plus(c)), torch.log1p), "log1p", special="log1p")
unary(with_primal(lambda c: S.log(c) / math.log(2.0), torch.log2), "log2")
unary(with_primal(lambda c: S.log(c) / math.log(10.0), torch.log10), "log10")
unary(lambda c: S.sin_cos(c)[0], "sin")
unary(lambda c: S.sin_cos(c)[1], "cos")
unary(with_primal(lambda c: S.div(*S.sin_cos(c)), torch.tan), "tan")
unary(lambda c: S.sinh_cosh(c)[0], "sinh")
unary(lambda c: S.sinh_cosh(c)[1], "cosh")
unary(R.tanh, "tanh")
unary(with_primal(lambda c: S.pow_scalar(c, 0.5, True), torch.sqrt), "sqrt")
unary(with_primal(lambda c: S.pow_scalar(c, -0.5, True), torch.rsqrt), "rsqrt")
unary(R.sigmoid, "sigmoid", special="expit")
unary(with_primal(_sign_times, torch.abs), "abs", "absolute")  # abs(-0.0) is +0.0
