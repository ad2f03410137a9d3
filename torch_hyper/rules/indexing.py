"""Indexing: ``x[idx]`` (a view of every coefficient) and ``x[idx] = v`` (writes every one)."""

from __future__ import annotations

from typing import Any

from torch import Tensor

from .._tensor import HyperTensor, implements
from ._common import align, common_order, is_hyper, plain, wrap


def _index(idx: Any) -> tuple:
    idx = idx if isinstance(idx, tuple) else (idx,)
    for i in idx:
        if is_hyper(i):
            raise TypeError("torch_hyper: a HyperTensor cannot be used as an index")
    return (slice(None),) + idx


@implements(Tensor.__getitem__)
def getitem(a: HyperTensor, idx: Any) -> HyperTensor:
    ix = _index(idx)
    a.primal[ix[1:]]  # torch's index checks, with torch's messages
    return wrap(a._coeffs[ix])


@implements(Tensor.__setitem__)
def setitem(a: Any, idx: Any, value: Any) -> None:
    if not is_hyper(a):
        raise TypeError(
            "torch_hyper: cannot write a HyperTensor into a plain tensor (its derivatives "
            "would be lost); create the buffer as a HyperTensor, e.g. under "
            "`with torch_hyper.lift(order):`"
        )
    ix = _index(idx)
    if is_hyper(value):
        common_order(a, value)
        target_ndim = a._coeffs[0][ix[1:]].ndim
        a._coeffs[ix] = align(value._coeffs, target_ndim)
    else:
        v = plain(value, a._coeffs)
        a._coeffs[0][ix[1:]] = v
        a._coeffs[1:][ix] = 0
