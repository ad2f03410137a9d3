"""Operand handling shared by the rule families: orders, alignment, plain operands, dims."""

from __future__ import annotations

import numbers
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._tensor import HyperTensor

__all__ = [
    "ops",
    "is_hyper",
    "wrap",
    "common_order",
    "align",
    "plain",
    "coeffs_of",
    "pair",
    "result_dtype",
    "as_dtype",
    "dim",
    "dims",
    "primal_of",
    "no_out",
]


def ops(name: str, *, torch_ns: bool = True, method: bool = True, dunder: bool = False) -> list:
    """The torch function objects that spell one op: ``torch.name``, ``Tensor.name``, dunder."""
    out = []
    if torch_ns and hasattr(torch, name):
        out.append(getattr(torch, name))
    if method and hasattr(Tensor, name):
        out.append(getattr(Tensor, name))
    if dunder:
        out.append(getattr(Tensor, f"__{name}__"))
    return out


def is_hyper(x: Any) -> bool:
    return isinstance(x, HyperTensor)


def wrap(c: Tensor) -> HyperTensor:
    return HyperTensor(c)


def common_order(*xs: Any) -> int:
    """The one order shared by the hyper operands; ValueError naming both if they differ."""
    order = None
    for x in xs:
        if isinstance(x, HyperTensor):
            if order is None:
                order = x.order
            elif x.order != order:
                raise ValueError(
                    f"torch_hyper: cannot mix HyperTensors of order {order} and order {x.order}; "
                    "truncate the higher one with .truncate(order) first"
                )
    if order is None:
        raise TypeError("no HyperTensor operand")
    return order


def align(c: Tensor, ndim: int) -> Tensor:
    """Pad a coefficient stack (K+1, *s) with singleton axes to logical ndim ``ndim``."""
    missing = ndim - (c.ndim - 1)
    if missing <= 0:
        return c
    return c.reshape((c.shape[0],) + (1,) * missing + tuple(c.shape[1:]))


def plain(x: Any, like: Tensor) -> Tensor:
    """A plain operand as a tensor (Python numbers keep the hyper operand's dtype)."""
    if isinstance(x, Tensor):
        return x
    if isinstance(x, bool):
        return torch.as_tensor(x, dtype=like.dtype, device=like.device)
    if isinstance(x, numbers.Real):
        return torch.as_tensor(x, dtype=like.dtype, device=like.device)
    raise TypeError(f"torch_hyper: unsupported operand type {type(x).__name__}")


def coeffs_of(x: Any, order: int, like: Tensor) -> Tensor:
    """Coefficients of any operand, a plain one becoming a constant series."""
    if isinstance(x, HyperTensor):
        if x.order != order:
            common_order(x, HyperTensor(like.new_zeros((order + 1,))))
        return x._coeffs
    return S.constant(plain(x, like).to(like.device), order)


def result_dtype(a: Any, b: Any) -> torch.dtype:
    """torch's result dtype of a binary op: ``torch.result_type`` of the primals as given.

    Decided on the primals, not the stacks: the order axis makes a 0-d operand dimensioned,
    which would change torch's promotion (a 0-d tensor does not promote a dimensioned one).
    """
    # the common cases without building primals: a HyperTensor is real floating, so operands
    # of its dtype, and Python real numbers (which never promote a floating tensor), keep it
    da = _dtype_of(a)
    db = _dtype_of(b)
    if da is not None and (db == da or (db is None and isinstance(b, numbers.Real))):
        return da
    if db is not None and da is None and isinstance(a, numbers.Real):
        return db
    dt = torch.result_type(primal_of(a), primal_of(b))
    if dt.is_complex:  # not TypeError: a dunder would turn that into NotImplemented
        raise NotImplementedError(
            f"torch_hyper: complex HyperTensors are not supported (this op would promote to {dt})"
        )
    return dt


def _dtype_of(x: Any) -> torch.dtype | None:
    # a HyperTensor's own dtype attribute goes through __torch_function__ (microseconds)
    if isinstance(x, HyperTensor):
        return x._coeffs.dtype
    return x.dtype if isinstance(x, Tensor) else None


def as_dtype(x: Tensor, dt: torch.dtype) -> Tensor:
    """``x`` in dtype ``dt`` (itself when it has it: ``Tensor.to`` costs a dispatch)."""
    return x if x.dtype == dt else x.to(dt)


def pair(a: Any, b: Any) -> tuple[Tensor, Tensor, int]:
    """Two operands as aligned coefficient stacks of one order, cast to torch's result dtype."""
    order = common_order(a, b)
    like = a._coeffs if is_hyper(a) else b._coeffs
    dt = result_dtype(a, b)
    ca, cb = as_dtype(coeffs_of(a, order, like), dt), as_dtype(coeffs_of(b, order, like), dt)
    nd = max(ca.ndim, cb.ndim) - 1
    return align(ca, nd), align(cb, nd), order


def dim(d: int, ndim: int) -> int:
    """Logical dim -> dim of the coefficient stack (torch's range check and message)."""
    if isinstance(d, bool) or not isinstance(d, int):
        raise TypeError(f"dim must be an int, got {type(d).__name__}")
    lo, hi = -max(ndim, 1), max(ndim, 1) - 1
    if not lo <= d <= hi:
        raise IndexError(
            f"Dimension out of range (expected to be in range of [{lo}, {hi}], but got {d})"
        )
    return d % max(ndim, 1) + 1


def dims(ds: Any, ndim: int) -> Any:
    if ds is None:
        return tuple(range(1, ndim + 1))
    if isinstance(ds, int):
        return dim(ds, ndim)
    return tuple(dim(d, ndim) for d in ds)


def primal_of(x: Any) -> Any:
    return x.primal if is_hyper(x) else x


def no_out(name: str, kwargs: dict[str, Any]) -> None:
    """Refuse ``out=``: a rule computes a new series; writing a plain buffer would drop it."""
    if kwargs.get("out") is not None:
        raise NotImplementedError(
            f"torch_hyper: {name}(..., out=...) is not supported on HyperTensors; use the "
            "returned value (or assign it into a hyper buffer with buf[...] = result)"
        )
    kwargs.pop("out", None)


Rule = Callable[..., Any]
