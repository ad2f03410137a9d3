"""Piecewise-constant ops: a constant series of the real result (derivative 0 almost everywhere)."""

from __future__ import annotations

import torch

from .. import _series as S
from .._tensor import implements
from ._common import ops, wrap


def zero_derivative(*names: str) -> None:
    for n in names:
        real = getattr(torch, n)
        special = [getattr(torch.special, n)] if hasattr(torch.special, n) else []
        implements(*ops(n), *special)(
            lambda a, *args, _real=real, **kw: wrap(
                S.constant(_real(a._coeffs[0], *args, **kw), a.order)
            )
        )


zero_derivative("sign", "floor", "ceil", "round", "trunc")
