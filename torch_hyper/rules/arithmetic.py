"""Ring arithmetic: +, -, *, /, reciprocal, square, powers, and their in-place forms."""

from __future__ import annotations

import numbers
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import align, is_hyper, ops, pair, plain, wrap


@implements(*ops("add", dunder=True), Tensor.__radd__)
def add(a: Any, b: Any, *, alpha: Any = 1) -> HyperTensor:
    if alpha != 1:
        b = b * alpha
    if is_hyper(a) and is_hyper(b):
        ca, cb, _ = pair(a, b)
        return wrap(ca + cb)
    h, p = (a, b) if is_hyper(a) else (b, a)
    c = h._coeffs
    p = plain(p, c)
    c = align(c, p.ndim)
    head = c[0] + p
    tail = torch.broadcast_to(c[1:], (c.shape[0] - 1,) + head.shape).to(head.dtype)
    return wrap(torch.cat([head.unsqueeze(0), tail], 0))


@implements(*ops("sub", dunder=True), torch.subtract, Tensor.subtract)
def sub(a: Any, b: Any, *, alpha: Any = 1) -> HyperTensor:
    return add(a, -b if alpha == 1 else -(b * alpha))


@implements(Tensor.__rsub__, torch.rsub)
def rsub(a: Any, b: Any, *, alpha: Any = 1) -> HyperTensor:
    return add(-a if alpha == 1 else -(a * alpha), b)


@implements(*ops("neg", dunder=True), torch.negative, Tensor.negative)
def neg(a: HyperTensor) -> HyperTensor:
    return wrap(-a._coeffs)


@implements(Tensor.__pos__, torch.positive, Tensor.positive)
def pos(a: HyperTensor) -> HyperTensor:
    return a


@implements(*ops("mul", dunder=True), Tensor.__rmul__, torch.multiply, Tensor.multiply)
def mul(a: Any, b: Any) -> HyperTensor:
    if is_hyper(a) and is_hyper(b):
        ca, cb, _ = pair(a, b)
        return wrap(S.mul(ca, cb))
    h, p = (a, b) if is_hyper(a) else (b, a)
    p = plain(p, h._coeffs)
    return wrap(align(h._coeffs, p.ndim) * p)


@implements(
    *ops("div", dunder=False),
    Tensor.__truediv__,
    torch.true_divide,
    Tensor.true_divide,
    torch.divide,
    Tensor.divide,
)
def div(a: Any, b: Any, *, rounding_mode: Any = None) -> HyperTensor:
    if rounding_mode is not None:
        raise NotImplementedError(
            f"torch_hyper: division with rounding_mode={rounding_mode!r} is piecewise constant "
            "and has no hypercomplex rule"
        )
    if is_hyper(b):
        if is_hyper(a):
            ca, cb, _ = pair(a, b)
            return wrap(S.div(ca, cb))
        return mul(a, reciprocal(b))
    p = plain(b, a._coeffs)
    return wrap(align(a._coeffs, p.ndim) / p)


@implements(Tensor.__rtruediv__, *([Tensor.__rdiv__] if hasattr(Tensor, "__rdiv__") else []))
def rdiv(a: HyperTensor, b: Any) -> HyperTensor:
    return div(b, a)


@implements(*ops("reciprocal"))
def reciprocal(a: HyperTensor) -> HyperTensor:
    return wrap(S.reciprocal(a._coeffs))


@implements(*ops("square"))
def square(a: HyperTensor) -> HyperTensor:
    return wrap(S.mul(a._coeffs, a._coeffs))


def _exp_log_pow(a: Any, b: HyperTensor) -> HyperTensor:
    """``a ** b`` for a hyper exponent: ``exp(b log a)``, primal by ``torch.pow``.

    The derivative along the exponent is ``a^b log a``: NaN for a negative base, exactly what
    torch's own derivative gives; the value itself is torch's (``(-2) ** 2 = 4``).
    """
    ca = a._coeffs if is_hyper(a) else None
    la = S.log(ca) if ca is not None else None
    if la is None:
        pa = plain(a, b._coeffs)
        la = S.constant(torch.log(pa).to(b.dtype), b.order)
        p0 = torch.pow(pa, b.primal)
    else:
        p0 = torch.pow(a.primal, b.primal)
    cb, cl, _ = pair(b, wrap(la))
    out = S.exp(S.mul(cb, cl))
    return wrap(torch.cat([p0.expand(out.shape[1:]).unsqueeze(0), out[1:]], 0))


@implements(*ops("pow", dunder=True))
def pow_(a: Any, b: Any) -> HyperTensor:
    if is_hyper(b):
        return _exp_log_pow(a, b)
    if isinstance(b, Tensor):
        if b.ndim == 0 and not b.requires_grad:
            b = b.item()
        else:
            dt = torch.result_type(a.primal, b)
            c = a._coeffs.to(dt)
            nd = max(c.ndim - 1, b.ndim)
            return wrap(S.pow_tensor(align(c, nd), b.to(dt)))
    if isinstance(b, bool):
        b = int(b)
    if isinstance(b, numbers.Integral) or (isinstance(b, float) and b.is_integer() and abs(b) < 64):
        return wrap(S.pow_int(a._coeffs, int(b)))
    if isinstance(b, numbers.Real):
        return wrap(S.pow_scalar(a._coeffs, float(b)))
    raise TypeError(f"torch_hyper: unsupported exponent type {type(b).__name__}")


@implements(*ops("float_power"))
def float_power(a: Any, b: Any) -> HyperTensor:
    """torch.float_power computes in double precision: so does the series."""

    def up(x: Any) -> Any:
        if is_hyper(x):
            return wrap(x._coeffs.to(torch.float64))
        return x.to(torch.float64) if isinstance(x, Tensor) else x

    return pow_(up(a), up(b))


@implements(Tensor.__rpow__)
def rpow(a: HyperTensor, b: Any) -> HyperTensor:
    return pow_(b, a)


def _inplace(op: Callable[..., HyperTensor]) -> Callable[..., HyperTensor]:
    """In-place arithmetic: compute out of place, write the coefficients back (keeps views)."""

    def impl(self: Any, other: Any, **kw: Any) -> HyperTensor:
        if not is_hyper(self):
            raise TypeError(
                "torch_hyper: cannot update a plain tensor in place with a HyperTensor; "
                "create it as a HyperTensor (e.g. under torch_hyper.lift(order))"
            )
        out = op(self, other, **kw)
        if out.shape != self.shape:
            raise RuntimeError(
                f"in-place result of shape {tuple(out.shape)} does not fit {tuple(self.shape)}"
            )
        self._coeffs.copy_(out._coeffs)
        return self

    return impl


for _n, _f in [("add", add), ("sub", sub), ("mul", mul), ("div", div)]:
    implements(getattr(Tensor, f"{_n}_"), getattr(Tensor, f"__i{_n}__"))(_inplace(_f))
implements(Tensor.__itruediv__)(_inplace(div))
