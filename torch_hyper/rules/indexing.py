"""Indexing: ``x[idx]`` (every coefficient indexed alike), ``x[idx] = v`` and ``x.copy_(v)``.

Basic indices (ints, slices, ``...``, ``None``) index the coefficient stack directly behind its
order axis and give views. Advanced indices (tensors, lists, bools) go slice by slice: torch
moves the dimensions of separated advanced indices to the front, which would otherwise carry
the order axis along.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from .._tensor import HyperTensor, implements
from ._common import align, common_order, is_hyper, plain, wrap


def _index(idx: Any) -> tuple[tuple, bool]:
    """(index tuple, whether it is basic) for a logical index."""
    idx = idx if isinstance(idx, tuple) else (idx,)
    basic = True
    for i in idx:
        if is_hyper(i):
            raise TypeError("torch_hyper: a HyperTensor cannot be used as an index")
        if isinstance(i, bool) or not (i is None or i is Ellipsis or isinstance(i, (int, slice))):
            basic = False
    return idx, basic


@implements(Tensor.__getitem__)
def getitem(a: HyperTensor, idx: Any) -> HyperTensor:
    ix, basic = _index(idx)
    if basic:
        return wrap(a._coeffs[(slice(None),) + ix])
    return wrap(torch.stack([c[ix] for c in a._coeffs.unbind(0)], 0))


@implements(Tensor.__setitem__)
def setitem(a: Any, idx: Any, value: Any) -> None:
    if not is_hyper(a):
        raise TypeError(
            "torch_hyper: cannot write a HyperTensor into a plain tensor (its derivatives "
            "would be lost); create the buffer as a HyperTensor, e.g. under "
            "`with torch_hyper.lift(order):`"
        )
    ix, basic = _index(idx)
    c = a._coeffs
    if is_hyper(value):
        common_order(a, value)
        v = value._coeffs
        # The primal first: torch's own checks (shapes, overlapping memory) on the logical
        # tensors, before anything is written. The stacks' order axis would defeat its overlap
        # check (x[1:] = x[:-1] silently smeared one value).
        c[0][ix] = v[0]
        if basic:
            target_ndim = c[0][ix].ndim
            while v.ndim - 1 > target_ndim and v.shape[1] == 1:
                v = v.squeeze(1)  # torch drops a value's leading singleton dims
            c[(slice(1, None),) + ix] = align(v, target_ndim)[1:]
        else:
            for j in range(1, c.shape[0]):
                c[j][ix] = v[j]
    else:
        v = plain(value, c)
        c[0][ix] = v
        if basic:
            c[(slice(1, None),) + ix] = 0
        else:
            for j in range(1, c.shape[0]):
                c[j][ix] = 0


@implements(Tensor.copy_)
def copy_(a: Any, src: Any, non_blocking: bool = False) -> Any:
    """``a.copy_(src)`` is ``a[...] = src`` (broadcast, cast to ``a``'s dtype; a plain ``src``
    is a constant series): what ``Module.load_state_dict`` does to a HyperTensor buffer."""
    setitem(a, Ellipsis, src)
    return a
