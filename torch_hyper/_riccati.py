"""Series of functions whose derivative is a quadratic in themselves: tanh, sigmoid, silu.

A function ``f`` with ``f' = g(f) = a0 + a1 f + a2 f^2`` has the Riccati recurrence
``j y_j = sum_(p=1..j) p x_p g(y)_(j-p)`` for ``y = f(x)``, which only sees ``y`` and ``x``:
bounded where the textbook identities overflow (``tanh = sinh / cosh`` is ``inf / inf`` past
|x| ~ 710 in float64). Plain coefficient stacks ``(K+1, *shape)`` in and out, as in
:mod:`torch_hyper._series`; the ``*_terms`` forms take and return lists (an ``unbind`` of a
stack: see ``_series._UNBIND``) so that a caller forms one stack at the end.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor

from ._series import _total

__all__ = ["tanh", "sigmoid", "silu_higher"]


def _quadratic_riccati(x: Tensor, y0: Tensor, g0: Tensor, a1: float, a2: float) -> Tensor:
    """Series ``y = f(x)`` for an ``f`` with ``f' = g(f) = a0 + a1 f + a2 f^2``.

    Used where ``f`` is bounded but the textbook identity overflows (``tanh = sinh / cosh`` is
    ``inf / inf`` past |x| ~ 710 in float64): the recurrence only sees ``y`` and ``x``,
    ``j y_j = sum_{p=1..j} p x_p g(y)_(j-p)``. ``y0`` is ``f(x_0)`` and ``g0`` ``f'(x_0)``, both
    from accurate real implementations: where ``f`` saturates, ``g(y_0)`` cancels (``1 -
    tanh(20)^2`` is 0 in float64, not 1.7e-17), and every coefficient is proportional to it.
    """
    ys = _riccati_terms(x.unbind(0), y0, g0, a1, a2)  # see _series._UNBIND
    return torch.stack(torch.broadcast_tensors(*ys), 0)


def _riccati_terms(
    xs: Sequence[Tensor], y0: Tensor, g0: Tensor, a1: float, a2: float
) -> list[Tensor]:
    """The coefficients ``[y_0, ..., y_K]`` of :func:`_quadratic_riccati` from the argument's
    coefficients ``xs`` (an ``unbind`` of its stack), ``y_0`` broadcast to ``xs[0]``'s shape.

    ``g(y)_m = a1 y_m + a2 (y^2)_m`` for m >= 1, where ``(y^2)_m = sum_(i+k=m) y_i y_k`` needs
    only ``y_0..y_m``: each step forms one new coefficient of ``y^2`` (half its products, by
    symmetry) instead of the whole product series of the coefficients so far.
    """
    order = len(xs) - 1
    y0, _ = torch.broadcast_tensors(y0, xs[0])
    # p x_p once per p (not once per (p, j)); p = 1 and j = 1 need no scaling; 2 y_0 is exact,
    # and (2 y_0) y_m + 2 (rest) is 2 (y_0 y_m + rest) exactly: the doubled half of (y^2)_m
    px = [xs[0], xs[1], *(p * xs[p] for p in range(2, order + 1))] if order else []
    y0x2 = 2.0 * y0 if order >= 2 else y0
    ys, gs = [y0], [g0]
    for j in range(1, order + 1):
        if j >= 2:  # g(y)_(j-1), from y_0..y_(j-1)
            m = j - 1
            sq = y0x2 * ys[m]
            if m >= 3:
                sq = sq + 2.0 * _total(ys[i] * ys[m - i] for i in range(1, (m + 1) // 2))
            if m % 2 == 0:
                sq = sq + ys[m // 2] * ys[m // 2]
            if a1 == 0 and a2 == -1:  # g_m = -sq: its sign is taken by a subtraction below
                gm = sq
            elif a1 == 1 and a2 == -1:
                gm = ys[m] - sq
            else:
                gm = a1 * ys[m] + a2 * sq
            gs.append(gm)
        if a1 == 0 and a2 == -1 and j >= 2:
            # sum_(p<j) p x_p (-sq_(j-p)) + j x_j g_0, rounded alike (a - b is a + (-b))
            acc = px[j] * g0 - _total(px[p] * gs[j - p] for p in range(1, j))
        else:
            acc = _total(px[p] * gs[j - p] for p in range(1, j + 1))
        ys.append(acc if j == 1 else acc / j)
    return ys


def _tanh_terms(xs: Sequence[Tensor]) -> list[Tensor]:
    """Coefficients of ``tanh(x)`` from ``x``'s (an ``unbind``): coefficient 0 is torch's."""
    # tanh' = sech^2 = 1 / cosh^2, without the cancellation of 1 - tanh^2 (0 at |x| > 19)
    x0 = xs[0]
    return _riccati_terms(xs, torch.tanh(x0), torch.cosh(x0).pow(-2), 0.0, -1.0)


def _sigmoid_terms(xs: Sequence[Tensor]) -> list[Tensor]:
    """Coefficients of ``sigmoid(x)`` from ``x``'s (an ``unbind``): coefficient 0 is torch's."""
    # sigmoid' = sigmoid(x) sigmoid(-x), without the cancellation of y (1 - y) (0 at x > 37)
    x0 = xs[0]
    y0 = torch.sigmoid(x0)
    return _riccati_terms(xs, y0, y0 * torch.sigmoid(-x0), 1.0, -1.0)


def tanh(x: Tensor) -> Tensor:
    """``tanh(x)`` from ``y' = (1 - y^2) x'``: finite for every finite primal."""
    ys = _tanh_terms(x.unbind(0))  # see _series._UNBIND (a read of x[0] would be one more)
    return torch.stack(torch.broadcast_tensors(*ys), 0)


def sigmoid(x: Tensor) -> Tensor:
    """``sigmoid(x)`` from ``y' = y (1 - y) x'``: no ``exp(-x)`` overflow for very negative x."""
    ys = _sigmoid_terms(x.unbind(0))  # see _series._UNBIND
    return torch.stack(torch.broadcast_tensors(*ys), 0)


def silu_higher(xs: Sequence[Tensor]) -> list[Tensor]:
    """Coefficients 1..K of ``silu(x) = x sigmoid(x)`` from ``x``'s (an ``unbind``).

    The Cauchy product without its coefficient 0 (``x_0 y_0`` is not torch's ``silu``, which
    the caller puts there): ``c_j = sum_(p+q=j) x_p y_q``.
    """
    ys = _sigmoid_terms(xs)
    return [_total(xs[p] * ys[j - p] for p in range(j + 1)) for j in range(1, len(xs))]
