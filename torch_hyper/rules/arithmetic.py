"""Ring arithmetic: +, -, *, /, reciprocal, square, powers, and their in-place forms."""

from __future__ import annotations

import numbers
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import align, as_dtype, is_hyper, ops, pair, plain, result_dtype, wrap


def _add_sub(a: Any, b: Any, alpha: Any, op: Callable[..., Tensor]) -> HyperTensor:
    """``op(a, b, alpha=alpha)`` (``torch.add`` or ``torch.sub``) on series.

    Both operands are promoted to torch's result dtype first (negating or scaling a uint8
    operand before promotion wraps around); the primal is torch's own op on the primals.
    """
    if is_hyper(a) and is_hyper(b):
        ca, cb, _ = pair(a, b)
        return wrap(op(ca, cb, alpha=alpha))
    dt = result_dtype(a, b)
    like = (a if is_hyper(a) else b)._coeffs
    ca = as_dtype(a._coeffs, dt) if is_hyper(a) else as_dtype(plain(a, like), dt)
    cb = as_dtype(b._coeffs, dt) if is_hyper(b) else as_dtype(plain(b, like), dt)
    head = op(ca[0] if is_hyper(a) else ca, cb[0] if is_hyper(b) else cb, alpha=alpha)
    if is_hyper(a):
        tail = ca[1:]
    else:  # the plain side has no higher coefficients: b's enter as op(0, b_j)
        s = alpha if op is torch.add else -alpha
        tail = cb[1:] if s == 1 else (-cb[1:] if s == -1 else cb[1:] * s)
    tail = torch.broadcast_to(align(tail, head.ndim), (tail.shape[0],) + head.shape)
    return wrap(torch.cat([head.unsqueeze(0), tail], 0))


@implements(*ops("add", dunder=True), Tensor.__radd__)
def add(a: Any, b: Any, *, alpha: Any = 1) -> HyperTensor:
    return _add_sub(a, b, alpha, torch.add)


@implements(*ops("sub", dunder=True), torch.subtract, Tensor.subtract)
def sub(a: Any, b: Any, *, alpha: Any = 1) -> HyperTensor:
    return _add_sub(a, b, alpha, torch.sub)


@implements(Tensor.__rsub__, torch.rsub)
def rsub(a: Any, b: Any, *, alpha: Any = 1) -> HyperTensor:
    return _add_sub(b, a, alpha, torch.sub)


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
    dt = result_dtype(a, b)
    c = as_dtype(h._coeffs, dt)
    p = as_dtype(plain(p, c), dt)
    return wrap(align(c, p.ndim) * p)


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
        # the quotient recurrence: its primal is a0 / b0, as torch's (not a0 * (1 / b0))
        ca, cb, _ = pair(a, b)
        return wrap(S.div(ca, cb))
    dt = result_dtype(a, b)
    c = as_dtype(a._coeffs, dt)
    p = as_dtype(plain(b, c), dt)
    return wrap(align(c, p.ndim) / p)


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
    torch's own derivative gives; the value itself is torch's (``(-2) ** 2 = 4``). A plain zero
    base with ``b0 >= 0`` gives a constant series (torch's derivative there is 0, and
    ``0 ** b`` is identically 0 near any ``b0 > 0``).
    """
    dt = result_dtype(a, b)  # promote before the log (an integer base would log in float32)
    cb = as_dtype(b._coeffs, dt)
    if is_hyper(a):
        ca = as_dtype(a._coeffs, dt)
        p0 = torch.pow(ca[0], cb[0])
        cl = S.log(ca)
        zero = None
    else:
        pa = as_dtype(plain(a, cb), dt)
        p0 = torch.pow(pa, cb[0])
        zero = (pa == 0) & (cb[0] >= 0)
        # double where: the untaken branch never sees log(0), so gradients stay finite
        cl = S.constant(torch.log(torch.where(zero, torch.ones_like(pa), pa)), b.order)
    cb, cl, _ = pair(wrap(cb), wrap(cl))
    out = S.exp(S.mul(cb, cl))[1:]
    if zero is not None:
        out = torch.where(zero, torch.zeros_like(out), out)
    return wrap(torch.cat([p0.expand(out.shape[1:]).unsqueeze(0), out], 0))


@implements(*ops("pow", dunder=True))
def pow_(a: Any, b: Any) -> HyperTensor:
    if is_hyper(b):
        return _exp_log_pow(a, b)
    dt = result_dtype(a, b)
    c = as_dtype(a._coeffs, dt)
    if isinstance(b, Tensor):
        if b.ndim == 0 and not b.requires_grad:
            b = b.item()
        else:
            nd = max(c.ndim - 1, b.ndim)
            return wrap(S.pow_tensor(align(c, nd), as_dtype(b, dt)))
    if isinstance(b, bool):
        b = int(b)
    # integer exponents by repeated squaring, exact also at a zero primal (pow_scalar is exact
    # there only below the exponent, so any b <= K must take this path)
    small = isinstance(b, float) and b.is_integer() and abs(b) < max(64, a.order + 1)
    if isinstance(b, numbers.Integral) or small:
        out = S.pow_int(c, int(b))
    elif isinstance(b, numbers.Real):
        out = S.pow_scalar(c, float(b))
    else:
        raise TypeError(f"torch_hyper: unsupported exponent type {type(b).__name__}")
    # torch's own primal (repeated squaring rounds differently from torch.pow for n >= 4)
    return wrap(torch.cat([torch.pow(c[0], b).unsqueeze(0), out[1:]], 0))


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
