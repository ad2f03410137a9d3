"""Indexing: ``x[idx]`` (every coefficient indexed alike), ``x[idx] = v`` and ``x.copy_(v)``.

Basic indices (ints, slices, ``...``, ``None``) index the coefficient stack directly behind its
order axis and give views. Advanced indices (tensors, lists of ints) that form one run (only
ints between them) do the same: torch keeps their result dimensions where the run is, behind
the order axis. Separated advanced indices (and Python bools) go slice by slice: torch moves
their dimensions to the front, which would otherwise carry the order axis along.

One op on the whole stack, not one per coefficient, wherever it can: the backward of an op on
a slice of a tensor writes a gradient of the whole tensor (zero-filled for a read, a clone for
an in-place write), so a per-coefficient loop costs K+1 whole-stack passes in the backward
where one suffices (pk's FK, which writes its frame buffer level by level and reads the
parents' rows back, paid that per level and per coefficient: time per sample grew with B).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from .._tensor import HyperTensor, implements
from ._common import align, common_order, is_hyper, plain, wrap


def _index(idx: Any) -> tuple[tuple, bool]:
    """(index tuple, whether ``(slice(None),) + ix`` indexes the stack as ``ix`` indexes each
    coefficient) for a logical index."""
    idx = idx if isinstance(idx, tuple) else (idx,)
    advanced = []
    for k, i in enumerate(idx):
        if is_hyper(i):
            raise TypeError("torch_hyper: a HyperTensor cannot be used as an index")
        if isinstance(i, bool) or not (i is None or i is Ellipsis or isinstance(i, (int, slice))):
            advanced.append(k)
    if not advanced:  # basic
        return idx, True
    # One run of tensors or flat lists of Python ints (torch treats a list holding tensors,
    # slices or lists as a tuple of indices), with only ints (selections) inside the run.
    run = idx[advanced[0] : advanced[-1] + 1]
    stacked = all(
        (isinstance(i, int) and not isinstance(i, bool))
        or isinstance(i, Tensor)
        or (isinstance(i, list) and all(type(e) is int for e in i))
        for i in run
    )
    return idx, stacked


@implements(Tensor.__getitem__)
def getitem(a: HyperTensor, idx: Any) -> HyperTensor:
    ix, stacked = _index(idx)
    if stacked:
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
    ix, stacked = _index(idx)
    c = a._coeffs
    if is_hyper(value):
        common_order(a, value)
        p = value._coeffs[0]
    else:
        p = plain(value, c)
    # The primal first: torch's own checks (shapes, dtypes, overlapping memory, a leaf that
    # requires grad) on the logical tensors, before anything is written. The stacks' order
    # axis would defeat its overlap check (x[1:] = x[:-1] silently smeared one value). Off the
    # autograd graph where autograd would take the write (the write below covers the same
    # elements again, on the graph): its backward would clone the whole stack's gradient.
    if c.requires_grad and (c.grad_fn is None or c._base is not None):
        c[0][ix] = p  # a leaf or a view: autograd may refuse the write, with its own error
    else:
        with torch.no_grad():
            c[0][ix] = p
    if is_hyper(value):
        v = value._coeffs
    else:
        # a constant series: the value in coefficient 0, zeros behind it
        v = torch.zeros((c.shape[0],) + tuple(p.shape), dtype=c.dtype, device=c.device)
        v[0] = p
    if not stacked:
        for j in range(c.shape[0]):  # the primal again, on the graph
            c[j][ix] = v[j]
        return
    target_ndim = _result_ndim(c[0], ix)
    while v.ndim - 1 > target_ndim and v.shape[1] == 1:
        v = v.squeeze(1)  # torch drops a value's leading singleton dims
    c[(slice(None),) + ix] = align(v, target_ndim)


def _result_ndim(c0: Tensor, ix: tuple) -> int:
    """``c0[ix].ndim`` for an index whose advanced indices form one run (nothing gathered).

    Ints select (a dimension less), ``None`` adds one, slices and ``...`` keep theirs; the
    advanced indices replace the dimensions they consume (a mask as many as it has, any other
    one) by the dimensions of their broadcast, where a mask, a Python bool and a list count as
    one-dimensional.
    """
    ndim, group = c0.ndim, 0
    for i in ix:
        if i is None:
            ndim += 1
        elif i is Ellipsis or isinstance(i, slice):
            continue
        elif isinstance(i, bool):
            group = max(group, 1)
        elif isinstance(i, int):
            ndim -= 1
        elif isinstance(i, Tensor) and i.dtype == torch.bool:
            ndim -= i.ndim
            group = max(group, 1)
        elif isinstance(i, Tensor):
            ndim -= 1
            group = max(group, i.ndim)
        else:  # a flat list of ints
            ndim -= 1
            group = max(group, 1)
    return ndim + group


@implements(Tensor.copy_)
def copy_(a: Any, src: Any, non_blocking: bool = False) -> Any:
    """``a.copy_(src)`` is ``a[...] = src`` (broadcast, cast to ``a``'s dtype; a plain ``src``
    is a constant series): what ``Module.load_state_dict`` does to a HyperTensor buffer."""
    setitem(a, Ellipsis, src)
    return a
