"""What users would otherwise use: time derivatives by nested forward mode and finite differences.

Pure torch, no hypercomplex arithmetic: these are the independent references the tests compare
against and the baselines the benchmarks and examples time. Public so that users can reproduce
every comparison the README shows.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

__all__ = ["nested_jvp_derivatives", "central_difference_derivatives", "central_weights"]


def nested_jvp_derivatives(f: Callable[[Tensor], Tensor], t: Tensor, order: int) -> list[Tensor]:
    """``[f(t), f'(t), ..., f^(order)(t)]`` by ``order`` nested ``torch.func.jvp`` calls.

    ``t`` may be a 0-d time or a batch of times; for a batch, ``f`` must treat samples
    independently (true of batched forward kinematics), so a tangent of ones gives every
    sample's derivative at once.

    Args:
        f: function of a time tensor, returning a tensor of any shape.
        t: () or (B,) times.
        order: highest derivative (>= 0).

    Returns:
        ``order + 1`` tensors, the j-th one ``d^j f / dt^j`` at ``t``.
    """
    ones = torch.ones_like(t)

    def tangent(g: Callable[[Tensor], Tensor]) -> Callable[[Tensor], Tensor]:
        return lambda s: torch.func.jvp(g, (s,), (ones,))[1]

    fs = [f]
    for _ in range(order):
        fs.append(tangent(fs[-1]))
    return [g(t) for g in fs]


def central_weights(derivative: int, points: int) -> list[float]:
    """Weights of the ``points``-point central stencil for the ``derivative``-th derivative.

    Solves the Vandermonde system ``sum_i w_i i^m = m! delta_(m, derivative)`` exactly in
    rational arithmetic (nodes ``i = -(points//2) .. points//2``, unit step).
    """
    from fractions import Fraction

    if points % 2 == 0 or points <= derivative:
        raise ValueError(f"need an odd number of points > {derivative}, got {points}")
    half = points // 2
    nodes = list(range(-half, half + 1))
    a = [[Fraction(x) ** m for x in nodes] for m in range(points)]
    b = [
        Fraction(math.factorial(derivative)) if m == derivative else Fraction(0)
        for m in range(points)
    ]
    # Gauss-Jordan elimination, exact
    n = points
    for col in range(n):
        piv = next(r for r in range(col, n) if a[r][col] != 0)
        a[col], a[piv] = a[piv], a[col]
        b[col], b[piv] = b[piv], b[col]
        for r in range(n):
            if r != col and a[r][col] != 0:
                f = a[r][col] / a[col][col]
                a[r] = [x - f * y for x, y in zip(a[r], a[col])]
                b[r] -= f * b[col]
    return [float(b[i] / a[i][i]) for i in range(n)]


def central_difference_derivatives(
    f: Callable[[Tensor], Tensor], t: Tensor, order: int, step: float, points: int | None = None
) -> list[Tensor]:
    """``[f(t), f'(t), ..., f^(order)(t)]`` by central finite differences, one batched call.

    ``f`` is evaluated once on all stencil nodes stacked on a new leading axis (``points * B``
    samples), as a user would do to keep it fast.

    Args:
        f: batched function of (N,) times (samples independent).
        t: (B,) times.
        order: highest derivative.
        step: stencil spacing (same units as ``t``).
        points: stencil size, odd; default ``order + 1`` rounded up to odd, plus 2.

    Returns:
        ``order + 1`` tensors shaped like ``f(t)``.
    """
    if points is None:
        points = order + 3 - (order % 2)
    half = points // 2
    offsets = torch.arange(-half, half + 1, dtype=t.dtype, device=t.device) * step
    ts = (t.reshape(1, -1) + offsets.reshape(-1, 1)).reshape(-1)
    y = f(ts)
    y = y.reshape((points, t.numel()) + tuple(y.shape[1:]))
    out = [y[half]]
    for j in range(1, order + 1):
        w = torch.tensor(central_weights(j, points), dtype=y.dtype, device=y.device)
        out.append(torch.tensordot(w, y, dims=1) / step**j)
    return out
