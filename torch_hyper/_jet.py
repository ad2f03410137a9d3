"""``jet``: Taylor-mode propagation with the calling convention of ``jax.experimental.jet``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor

from . import _series as S
from ._tensor import HyperTensor

__all__ = ["jet"]


def jet(
    f: Callable[..., Any], primals: Sequence[Tensor], series: Sequence[Sequence[Tensor]]
) -> tuple[Any, Any]:
    """Taylor-mode propagation with the signature and convention of ``jax.experimental.jet``.

    ``series[i]`` lists the *derivatives* ``[x', x'', ..., x^(K)]`` of ``primals[i]`` along a
    curve (jet's convention, not the normalised coefficients). Returns ``(f(primals), terms)``
    where ``terms`` are the derivatives of the output along the same curve, with the output's
    structure (a tensor gives a list of K tensors; a tuple/list of tensors gives a tuple of lists).

    Args:
        f: function of len(primals) tensors, returning a tensor or a tuple/list of tensors.
        primals: tensors ``x_i`` (*shape_i).
        series: for each primal, K tensors of its shape.
    """
    if len(primals) != len(series):
        raise ValueError(f"jet: {len(primals)} primals but {len(series)} series")
    orders = {len(s) for s in series}
    if len(orders) != 1:
        raise ValueError(f"jet: every series needs the same number of terms, got {sorted(orders)}")
    order = orders.pop()
    S.check_order(order)
    args = []
    for p, s in zip(primals, series):
        p = torch.as_tensor(p)
        d = torch.stack([p] + [torch.as_tensor(x, dtype=p.dtype).expand(p.shape) for x in s], 0)
        args.append(HyperTensor.from_derivatives(d))
    out = f(*args)

    def split(y: Any) -> tuple[Tensor, list[Tensor]]:
        if isinstance(y, HyperTensor):
            d = y.derivatives()
            return d[0], list(d[1:])
        y = torch.as_tensor(y)
        return y, [torch.zeros_like(y) for _ in range(order)]

    if isinstance(out, (tuple, list)):
        parts = [split(y) for y in out]
        return type(out)(p for p, _ in parts), type(out)(s for _, s in parts)
    return split(out)
