"""Ops decided on the primal: selections (where, maximum/minimum, relu, clamp), selections along
dims (max/min, amax/amin, argmax/argmin, sort/argsort/msort, topk, median, kthvalue,
cummax/cummin) and comparisons.

A selection picks whole series, so its derivatives are those of the chosen operand. NaN follows
torch's value and its forward-mode rule (nested ``torch.func.jvp``): ``maximum``/``minimum``
give NaN with the second operand's series, ``relu`` the input's, ``clamp`` the series its
``clamp_jvp`` picks (see :func:`clamp`); ``fmax``/``fmin`` ignore a NaN (the other operand is
chosen).

At a tie (equal primals) the function has a kink; the series is then what nested
``torch.func.jvp`` through torch's own op gives, torch's convention for each op:
``maximum``/``minimum`` average the two series, ``fmax`` takes the second operand's, ``fmin``
the first's, ``relu`` at 0 gives 0; ``clamp`` with one tensor bound takes the bound's, with a
number bound or two bounds the input's, and where ``min > max`` it is ``max``.

Along dims, torch runs on the primal (argument checks, errors, NaN as the largest, its
tie-breaking) and the series follows: ops that return indices (max/min/median with a dim,
kthvalue, sort, msort, topk, cummax/cummin) gather the series at them; amax/amin and the full
max()/min()/median() give the mean of the series of all entries equal to the value (nested jvp
shows both). Where that value is NaN, the NaN entries' series are averaged (nested jvp gives
NaN derivatives there, a 0/0; see :func:`_evenly`). Integer outputs are torch's on the primal.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import Any, cast

import torch
from torch import Tensor

from .. import _series as S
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
    """The rule of ``name``: ``a``'s series where ``keep_a(primal a, primal b)``, else ``b``'s.

    ``maximum``/``minimum`` (``nan_from_a``) take torch's value, NaN where either primal is NaN,
    and there ``b``'s series (NaN compares false: torch's forward rule ``b' + [a > b] (a' - b')``
    and nested jvp give ``b``'s derivatives at every order; torch's backward passes the gradient
    to both operands there, a first derivative ``a' + b'`` that is neither's). ``fmax``/``fmin``
    take the series of the operand that is not NaN (``keep_a`` or ``b`` NaN). With ``average``,
    the mean of both series at ties (``keep_a`` then strict)."""

    @implements(*ops(name))
    def rule(a: Any, b: Any) -> HyperTensor:
        pa, pb = primal_of(a), primal_of(b)
        if nan_from_a:
            keep = torch.as_tensor(keep_a(pa, pb))
            out = _select_rows(keep | _nan(a), keep, a, b)
        else:
            out = select(torch.as_tensor(keep_a(pa, pb)) | _nan(b), a, b)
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
    """``clamp`` with torch's value and torch's forward-mode series (nested ``torch.func.jvp``).

    Tensor bounds (torch's ``clamp.Tensor``, whose ``clamp_jvp`` decides on the primals): with
    both, ``max`` where ``min > max``, else ``min`` where ``x < min``, ``max`` where ``x > max``,
    the input elsewhere; with one, the input where ``x > min`` (``x < max``), the bound
    elsewhere. Number bounds (``clamp.Scalar``, a 0-d tensor mixed with a number included): the
    input where ``min <= x <= max``, a constant elsewhere. A NaN input thus takes the bound's
    series with one tensor bound, the input's with two, and is a constant with number bounds
    (torch's backward gives 0 at a NaN input in every case: it masks ``min <= x <= max``).
    """
    if not is_hyper(a):
        raise NotImplementedError(
            "torch_hyper: clamp of a plain tensor with hyper bounds has no rule; "
            "use torch.maximum/torch.minimum"
        )
    if min is None and max is None:
        raise RuntimeError("torch.clamp: At least one of 'min' or 'max' must not be None")
    x, lo, hi = a.primal, _bound(min), _bound(max)
    given = [b for b in (min, max) if b is not None]
    if all(isinstance(b, Tensor) for b in given) or any(is_hyper(b) for b in given):
        if lo is not None and hi is not None:
            out = select(lo > hi, max, select(x < lo, min, select(x > hi, max, a)))
            # torch's value (a NaN bound gives NaN, which the selection does not)
            return _with_primal(out, torch.clamp(x, _value(min), _value(max)))
        keep = x > lo if lo is not None else x < cast(Tensor, hi)
        return _select_rows(keep | torch.isnan(x), keep, a, min if lo is not None else max)
    if lo is None or hi is None:  # one number: outside, the constant bound
        inside = x >= lo if lo is not None else x <= cast(Tensor, hi)
        bound = torch.zeros(a.order + 1, dtype=a.dtype, device=x.device)
        bound[0] = min if min is not None else max
        const = wrap(bound.reshape((-1,) + (1,) * x.ndim))
    else:
        inside = (x >= lo) & (x <= hi)
        p0 = torch.clamp(x, min, max)  # torch's value (min > max gives max) and checks
        const = wrap(S.constant(p0.to(a.dtype), a.order))
    return _select_rows(inside | torch.isnan(x), inside, a, const)


def _select_rows(first: Tensor, rest: Tensor, a: Any, b: Any) -> HyperTensor:
    """``where`` on the series with the condition ``first`` for coefficient 0 and ``rest`` for
    the others (a boolean stack: cheaper than selecting twice and concatenating)."""
    ca, cb, order = pair(a, b)
    first, rest = torch.broadcast_tensors(first, rest)
    cond = torch.cat([first.unsqueeze(0), rest.unsqueeze(0).expand((order,) + rest.shape)], 0)
    nd = max(ca.ndim - 1, cb.ndim - 1, rest.ndim)
    return wrap(torch.where(align(cond, nd), align(ca, nd), align(cb, nd)))


def _with_primal(out: HyperTensor, p0: Tensor) -> HyperTensor:
    """``out`` with coefficient 0 replaced by ``p0`` (torch's value)."""
    c = out._coeffs
    return wrap(torch.cat([p0.to(c.dtype).expand(c.shape[1:]).unsqueeze(0), c[1:]], 0))


def _value(b: Any) -> Any:
    """A clamp bound as torch's op takes it: numbers stay numbers, hyper bounds their primal."""
    return primal_of(b) if is_hyper(b) else b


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


# ------------------------------------------------------------------ reductions that select
# torch runs on the primal (its argument checks, errors, NaN ordering and tie-breaking); the
# series follows. Two conventions, each what nested ``torch.func.jvp`` through torch's op gives:
# ops returning indices gather the series at those indices; amax/amin and the full reductions
# max()/min()/median() take the mean of the series of all entries equal to the value.


def _dim_arg(args: tuple, kwargs: dict[str, Any], pos: int, default: Any) -> Any:
    return args[pos] if len(args) > pos else kwargs.get("dim", default)


def _follow(a: HyperTensor, idx: Tensor, d: int, shape: torch.Size) -> HyperTensor:
    """The series of ``a`` at torch's indices ``idx`` along logical dim ``d``.

    Args:
        a: (*s) the input.
        idx: integer indices along ``d``, of ``a.ndim`` dims or (keepdim=False) one fewer.
        d: a dim torch accepted for ``a`` (negative allowed).
        shape: torch's shape of the values.

    Returns:
        (K+1, *shape) as a series: coefficient j of the selected entries' coefficient j.
    """
    c = a._coeffs
    if a.ndim == 0:  # a 0-d tensor: one entry, dim 0 or -1
        c, idx, d = c.reshape(-1, 1), idx.reshape(-1), 0
    else:
        d %= a.ndim
        if idx.ndim < a.ndim:
            idx = idx.unsqueeze(d)
    out = torch.take_along_dim(c, idx.unsqueeze(0), dim=d + 1)
    return wrap(out.reshape((c.shape[0],) + tuple(shape)))


def _with_values(r: Any, values: HyperTensor) -> Any:
    """torch's named tuple ``r`` (values, indices) with the series as its values."""
    return type(r)((values, r.indices))


def _evenly(
    a: HyperTensor, value: Tensor, dims: Any, pick: Callable[..., Any] | None = None
) -> HyperTensor:
    """Series of a reduction to ``value`` (torch's result on the primal) over ``dims``.

    Coefficients 1..K are the mean of those of every entry equal to ``value`` (the
    ``evenly_read_jvp`` of torch's forward AD). Where ``value`` is NaN, the entries averaged are
    the NaN ones (nested jvp gives NaN there, the 0/0 of an empty tie mask; torch's backward
    of max()/min()/median(), ``evenly_distribute_backward``, distributes over the NaN entries,
    and so does this: the NaN entry is the one chosen, as in ``maximum``).

    Args:
        a: (*s) the input.
        value: the reduced primal, keepdim or not; it is coefficient 0 unless ``pick``.
        dims: int, sequence of ints (empty: all) or None (all), as torch accepted them.
        pick: torch.max or torch.min: coefficient 0 is then ``pick`` along the reduced dims
            flattened, the same value with a backward that gives no NaN (amax's is NaN for
            every entry of a slice with a NaN, whatever its cotangent).
    """
    c = a._coeffs
    if a.ndim == 0:
        return wrap(c.clone())
    if dims is None or (not isinstance(dims, int) and len(dims) == 0):
        dims = range(a.ndim)
    ld = sorted({d % a.ndim for d in ([dims] if isinstance(dims, int) else dims)})
    x = c[0]
    v = value.reshape([1 if i in ld else n for i, n in enumerate(a.shape)])
    tie = (x == v) | (torch.isnan(x) & torch.isnan(v))
    count = tie.sum(ld, keepdim=True)
    # where, not a product with the mask: an unselected inf/NaN coefficient must not leak in
    hi = torch.where(tie, c[1:] / count, 0.0).sum(tuple(d + 1 for d in ld))
    if pick is not None:
        keep = [i for i in range(a.ndim) if i not in ld]
        flat = x.permute(keep + ld).reshape(
            [a.shape[i] for i in keep] + [math.prod(a.shape[i] for i in ld)]
        )
        value = pick(flat, -1).values.reshape(value.shape)
    return wrap(torch.cat([value.unsqueeze(0), hi.reshape((c.shape[0] - 1,) + value.shape)]))


def _max_min(name: str, binary: Callable[[Any, Any], HyperTensor]) -> Callable:
    """``max``/``min``: ``(x)`` reduces all (mean at ties), ``(x, dim, keepdim)`` follows the
    index, ``(x, other)`` is ``maximum``/``minimum``."""
    real = getattr(torch, name)

    @implements(*ops(name))
    def rule(a: Any, *args: Any, **kwargs: Any) -> Any:
        if args and isinstance(args[0], Tensor):
            if len(args) > 1 or kwargs or not is_hyper(a):  # torch's checks on the primals
                real(primal_of(a), primal_of(args[0]), *args[1:], **kwargs)
            return binary(a, args[0])
        r = real(a.primal, *args, **kwargs)
        if isinstance(r, Tensor):
            return _evenly(a, r, None)
        return _with_values(
            r, _follow(a, r.indices, _dim_arg(args, kwargs, 0, None), r.values.shape)
        )

    rule.__name__ = rule.__qualname__ = name
    return rule


_max_min("max", maximum)
_max_min("min", minimum)


def _evenly_rule(name: str, pick: Callable[..., Any]) -> None:
    real = getattr(torch, name)

    @implements(*ops(name))
    def rule(a: HyperTensor, *args: Any, **kwargs: Any) -> HyperTensor:
        r = real(a.primal.detach(), *args, **kwargs)
        return _evenly(a, r, _dim_arg(args, kwargs, 0, ()), pick)

    rule.__name__ = rule.__qualname__ = name


_evenly_rule("amax", torch.max)
_evenly_rule("amin", torch.min)


@implements(*ops("median"))
def median(a: HyperTensor, *args: Any, **kwargs: Any) -> Any:
    """``median(x)`` (mean of the series equal to it) or ``median(x, dim)`` (follows the index)."""
    r = torch.median(a.primal, *args, **kwargs)
    if isinstance(r, Tensor):
        return _evenly(a, r, None)
    return _with_values(r, _follow(a, r.indices, _dim_arg(args, kwargs, 0, -1), r.values.shape))


def _indexed_rule(name: str, dim_pos: int, dim_default: Any) -> None:
    """An op returning (values, indices) along one dim: the values' series follow the indices."""
    real = getattr(torch, name)

    @implements(*ops(name))
    def rule(a: HyperTensor, *args: Any, **kwargs: Any) -> Any:
        r = real(a.primal, *args, **kwargs)
        d = _dim_arg(args, kwargs, dim_pos, dim_default)
        return _with_values(r, _follow(a, r.indices, d, r.values.shape))

    rule.__name__ = rule.__qualname__ = name


_indexed_rule("sort", 0, -1)
_indexed_rule("topk", 1, -1)
_indexed_rule("kthvalue", 1, -1)
_indexed_rule("cummax", 0, None)
_indexed_rule("cummin", 0, None)


@implements(*ops("msort"))
def msort(a: HyperTensor, *args: Any, **kwargs: Any) -> HyperTensor:
    """``msort(x)`` is ``sort(x, dim=0).values``."""
    if args or kwargs:
        torch.msort(a.primal, *args, **kwargs)  # torch's error
    r = torch.sort(a.primal, 0)
    return _follow(a, r.indices, 0, r.values.shape)


def _index_only(real: Callable[..., Tensor]) -> Callable[..., Tensor]:
    return lambda a, *args, **kwargs: real(primal_of(a), *args, **kwargs)


for _n in ["argmax", "argmin", "argsort"]:
    implements(*ops(_n))(_index_only(getattr(torch, _n)))
