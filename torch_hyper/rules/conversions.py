"""dtype/device conversions, autograd flags and factories (``*_like``, ``new_*``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import is_hyper, ops, wrap
from .structural import per_slice


def _floating(c: Tensor, call: str) -> HyperTensor:
    if not (c.is_floating_point() or c.is_complex()):
        raise NotImplementedError(
            f"torch_hyper: {call} to {c.dtype} would truncate the series' coefficients; "
            "convert x.primal (or x.coeffs) instead"
        )
    return wrap(c)


@implements(*ops("detach"))
def detach(a: HyperTensor) -> HyperTensor:
    return wrap(a._coeffs.detach())


_to_per_slice = per_slice(Tensor.to)


@implements(Tensor.to)
def to(a: Any, *args: Any, **kwargs: Any) -> Any:
    if not is_hyper(a):  # plain.to(hyper): the hyper operand only gives dtype and device
        args = tuple(x._coeffs[0] if is_hyper(x) else x for x in args)
        return a.to(*args, **kwargs)
    if kwargs.get("memory_format") is not None:
        return _to_per_slice(a, *args, **kwargs)  # a layout of the logical shape
    args = tuple(x._coeffs[0] if is_hyper(x) else x for x in args)
    return _floating(a._coeffs.to(*args, **kwargs), "Tensor.to")


@implements(Tensor.type_as)
def type_as(a: Any, other: Tensor) -> Any:
    if not is_hyper(a):  # e.g. pk's `(denom == 0).type_as(denom)`: a plain constant
        return a.to(other.dtype)
    return _floating(a._coeffs.to(other.dtype), "Tensor.type_as")


def _convert(name: str) -> Any:
    slow = per_slice(getattr(Tensor, name))

    def impl(a: HyperTensor, *args: Any, **kw: Any) -> HyperTensor:
        if kw.get("memory_format") is not None:
            return slow(a, *args, **kw)
        return wrap(getattr(a._coeffs, name)(*args, **kw))

    return impl


for _n in ["double", "float", "half", "bfloat16", "cpu"]:
    implements(getattr(Tensor, _n))(_convert(_n))


@implements(Tensor.requires_grad.__get__)  # type: ignore[attr-defined]
def requires_grad(a: HyperTensor) -> bool:
    return a._coeffs.requires_grad


@implements(Tensor.requires_grad_)
def requires_grad_(a: HyperTensor, requires_grad: bool = True) -> HyperTensor:
    a._coeffs.requires_grad_(requires_grad)
    return a


def _const_like(a: HyperTensor, value: Tensor) -> Any:
    if not (value.is_floating_point() or value.is_complex()):
        return value  # an integer/bool buffer stays plain
    return wrap(S.constant(value, a.order))


def _like(real: Callable[..., Tensor]) -> Callable[..., Any]:
    def impl(a: HyperTensor, *args: Any, **kwargs: Any) -> Any:
        return _const_like(a, real(a.primal, *args, **kwargs))

    return impl


_LIKE: list[Callable[..., Tensor]] = [torch.zeros_like, torch.ones_like, torch.full_like]
for _f in _LIKE:
    implements(_f)(_like(_f))
# empty_like's contents are unspecified: zeros keep the higher coefficients defined.
implements(torch.empty_like)(_like(torch.zeros_like))


def _new(kind: str) -> Callable[..., Any]:
    def impl(a: HyperTensor, *args: Any, **kwargs: Any) -> Any:
        return _const_like(a, getattr(a.primal, kind)(*args, **kwargs))

    return impl


for _n in ["new_zeros", "new_ones", "new_empty", "new_full", "new_tensor"]:
    implements(getattr(Tensor, _n))(_new(_n))
implements(Tensor.new_empty)(_new("new_zeros"))
