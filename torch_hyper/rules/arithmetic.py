"""Ring arithmetic: +, -, *, /, reciprocal, square, powers, and their in-place forms."""

from __future__ import annotations

import numbers
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._series import _total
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


def _pow_both(a: Tensor, b: Tensor) -> Tensor:
    """``a ** b`` for a hyper base and a hyper exponent (stacks of one shape and dtype).

    From ``a y' = y (b a' + a b' log a)``. With ``u = a / a_0`` and the exponent split as
    ``b = b_0 + d`` (``d_0 = 0``), coefficient j is::

        j y_j = sum_(p=1..j) (b_0 p - (j - p)) u_p y_(j-p) + sum_(i<j) e_i y_(j-1-i),
        e = d u' + u d' log a

    The first sum is the recurrence of ``a ** b_0`` (:func:`_series.pow_scalar`), exact zeros
    past an integer ``b_0`` included; ``e`` carries the exponent's variation. ``exp(b log a)``
    instead cancels ``b_0 log a``'s huge coefficients (``log(1e-300 + e)`` has ``-5e599`` at
    e^2): ``(1e-300 + e) ** (1 + e)`` was ``-inf`` at e^2, its exact value is -689.78.
    ``log a`` is needed to order K-1 only. A negative or zero base gives NaN from order 1, as
    ``log a_0`` (torch's derivative along the exponent, ``a^b log a``, is NaN there too).
    """
    order = a.shape[0] - 1
    a0, b0 = a[0], b[0]
    u = [a0.new_ones(()), *(a[1:] / a0).unbind(0)]  # see _series._UNBIND
    d = b.unbind(0)
    # log a to order K-1 on the ratios (as _series.log)
    lg = [torch.log(a0)]
    for j in range(1, order):
        acc = u[j]
        for p in range(1, j):
            acc = acc - ((p / j) * lg[p]) * u[j - p]
        lg.append(acc)
    # e = d u' + u d' log a, orders 0..K-1 (d_0 = 0, u_0 = 1); the primes as p d_p, p u_p
    dd = [q * d[q] for q in range(order + 1)]
    du = [q * u[q] for q in range(order + 1)]
    dl = [_total(dd[q] * lg[i + 1 - q] for q in range(1, i + 2)) for i in range(order)]
    e = [
        _total([dl[i], *(u[r] * dl[i - r] for r in range(1, i + 1))])
        + _total([dl[i].new_zeros(()), *(d[q] * du[i + 1 - q] for q in range(1, i + 1))])
        if i
        else dl[0]
        for i in range(order)
    ]
    bu = [b0 * (p * u[p]) for p in range(order + 1)]  # b_0 p u_p
    out = [torch.pow(a0, b0)]
    for j in range(1, order + 1):
        # (b_0 p - (j - p)) u_p + e_(p-1): the two sums of the docstring, term by term
        acc = _total((bu[p] - (j - p) * u[p] + e[p - 1]) * out[j - p] for p in range(1, j + 1))
        out.append(acc / j)
    return torch.stack(torch.broadcast_tensors(*out), 0)


def _exp_log_pow(a: Any, b: HyperTensor) -> HyperTensor:
    """``a ** b`` for a hyper exponent, primal by ``torch.pow``.

    A hyper base takes :func:`_pow_both`. A plain base: ``exp(b log a)``. The derivative along
    the exponent is ``a^b log a``: NaN for a negative base, exactly what torch's own derivative
    gives; the value itself is torch's (``(-2) ** 2 = 4``). A plain zero base with ``b0 >= 0``
    gives a constant series (torch's derivative there is 0, and ``0 ** b`` is identically 0
    near any ``b0 > 0``).
    """
    dt = result_dtype(a, b)  # promote before the log (an integer base would log in float32)
    cb = as_dtype(b._coeffs, dt)
    if is_hyper(a):
        ca, cb, _ = pair(wrap(as_dtype(a._coeffs, dt)), wrap(cb))
        return wrap(_pow_both(ca, cb))
    pa = as_dtype(plain(a, cb), dt)
    p0 = torch.pow(pa, cb[0])
    zero = (pa == 0) & (cb[0] >= 0)
    # double where: the untaken branch never sees log(0), so gradients stay finite
    cl = S.constant(torch.log(torch.where(zero, torch.ones_like(pa), pa)), b.order)
    cb, cl, _ = pair(wrap(cb), wrap(cl))
    out = S.exp(S.mul(cb, cl))[1:]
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
