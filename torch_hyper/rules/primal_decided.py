"""Ops decided on the primal: selections (where, max/min, relu, clamp) and comparisons.

A selection picks whole series, so its derivatives are those of the chosen operand. NaN follows
torch: ``maximum``/``minimum``/``relu``/``clamp`` propagate a NaN primal (the NaN operand is the
one chosen), ``fmax``/``fmin`` ignore it (the other operand is chosen).

At a tie (equal primals) the function has a kink; the series is then what nested
``torch.func.jvp`` through torch's own op gives, torch's convention for each op:
``maximum``/``minimum`` average the two series, ``fmax`` takes the second operand's, ``fmin``
the first's, ``relu`` at 0 gives 0; ``clamp`` with one tensor bound takes the bound's, with a
number bound or two bounds the input's, and where ``min > max`` it is ``max``.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from typing import Any, cast

import torch
from torch import Tensor

from .._series import _concrete
from .._tensor import HyperTensor, implements
from ._common import align, is_hyper, ops, pair, primal_of, wrap


def select(cond: Tensor, a: Any, b: Any) -> HyperTensor:
    """Series ``where(cond, a, b)`` with a plain boolean ``cond`` (broadcasting)."""
    ca, cb, _ = pair(a, b)
    nd = max(ca.ndim - 1, cond.ndim)
    return wrap(torch.where(cond, align(ca, nd), align(cb, nd)))


def _nan(x: Any) -> Tensor:
    return torch.isnan(torch.as_tensor(primal_of(x)))


@implements(torch.where)
def where(condition: Any, input: Any = None, other: Any = None) -> HyperTensor:
    """``where`` with a plain boolean condition (torch rejects any other dtype)."""
    if input is None or other is None:
        raise NotImplementedError(
            "torch_hyper: torch.where(condition) (the nonzero form) has no hypercomplex rule; "
            "use torch.where(x.primal) for the indices"
        )
    if not isinstance(condition, Tensor):
        raise TypeError(
            f"where(): argument 'condition' must be a Tensor, not {type(condition).__name__}"
        )
    if is_hyper(condition) or condition.dtype != torch.bool:
        raise RuntimeError(
            "where expected condition to be a boolean tensor, but got a tensor with dtype "
            f"{condition.dtype}"
        )
    return select(condition, input, other)


@implements(Tensor.where)
def where_method(input: Any, condition: Any, other: Any) -> HyperTensor:
    """``x.where(condition, y)`` is ``torch.where(condition, x, y)``."""
    return where(condition, input, other)


def _tie_average(a: Any, b: Any, chosen: HyperTensor) -> HyperTensor:
    """``chosen`` with its coefficients 1..K replaced by the mean of ``a``'s and ``b``'s where
    the primals tie (torch's maximum/minimum convention; the primal stays the tied value)."""
    pa, pb = primal_of(a), primal_of(b)
    tie = torch.as_tensor(pa == pb)
    if _concrete(tie) and not bool(tie.any()):  # eager, no tie: the choice stands
        return chosen
    ca, cb, _ = pair(a, b)
    c = chosen._coeffs
    nd = max(c.ndim - 1, tie.ndim)
    mean = align(ca, nd)[1:] * 0.5 + align(cb, nd)[1:] * 0.5
    c = align(c, nd)
    return wrap(torch.cat([c[:1], torch.where(tie, mean, c[1:])], 0))


def _extremum(
    name: str, keep_a: Callable[[Any, Any], Any], nan_from_a: bool, average: bool
) -> Callable:
    """The rule of ``name``: ``a`` where ``keep_a(primal a, primal b)`` or where the NaN-deciding
    input (``a`` for maximum/minimum, which propagate NaN; ``b`` for fmax/fmin, which ignore
    it) is NaN, else ``b``: the whole series follows the primal's choice; with ``average``, the
    mean of both series at ties (``keep_a`` then strict)."""

    @implements(*ops(name))
    def rule(a: Any, b: Any) -> HyperTensor:
        pa, pb = primal_of(a), primal_of(b)
        out = select(torch.as_tensor(keep_a(pa, pb)) | _nan(a if nan_from_a else b), a, b)
        return _tie_average(a, b, out) if average else out

    rule.__name__ = rule.__qualname__ = name
    return rule


maximum = _extremum("maximum", operator.gt, True, average=True)
minimum = _extremum("minimum", operator.lt, True, average=True)
fmax = _extremum("fmax", operator.gt, False, average=False)
fmin = _extremum("fmin", operator.le, False, average=False)


@implements(*ops("relu"), torch.nn.functional.relu)
def relu(a: HyperTensor, inplace: bool = False) -> HyperTensor:
    if inplace:
        raise NotImplementedError("torch_hyper: relu(inplace=True); use relu(x)")
    return select((a.primal > 0) | torch.isnan(a.primal), a, 0.0)


@implements(*ops("clamp"), *ops("clip"))
def clamp(a: Any, min: Any = None, max: Any = None) -> HyperTensor:
    if not is_hyper(a):
        raise NotImplementedError(
            "torch_hyper: clamp of a plain tensor with hyper bounds has no rule; "
            "use torch.maximum/torch.minimum"
        )
    if min is None and max is None:
        raise RuntimeError("torch.clamp: At least one of 'min' or 'max' must not be None")
    x, lo, hi = a.primal, _bound(min), _bound(max)
    keep = ~torch.isnan(x)  # a NaN input stays NaN
    # torch's precedence: a NaN bound, then min > max (gives max), then x below min or above max
    if lo is not None and hi is not None:
        to_lo = keep & (torch.isnan(lo) | (~torch.isnan(hi) & ~(lo > hi) & (x < lo)))
        to_hi = keep & ~to_lo & (torch.isnan(hi) | (lo > hi) | (x > hi))
        return select(to_hi, max, select(to_lo, min, a))
    # one bound: a tensor bound wins its ties, a number bound loses them
    if lo is not None:
        past = x <= lo if isinstance(min, Tensor) else x < lo
        return select(keep & (torch.isnan(lo) | past), min, a)
    top = cast(Tensor, hi)  # min is None here, so max is not (checked above)
    past = x >= top if isinstance(max, Tensor) else x > top
    return select(keep & (torch.isnan(top) | past), max, a)


def _bound(b: Any) -> Tensor | None:
    """A clamp bound's primal as a tensor (None stays None)."""
    return None if b is None else torch.as_tensor(primal_of(b))


def _compare(real: Callable[..., Tensor]) -> Callable[..., Tensor]:
    return lambda a, b: real(primal_of(a), primal_of(b))


for _n in ["lt", "le", "gt", "ge", "eq", "ne"]:
    implements(*ops(_n, dunder=True))(_compare(getattr(torch, _n)))
for _n, _alias in [
    ("lt", "less"),
    ("le", "less_equal"),
    ("gt", "greater"),
    ("ge", "greater_equal"),
    ("ne", "not_equal"),
]:
    implements(*ops(_alias))(_compare(getattr(torch, _n)))


@implements(Tensor.__bool__)
def to_bool(a: HyperTensor) -> bool:
    return bool(a.primal)


@implements(*ops("isnan"), *ops("isinf"), *ops("isfinite"))
def not_defined_elementwise(a: HyperTensor) -> Tensor:
    raise NotImplementedError(
        "torch_hyper: isnan/isinf/isfinite on a HyperTensor is ambiguous; apply it to "
        "x.primal or x.coeffs explicitly"
    )


@implements(
    Tensor.item,
    Tensor.tolist,
    Tensor.numpy,
    Tensor.__float__,
    Tensor.__int__,
    Tensor.__index__,
    Tensor.__array__,
)
def to_python(a: HyperTensor, *args: Any, **kwargs: Any) -> Any:
    raise NotImplementedError(
        "torch_hyper: converting a HyperTensor to a Python or NumPy value would drop its "
        "derivatives; use x.primal, x.coeffs or x.derivatives() explicitly"
    )
