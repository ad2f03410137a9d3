"""The hypercomplex tensor: a ``torch.Tensor`` whose entries are truncated Taylor series.

Design (recorded here because it decides everything downstream):

* :class:`HyperTensor` is a *wrapper* subclass (``torch.Tensor._make_wrapper_subclass``) with the
  logical shape, dtype and device of its primal. It owns no storage; its maths lives on the
  inner plain tensor ``coeffs`` of shape ``(K+1, *shape)``. The inner tensor carries ordinary
  autograd, so a loss built from any coefficient backpropagates to whatever produced it; the
  wrapper itself never requires grad. A subclass whose own data were the coefficient stack
  would report the stacked shape to ``torch.stack``/``vmap`` and silently mis-shape results.
* All maths runs in ``__torch_function__`` through one explicit table ``_TABLE`` (torch function
  -> implementation). An op that is not in the table raises ``NotImplementedError`` naming it:
  falling through to plain-tensor behaviour would, e.g., apply ``exp`` to every coefficient,
  which is silently wrong. ``__torch_dispatch__`` is only a loud safety net.
* Implementations come in families, as in ``jax.experimental.jet``: linear/structural ops that
  act on every coefficient alike (with the dimension arguments shifted past the leading axis),
  ops with zero derivative, elementary functions with a series kernel from ``_series``,
  bilinear ops (Cauchy products), and ops that only read primals (comparisons).

Division (and ``log``, ``sqrt``, real powers, ...) at a zero primal follows torch's convention:
the primal is whatever torch gives for the real function (``inf``/``nan``), and every higher
coefficient that divides by the primal is ``inf`` or ``nan`` as well. Nothing is clamped.
"""

from __future__ import annotations

import contextlib
import functools
import math
import numbers
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
from torch import Tensor
from torch.overrides import TorchFunctionMode

from . import _series as S

__all__ = [
    "HyperTensor",
    "variable",
    "constant",
    "lift",
    "LiftMode",
    "implements",
    "jet",
    "suspend_lift",
    "no_lift",
]

_TABLE: dict[Callable[..., Any], Callable[..., Any]] = {}

# Metadata queries answered by the wrapper itself (its logical shape, dtype, device).
_METADATA: set[Callable[..., Any]] = {
    Tensor.shape.__get__,  # type: ignore[attr-defined]
    Tensor.dtype.__get__,  # type: ignore[attr-defined]
    Tensor.device.__get__,  # type: ignore[attr-defined]
    Tensor.ndim.__get__,  # type: ignore[attr-defined]
    Tensor.layout.__get__,  # type: ignore[attr-defined]
    Tensor.is_cuda.__get__,  # type: ignore[attr-defined]
    Tensor.dim,
    Tensor.ndimension,
    Tensor.size,
    Tensor.numel,
    Tensor.nelement,
    Tensor.__len__,
    Tensor.is_floating_point,
    Tensor.is_complex,
    Tensor.element_size,
    Tensor.get_device,
    Tensor.__hash__,
}


def implements(*funcs: Callable[..., Any]) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register ``impl`` as the hyper rule for each torch function in ``funcs``.

    The implementation is called with the torch function's own arguments.
    """

    def deco(impl: Callable[..., Any]) -> Callable[..., Any]:
        for f in funcs:
            _TABLE[f] = impl
        return impl

    return deco


def _ops(name: str, *, torch_ns: bool = True, method: bool = True, dunder: bool = False) -> list:
    """The torch function objects that spell one op: ``torch.name``, ``Tensor.name``, dunder."""
    out = []
    if torch_ns and hasattr(torch, name):
        out.append(getattr(torch, name))
    if method and hasattr(Tensor, name):
        out.append(getattr(Tensor, name))
    if dunder:
        out.append(getattr(Tensor, f"__{name}__"))
    return out


@contextlib.contextmanager
def suspend_lift() -> Iterator[None]:
    """Run library code with any active :class:`LiftMode` switched off (other modes stay).

    torch_hyper's own code allocates plain work buffers; under a user's ``lift`` those would
    otherwise become HyperTensors.
    """
    n = torch._C._len_torch_function_stack()
    if n == 0:
        yield
        return
    stack = [torch._C._get_function_stack_at(i) for i in range(n)]
    if not any(isinstance(m, LiftMode) for m in stack):
        yield
        return
    for _ in range(n):
        torch._C._pop_torch_function_stack()
    kept = [m for m in stack if not isinstance(m, LiftMode)]
    for m in kept:
        torch._C._push_on_torch_function_stack(m)
    try:
        yield
    finally:
        for _ in range(len(kept)):
            torch._C._pop_torch_function_stack()
        for m in stack:
            torch._C._push_on_torch_function_stack(m)


def no_lift(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator: ``fn`` runs under :func:`suspend_lift`."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with suspend_lift():
            return fn(*args, **kwargs)

    return wrapper


class HyperTensor(Tensor):
    """A tensor of truncated Taylor series ``x0 + x1 e + ... + xK e^K`` with ``e^(K+1) = 0``.

    ``coeffs[j]`` holds the *normalised Taylor coefficient* of ``e^j`` (paper eq. (32)):
    ``x_j = x^(j)(t) / j!`` when the value was seeded with :func:`variable`. The *derivative*
    ``d^j x/dt^j`` is ``j! * x_j``: :meth:`coeff` returns the former, :meth:`derivative` the latter.

    ``shape``, ``dtype``, ``device`` and ``ndim`` are those of the primal (the logical tensor).
    """

    _coeffs: Tensor

    @staticmethod
    def __new__(cls, coeffs: Tensor) -> HyperTensor:
        if not isinstance(coeffs, Tensor) or isinstance(coeffs, HyperTensor):
            raise TypeError("HyperTensor(coeffs) needs a plain torch.Tensor of shape (K+1, ...)")
        if coeffs.ndim < 1 or coeffs.shape[0] < 2:
            raise ValueError(
                f"coefficient stack must have shape (K+1, *shape) with K >= 1, got "
                f"{tuple(coeffs.shape)}"
            )
        if not (coeffs.is_floating_point() or coeffs.is_complex()):
            raise TypeError(f"HyperTensor needs a floating dtype, got {coeffs.dtype}")
        r = Tensor._make_wrapper_subclass(  # type: ignore[attr-defined]
            cls,
            coeffs.shape[1:],
            dtype=coeffs.dtype,
            device=coeffs.device,
            requires_grad=False,
        )
        r._coeffs = coeffs
        return r

    def __init__(self, coeffs: Tensor) -> None:
        pass

    # ----------------------------------------------------------------- construction
    @classmethod
    @no_lift
    def from_coeffs(cls, coeffs: Tensor) -> HyperTensor:
        """From normalised Taylor coefficients ``c`` (K+1, *shape): ``x = sum_j c_j e^j``."""
        return cls(torch.as_tensor(coeffs))

    @classmethod
    @no_lift
    def from_derivatives(cls, derivatives: Tensor) -> HyperTensor:
        """From derivatives ``d`` (K+1, *shape): ``d_j = j! c_j`` (value, velocity, ...)."""
        d = torch.as_tensor(derivatives)
        if d.ndim < 1 or d.shape[0] < 2:
            raise ValueError(
                f"derivative stack must have shape (K+1, *shape), got {tuple(d.shape)}"
            )
        return cls(d / _factorials(d.shape[0] - 1, d).reshape((-1,) + (1,) * (d.ndim - 1)))

    # ----------------------------------------------------------------------- access
    @property
    def coeffs(self) -> Tensor:
        """(K+1, *shape) normalised Taylor coefficients (slot j: coefficient of e^j)."""
        return self._coeffs

    @property
    def order(self) -> int:
        """Truncation order K (the series stops at e^K)."""
        return self._coeffs.shape[0] - 1

    @property
    def primal(self) -> Tensor:
        """(*shape) the real part, coefficient 0."""
        return self._coeffs[0]

    def coeff(self, j: int) -> Tensor:
        """(*shape) the coefficient of e^j (``d^j x / dt^j / j!``)."""
        return self._coeffs[self._check_j(j)]

    def derivative(self, j: int) -> Tensor:
        """(*shape) the j-th derivative ``d^j x/dt^j`` (``j!`` times :meth:`coeff`)."""
        return self._coeffs[self._check_j(j)] * math.factorial(j)

    def derivatives(self) -> Tensor:
        """(K+1, *shape) all derivatives: slot j is ``j! * coeff(j)``."""
        c = self._coeffs
        return c * _factorials(self.order, c).reshape((-1,) + (1,) * (c.ndim - 1))

    def truncate(self, order: int) -> HyperTensor:
        """The same series cut after e^order (``1 <= order <= self.order``)."""
        if not isinstance(order, int) or not 1 <= order <= self.order:
            raise ValueError(f"truncate order must be an int in [1, {self.order}], got {order!r}")
        return HyperTensor(self._coeffs[: order + 1])

    def _check_j(self, j: int) -> int:
        if not isinstance(j, int) or not 0 <= j <= self.order:
            raise IndexError(f"coefficient index must be an int in [0, {self.order}], got {j!r}")
        return j

    def __repr__(self, *, tensor_contents: Any = None) -> str:  # type: ignore[override]
        return (
            f"HyperTensor(order={self.order}, shape={tuple(self.shape)}, dtype={self.dtype}, "
            f"device={self.device},\n  coeffs={self._coeffs!r})"
        )

    def __reduce_ex__(self, proto: Any) -> Any:
        return (HyperTensor, (self._coeffs,))

    # ------------------------------------------------------------------- dispatching
    @classmethod
    def __torch_function__(cls, func, types, args=(), kwargs=None):  # type: ignore[override]
        kwargs = kwargs or {}
        impl = _TABLE.get(func)
        if impl is not None:
            return impl(*args, **kwargs)
        if func in _METADATA:
            with torch._C.DisableTorchFunctionSubclass():
                return func(*args, **kwargs)
        raise NotImplementedError(
            f"torch_hyper: {_name(func)} has no hypercomplex rule, so it cannot take a "
            "HyperTensor (applying it to the coefficients would give wrong derivatives). "
            "Use the op's primal (`x.primal`) if no derivatives are needed, or register a rule "
            "with torch_hyper._tensor.implements."
        )

    @classmethod
    def __torch_dispatch__(cls, func, types, args=(), kwargs=None):  # type: ignore[override]
        raise NotImplementedError(
            f"torch_hyper: aten op {func} reached a HyperTensor below __torch_function__; "
            "this op has no hypercomplex rule."
        )


def _name(func: Any) -> str:
    resolved = torch.overrides.resolve_name(func)
    if resolved:
        return resolved
    return getattr(func, "__qualname__", None) or getattr(func, "__name__", None) or repr(func)


def _factorials(order: int, like: Tensor) -> Tensor:
    return torch.tensor(
        [float(math.factorial(j)) for j in range(order + 1)], dtype=like.dtype, device=like.device
    )


# ---------------------------------------------------------------------- construction helpers
@no_lift
def variable(t0: Tensor | float, order: int = 4) -> HyperTensor:
    """The seed ``t0 + e``: evaluating ``f`` at it gives all derivatives of ``f`` (eq. (36)).

    Args:
        t0: (*shape) real time value(s) (a number gives a 0-d tensor of the default dtype).
        order: truncation order K >= 1.

    Returns:
        HyperTensor (*shape) with coefficients ``[t0, 1, 0, ..., 0]``.
    """
    check_order(order)
    t = torch.as_tensor(t0, dtype=None if isinstance(t0, Tensor) else torch.get_default_dtype())
    if not t.is_floating_point():
        t = t.to(torch.get_default_dtype())
    c = S.constant(t, order)
    c = torch.cat([c[:1], torch.ones_like(c[1:2]), c[2:]], 0)
    return HyperTensor(c)


@no_lift
def constant(x: Tensor | float, order: int = 4) -> HyperTensor:
    """A hyper constant: ``x`` with all higher coefficients zero."""
    check_order(order)
    t = torch.as_tensor(x, dtype=None if isinstance(x, Tensor) else torch.get_default_dtype())
    if not t.is_floating_point():
        t = t.to(torch.get_default_dtype())
    return HyperTensor(S.constant(t, order))


def check_order(order: Any) -> None:
    """Raise ValueError unless ``order`` is an int >= 1 (a truncation order K)."""
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        raise ValueError(f"order must be an int >= 1, got {order!r}")


# ------------------------------------------------------------------------- operand handling
def _is_hyper(x: Any) -> bool:
    return isinstance(x, HyperTensor)


def _common_order(*xs: Any) -> int:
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


def _align(c: Tensor, ndim: int) -> Tensor:
    """Pad a coefficient stack (K+1, *s) with singleton axes to logical ndim ``ndim``."""
    missing = ndim - (c.ndim - 1)
    if missing <= 0:
        return c
    return c.reshape((c.shape[0],) + (1,) * missing + tuple(c.shape[1:]))


def _plain(x: Any, like: Tensor) -> Tensor:
    """A plain operand as a tensor (Python numbers keep the hyper operand's dtype)."""
    if isinstance(x, Tensor):
        return x
    if isinstance(x, numbers.Number):
        return torch.as_tensor(x, dtype=like.dtype, device=like.device)
    raise TypeError(f"torch_hyper: unsupported operand type {type(x).__name__}")


def _coeffs_of(x: Any, order: int, like: Tensor) -> Tensor:
    """Coefficients of any operand, a plain one becoming a constant series."""
    if isinstance(x, HyperTensor):
        if x.order != order:
            _common_order(x, HyperTensor(like.new_zeros((order + 1,))))
        return x._coeffs
    return S.constant(_plain(x, like).to(like.device), order)


def _pair(a: Any, b: Any) -> tuple[Tensor, Tensor, int]:
    """Two operands as aligned coefficient stacks of one order."""
    order = _common_order(a, b)
    like = a._coeffs if _is_hyper(a) else b._coeffs
    ca, cb = _coeffs_of(a, order, like), _coeffs_of(b, order, like)
    nd = max(ca.ndim, cb.ndim) - 1
    return _align(ca, nd), _align(cb, nd), order


def _wrap(c: Tensor) -> HyperTensor:
    return HyperTensor(c)


def _dim(d: int, ndim: int) -> int:
    """Logical dim -> dim of the coefficient stack."""
    if not -ndim <= d < max(ndim, 1):
        raise IndexError(f"dimension {d} out of range for a {ndim}-d HyperTensor")
    return d % max(ndim, 1) + 1


def _dims(dims: Any, ndim: int) -> Any:
    if dims is None:
        return tuple(range(1, ndim + 1))
    if isinstance(dims, int):
        return _dim(dims, ndim)
    return tuple(_dim(d, ndim) for d in dims)


# ---------------------------------------------------------------------------- arithmetic
@implements(*_ops("add", dunder=True), Tensor.__radd__)
def _add(a: Any, b: Any, *, alpha: Any = 1) -> HyperTensor:
    if alpha != 1:
        b = b * alpha
    if _is_hyper(a) and _is_hyper(b):
        ca, cb, _ = _pair(a, b)
        return _wrap(ca + cb)
    h, p = (a, b) if _is_hyper(a) else (b, a)
    c = h._coeffs
    p = _plain(p, c)
    c = _align(c, p.ndim)
    head = c[0] + p
    tail = torch.broadcast_to(c[1:], (c.shape[0] - 1,) + head.shape)
    return _wrap(torch.cat([head.unsqueeze(0), tail], 0))


@implements(*_ops("sub", dunder=True), torch.subtract, Tensor.subtract)
def _sub(a: Any, b: Any, *, alpha: Any = 1) -> HyperTensor:
    return _add(a, -b if alpha == 1 else -(b * alpha))


@implements(Tensor.__rsub__, torch.rsub)
def _rsub(a: Any, b: Any, *, alpha: Any = 1) -> HyperTensor:
    return _add(-a if alpha == 1 else -(a * alpha), b)


@implements(*_ops("neg", dunder=True), torch.negative, Tensor.negative)
def _neg(a: HyperTensor) -> HyperTensor:
    return _wrap(-a._coeffs)


@implements(Tensor.__pos__, torch.positive, Tensor.positive)
def _pos(a: HyperTensor) -> HyperTensor:
    return a


@implements(*_ops("mul", dunder=True), Tensor.__rmul__, torch.multiply, Tensor.multiply)
def _mul(a: Any, b: Any) -> HyperTensor:
    if _is_hyper(a) and _is_hyper(b):
        ca, cb, _ = _pair(a, b)
        return _wrap(S.mul(ca, cb))
    h, p = (a, b) if _is_hyper(a) else (b, a)
    p = _plain(p, h._coeffs)
    return _wrap(_align(h._coeffs, p.ndim) * p)


@implements(
    *_ops("div", dunder=False),
    Tensor.__truediv__,
    torch.true_divide,
    Tensor.true_divide,
    torch.divide,
    Tensor.divide,
)
def _div(a: Any, b: Any, *, rounding_mode: Any = None) -> HyperTensor:
    if rounding_mode is not None:
        raise NotImplementedError(
            f"torch_hyper: division with rounding_mode={rounding_mode!r} is piecewise constant "
            "and has no hypercomplex rule"
        )
    if _is_hyper(b):
        if _is_hyper(a):
            ca, cb, _ = _pair(a, b)
            return _wrap(S.div(ca, cb))
        return _mul(a, _reciprocal(b))
    p = _plain(b, a._coeffs)
    return _wrap(_align(a._coeffs, p.ndim) / p)


@implements(Tensor.__rtruediv__, *([Tensor.__rdiv__] if hasattr(Tensor, "__rdiv__") else []))
def _rdiv(a: HyperTensor, b: Any) -> HyperTensor:
    return _div(b, a)


@implements(*_ops("reciprocal"))
def _reciprocal(a: HyperTensor) -> HyperTensor:
    return _wrap(S.reciprocal(a._coeffs))


@implements(*_ops("square"))
def _square(a: HyperTensor) -> HyperTensor:
    return _wrap(S.mul(a._coeffs, a._coeffs))


@implements(*_ops("pow", dunder=True), torch.float_power)
def _pow(a: Any, b: Any) -> HyperTensor:
    if _is_hyper(b):
        # x^y = exp(y log x); a plain base contributes only through its logarithm.
        log_a = _log(a) if _is_hyper(a) else torch.log(_plain(a, b._coeffs))
        return _exp(_mul(b, log_a))
    if isinstance(b, Tensor):
        if b.ndim == 0:
            b = b.item()
        else:
            return _exp(_mul(b, _log(a)))
    if isinstance(b, numbers.Integral) or (isinstance(b, float) and b.is_integer() and abs(b) < 64):
        return _wrap(S.pow_int(a._coeffs, int(b)))
    if isinstance(b, numbers.Real):
        return _wrap(S.pow_scalar(a._coeffs, float(b)))
    raise TypeError(f"torch_hyper: unsupported exponent type {type(b).__name__}")


@implements(Tensor.__rpow__)
def _rpow(a: HyperTensor, b: Any) -> HyperTensor:
    return _pow(b, a)


def _inplace(op: Callable[..., HyperTensor]) -> Callable[..., HyperTensor]:
    """In-place arithmetic: compute out of place, write the coefficients back (keeps views)."""

    def impl(self: Any, other: Any, **kw: Any) -> HyperTensor:
        if not _is_hyper(self):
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


for _n, _f in [("add", _add), ("sub", _sub), ("mul", _mul), ("div", _div)]:
    implements(getattr(Tensor, f"{_n}_"), getattr(Tensor, f"__i{_n}__"))(_inplace(_f))
implements(Tensor.__itruediv__)(_inplace(_div))


# --------------------------------------------------------------- elementary functions
def _unary(kernel: Callable[[Tensor], Tensor], *names: str) -> None:
    funcs = [f for n in names for f in _ops(n)]
    implements(*funcs)(lambda a: _wrap(kernel(a._coeffs)))


def _exp(a: HyperTensor) -> HyperTensor:
    return _wrap(S.exp(a._coeffs))


def _log(a: HyperTensor) -> HyperTensor:
    return _wrap(S.log(a._coeffs))


def _with_primal(kernel: Callable[[Tensor], Tensor], primal: Callable[[Tensor], Tensor]):
    """A series kernel whose primal is recomputed by a more accurate real function."""

    def k(c: Tensor) -> Tensor:
        out = kernel(c)
        return torch.cat([primal(c[0]).unsqueeze(0), out[1:]], 0)

    return k


def _one_plus(c: Tensor) -> Tensor:
    return torch.cat([(c[0] + 1).unsqueeze(0), c[1:]], 0)


def _one_minus_sq(c: Tensor) -> Tensor:  # 1 - x^2
    sq = S.mul(c, c)
    return torch.cat([(1 - sq[0]).unsqueeze(0), -sq[1:]], 0)


def _one_plus_sq(c: Tensor) -> Tensor:  # 1 + x^2
    return _one_plus(S.mul(c, c))


_unary(S.exp, "exp")
_unary(_with_primal(lambda c: S.exp(c), torch.expm1), "expm1")
_unary(S.log, "log")
_unary(_with_primal(lambda c: S.log(_one_plus(c)), torch.log1p), "log1p")
_unary(lambda c: S.log(c) / math.log(2.0), "log2")
_unary(lambda c: S.log(c) / math.log(10.0), "log10")
_unary(lambda c: S.sin_cos(c)[0], "sin")
_unary(lambda c: S.sin_cos(c)[1], "cos")
_unary(lambda c: S.div(*S.sin_cos(c)), "tan")
_unary(lambda c: S.sinh_cosh(c)[0], "sinh")
_unary(lambda c: S.sinh_cosh(c)[1], "cosh")
_unary(lambda c: S.div(*S.sinh_cosh(c)), "tanh")
_unary(lambda c: S.pow_scalar(c, 0.5), "sqrt")
_unary(lambda c: S.pow_scalar(c, -0.5), "rsqrt")
_unary(lambda c: S.reciprocal(_one_plus(S.exp(-c))), "sigmoid")
# Functions known by their derivative (eq. (16) with f' given as a series).
_unary(
    lambda c: S.compose_derivative(c, torch.atan(c[0]), lambda x: S.reciprocal(_one_plus_sq(x))),
    "atan",
    "arctan",
)
_unary(
    lambda c: S.compose_derivative(
        c, torch.asin(c[0]), lambda x: S.pow_scalar(_one_minus_sq(x), -0.5)
    ),
    "asin",
    "arcsin",
)
_unary(
    lambda c: S.compose_derivative(
        c, torch.acos(c[0]), lambda x: -S.pow_scalar(_one_minus_sq(x), -0.5)
    ),
    "acos",
    "arccos",
)
_unary(
    lambda c: S.compose_derivative(
        c, torch.asinh(c[0]), lambda x: S.pow_scalar(_one_plus_sq(x), -0.5)
    ),
    "asinh",
    "arcsinh",
)
_unary(
    lambda c: S.compose_derivative(c, torch.atanh(c[0]), lambda x: S.reciprocal(_one_minus_sq(x))),
    "atanh",
    "arctanh",
)


@implements(*_ops("atan2"), *_ops("arctan2"))
def _atan2(y: Any, x: Any) -> HyperTensor:
    # d atan2(y, x) = (x dy - y dx) / (x^2 + y^2), integrated once.
    cy, cx, order = _pair(y, x)
    cy, cx = torch.broadcast_tensors(cy, cx)
    f0 = torch.atan2(cy[0], cx[0])
    lo = slice(0, order)
    num = S.mul(cx[lo], S.derivative_series(cy)) - S.mul(cy[lo], S.derivative_series(cx))
    den = S.mul(cx[lo], cx[lo]) + S.mul(cy[lo], cy[lo])
    return _wrap(S.integrate(f0, S.div(num, den)))


def _sign_times(c: Tensor) -> Tensor:
    # |x| = sign(x0) x away from 0; at x0 == 0 torch's sign is 0, so every coefficient is 0
    # (torch's subgradient convention for abs at 0).
    return c * torch.sign(c[0])


_unary(_sign_times, "abs", "absolute")


# Ops with zero derivative almost everywhere: a constant series of the real result.
def _zero_derivative(*names: str) -> None:
    for n in names:
        real = getattr(torch, n)
        implements(*_ops(n))(
            lambda a, *args, _real=real, **kw: _wrap(
                S.constant(_real(a._coeffs[0], *args, **kw), a.order)
            )
        )


_zero_derivative("sign", "floor", "ceil", "round", "trunc")


# -------------------------------------------------- piecewise ops decided on the primal
def _select(cond: Tensor, a: Any, b: Any) -> HyperTensor:
    ca, cb, _ = _pair(a, b)
    nd = max(ca.ndim - 1, cond.ndim)
    return _wrap(torch.where(cond, _align(ca, nd), _align(cb, nd)))


def _primal_of(x: Any) -> Any:
    return x.primal if _is_hyper(x) else x


@implements(*_ops("where"))
def _where(condition: Any, input: Any, other: Any) -> HyperTensor:
    """``where``: the condition acts on primals (a HyperTensor condition uses its primal)."""
    cond = _primal_of(condition)
    if not isinstance(cond, Tensor):
        cond = torch.as_tensor(cond)
    return _select(cond.to(torch.bool), input, other)


@implements(*_ops("maximum"), *_ops("fmax"))
def _maximum(a: Any, b: Any) -> HyperTensor:
    return _select(torch.as_tensor(_primal_of(a) >= _primal_of(b)), a, b)


@implements(*_ops("minimum"), *_ops("fmin"))
def _minimum(a: Any, b: Any) -> HyperTensor:
    return _select(torch.as_tensor(_primal_of(a) <= _primal_of(b)), a, b)


@implements(*_ops("relu"), torch.nn.functional.relu)
def _relu(a: HyperTensor, inplace: bool = False) -> HyperTensor:
    return _select(a.primal > 0, a, 0.0)


@implements(*_ops("clamp"), *_ops("clip"))
def _clamp(a: HyperTensor, min: Any = None, max: Any = None) -> HyperTensor:
    out = a
    if min is not None:
        out = _maximum(out, min)
    if max is not None:
        out = _minimum(out, max)
    return out


def _compare(real: Callable[..., Tensor]) -> Callable[..., Tensor]:
    return lambda a, b: real(_primal_of(a), _primal_of(b))


for _n in ["lt", "le", "gt", "ge", "eq", "ne"]:
    implements(*_ops(_n, dunder=True))(_compare(getattr(torch, _n)))
for _n, _alias in [
    ("lt", "less"),
    ("le", "less_equal"),
    ("gt", "greater"),
    ("ge", "greater_equal"),
    ("ne", "not_equal"),
]:
    implements(*_ops(_alias))(_compare(getattr(torch, _n)))


@implements(Tensor.__bool__)
def _bool(a: HyperTensor) -> bool:
    return bool(a.primal)


@implements(*_ops("isnan"), *_ops("isinf"), *_ops("isfinite"))
def _not_defined_elementwise(a: HyperTensor) -> Tensor:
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
def _to_python(a: HyperTensor, *args: Any, **kwargs: Any) -> Any:
    raise NotImplementedError(
        "torch_hyper: converting a HyperTensor to a Python or NumPy value would drop its "
        "derivatives; use x.primal, x.coeffs or x.derivatives() explicitly"
    )


# ------------------------------------------------------------------ bilinear products
def _vec_to_mat(c: Tensor, logical_ndim: int, side: str) -> tuple[Tensor, bool]:
    if logical_ndim == 1:
        return (c.unsqueeze(-2) if side == "left" else c.unsqueeze(-1)), True
    return c, False


@implements(
    *_ops("matmul", dunder=True), Tensor.__rmatmul__, *_ops("mm"), *_ops("bmm"), *_ops("mv")
)
def _matmul(a: Any, b: Any) -> HyperTensor:
    order = _common_order(a, b)
    like = a._coeffs if _is_hyper(a) else b._coeffs
    a_t = a if _is_hyper(a) else _plain(a, like)
    b_t = b if _is_hyper(b) else _plain(b, like)
    if a_t.ndim == 0 or b_t.ndim == 0:
        raise RuntimeError("matmul: both arguments need at least 1 dimension")
    ca = a_t._coeffs if _is_hyper(a_t) else a_t.unsqueeze(0)  # type: ignore[union-attr]
    cb = b_t._coeffs if _is_hyper(b_t) else b_t.unsqueeze(0)  # type: ignore[union-attr]
    ca, sq_left = _vec_to_mat(ca, a_t.ndim, "left")
    cb, sq_right = _vec_to_mat(cb, b_t.ndim, "right")
    nd = max(ca.ndim, cb.ndim) - 1
    ca, cb = _align(ca, nd), _align(cb, nd)
    if _is_hyper(a_t) and _is_hyper(b_t):
        out = S.matmul(ca, cb)
    else:
        out = torch.matmul(ca, cb)  # the plain side has a length-1 leading axis
        if out.shape[0] != order + 1:
            raise AssertionError("internal: plain operand broadcast over the order axis")
    if sq_left:
        out = out.squeeze(-2)
    if sq_right:
        out = out.squeeze(-1)
    return _wrap(out)


@implements(*_ops("dot"), *_ops("inner"), *_ops("vdot"))
def _dot(a: Any, b: Any) -> HyperTensor:
    return _sum(_mul(a, b), -1)


@implements(*_ops("outer"), *_ops("ger"))
def _outer(a: Any, b: Any) -> HyperTensor:
    return _mul(_unsqueeze(a, -1) if _is_hyper(a) else a.unsqueeze(-1), b)


def _cross_impl(a: Any, b: Any, dim: int) -> HyperTensor:
    ca, cb, _ = _pair(a, b)
    nd = ca.ndim - 1
    d = _dim(dim, nd) - (nd + 1)  # negative dim: valid for the pair-stacked tensors too

    def cross(x: Tensor, y: Tensor) -> Tensor:
        return torch.linalg.cross(x, y, dim=d)

    if _is_hyper(a) and _is_hyper(b):
        return _wrap(S.bilinear(cross, ca, cb))
    # One plain side: a constant series, the product is just a cross of every coefficient.
    plain_first = not _is_hyper(a)
    p = (ca if plain_first else cb)[:1]
    h = cb if plain_first else ca
    return _wrap(cross(p, h) if plain_first else cross(h, p))


@implements(torch.linalg.cross)
def _linalg_cross(a: Any, b: Any, *, dim: int = -1) -> HyperTensor:
    return _cross_impl(a, b, dim)


@implements(*_ops("cross"))
def _cross(a: Any, b: Any, dim: int | None = None) -> HyperTensor:
    if dim is None:
        shape = a.shape if _is_hyper(a) else b.shape
        dims = [i for i, s in enumerate(shape) if s == 3]
        if not dims:
            raise RuntimeError("cross: no dimension of size 3")
        dim = dims[0]
    return _cross_impl(a, b, dim)


@implements(torch.einsum)
def _einsum(equation: str, *operands: Any) -> Any:
    if len(operands) == 1 and isinstance(operands[0], (list, tuple)):
        operands = tuple(operands[0])
    if not any(_is_hyper(o) for o in operands):
        return torch.einsum(equation, *operands)
    order = _common_order(*operands)
    eq = equation.replace(" ", "")
    if "->" not in eq:
        raise NotImplementedError("torch_hyper: einsum needs an explicit '->' output")
    if "..." in eq:
        raise NotImplementedError("torch_hyper: einsum with '...' is not supported; name the axes")
    lhs, out = eq.split("->")
    subs = lhs.split(",")
    if len(subs) != len(operands):
        raise ValueError("einsum: number of operands does not match the equation")
    used = set(eq)
    free = [c for c in "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ" if c not in used]
    k = free[0]
    # Fold left to right: the accumulated series carries the order letter ``k``; after each
    # step keep only the labels that the output or a later operand still needs.
    acc_sub, acc = subs[0], operands[0]
    for i in range(1, len(subs)):
        needed = set(out).union(*subs[i + 1 :])
        keep = "".join(dict.fromkeys(c for c in acc_sub + subs[i] if c in needed))
        acc = _einsum_pair(acc_sub, acc, subs[i], operands[i], keep, k, order)
        acc_sub = keep
    if acc_sub != out:
        if _is_hyper(acc):
            acc = _wrap(torch.einsum(f"{k}{acc_sub}->{k}{out}", acc._coeffs))
        else:
            acc = torch.einsum(f"{acc_sub}->{out}", acc)
    return acc


def _einsum_pair(sa: str, a: Any, sb: str, b: Any, so: str, k: str, order: int) -> Any:
    if _is_hyper(a) and _is_hyper(b):
        eq = f"{k}{sa},{k}{sb}->{k}{so}"
        return _wrap(S.bilinear(lambda x, y: torch.einsum(eq, x, y), a._coeffs, b._coeffs))
    if _is_hyper(a):
        return _wrap(torch.einsum(f"{k}{sa},{sb}->{k}{so}", a._coeffs, b))
    if _is_hyper(b):
        return _wrap(torch.einsum(f"{sa},{k}{sb}->{k}{so}", a, b._coeffs))
    return torch.einsum(f"{sa},{sb}->{so}", a, b)


# ------------------------------------------------------------------------- reductions
@implements(*_ops("sum"))
def _sum(a: HyperTensor, dim: Any = None, keepdim: bool = False, *, dtype: Any = None):
    if a.ndim == 0 and dim is None:
        return a
    return _wrap(torch.sum(a._coeffs, dim=_dims(dim, a.ndim), keepdim=keepdim, dtype=dtype))


@implements(*_ops("mean"))
def _mean(a: HyperTensor, dim: Any = None, keepdim: bool = False, *, dtype: Any = None):
    if a.ndim == 0 and dim is None:
        return a
    return _wrap(torch.mean(a._coeffs, dim=_dims(dim, a.ndim), keepdim=keepdim, dtype=dtype))


def _two_norm(a: HyperTensor, dim: Any, keepdim: bool) -> HyperTensor:
    # sqrt(sum x^2): at a zero primal the series of |x| is not analytic and comes out inf/nan.
    return _wrap(S.pow_scalar(_sum(_square(a), dim, keepdim)._coeffs, 0.5))


@implements(torch.norm, Tensor.norm)
def _norm(a: HyperTensor, p: Any = "fro", dim: Any = None, keepdim: bool = False, **kw: Any):
    if p not in ("fro", 2, 2.0, None):
        raise NotImplementedError(f"torch_hyper: norm with p={p!r}; only the 2-norm is supported")
    return _two_norm(a, dim, keepdim)


@implements(torch.linalg.norm, torch.linalg.vector_norm)
def _linalg_norm(
    a: HyperTensor, ord: Any = None, dim: Any = None, keepdim: bool = False, **kw: Any
):
    if ord not in (None, 2, 2.0, "fro"):
        raise NotImplementedError(
            f"torch_hyper: linalg norm with ord={ord!r}; only the 2-/Frobenius norm is supported"
        )
    return _two_norm(a, dim, keepdim)


@implements(torch.trace, Tensor.trace)
def _trace(a: HyperTensor) -> HyperTensor:
    return _wrap(torch.diagonal(a._coeffs, dim1=-2, dim2=-1).sum(-1))


# ------------------------------------------------------------------ linear algebra
@implements(torch.linalg.inv, torch.inverse, Tensor.inverse)
def _inv(a: HyperTensor) -> HyperTensor:
    return _wrap(S.inv(a._coeffs))


@implements(torch.linalg.solve)
def _solve(a: Any, b: Any, *, left: bool = True) -> HyperTensor:
    if not left:
        raise NotImplementedError("torch_hyper: linalg.solve with left=False")
    order = _common_order(a, b)
    like = a._coeffs if _is_hyper(a) else b._coeffs
    ca, cb = _coeffs_of(a, order, like), _coeffs_of(b, order, like)
    vec = cb.ndim == ca.ndim - 1
    if vec:
        cb = cb.unsqueeze(-1)
    nd = max(ca.ndim, cb.ndim) - 1
    ca, cb = _align(ca, nd), _align(cb, nd)
    out = S.solve(ca, cb)
    return _wrap(out.squeeze(-1) if vec else out)


# ----------------------------------------------------------- structural (linear) ops
def _shape_arg(shape: tuple) -> tuple:
    if len(shape) == 1 and isinstance(shape[0], (tuple, list, torch.Size)):
        return tuple(shape[0])
    return tuple(shape)


@implements(*_ops("reshape"), Tensor.view)
def _reshape(a: HyperTensor, *shape: Any) -> HyperTensor:
    if len(shape) == 1 and isinstance(shape[0], torch.dtype):
        raise NotImplementedError("torch_hyper: view(dtype) reinterprets bits; not supported")
    s = _shape_arg(shape)
    return _wrap(a._coeffs.reshape((a.order + 1,) + s))


@implements(Tensor.view_as, Tensor.reshape_as)
def _view_as(a: HyperTensor, other: Tensor) -> HyperTensor:
    return _reshape(a, tuple(other.shape))


@implements(*_ops("flatten"))
def _flatten(a: HyperTensor, start_dim: int = 0, end_dim: int = -1) -> HyperTensor:
    if a.ndim == 0:
        return _reshape(a, (1,))
    return _wrap(a._coeffs.flatten(_dim(start_dim, a.ndim), _dim(end_dim, a.ndim)))


@implements(*_ops("unflatten"))
def _unflatten(a: HyperTensor, dim: int, sizes: Any) -> HyperTensor:
    return _wrap(a._coeffs.unflatten(_dim(dim, a.ndim), sizes))


@implements(*_ops("permute"))
def _permute(a: HyperTensor, *dims: Any) -> HyperTensor:
    d = _shape_arg(dims)
    return _wrap(a._coeffs.permute(0, *[_dim(x, a.ndim) for x in d]))


@implements(*_ops("transpose"), *_ops("swapaxes"), *_ops("swapdims"))
def _transpose(a: HyperTensor, dim0: int, dim1: int) -> HyperTensor:
    return _wrap(a._coeffs.transpose(_dim(dim0, a.ndim), _dim(dim1, a.ndim)))


@implements(*_ops("t"))
def _t(a: HyperTensor) -> HyperTensor:
    if a.ndim < 2:
        return a
    return _transpose(a, 0, 1)


@implements(Tensor.mT.__get__)  # type: ignore[attr-defined]
def _mT(a: HyperTensor) -> HyperTensor:
    return _transpose(a, -2, -1)


@implements(Tensor.T.__get__)  # type: ignore[attr-defined]
def _T(a: HyperTensor) -> HyperTensor:
    return _permute(a, *reversed(range(a.ndim)))


@implements(*_ops("movedim"), *_ops("moveaxis"))
def _movedim(a: HyperTensor, source: Any, destination: Any) -> HyperTensor:
    return _wrap(a._coeffs.movedim(_dims(source, a.ndim), _dims(destination, a.ndim)))


@implements(*_ops("unsqueeze"))
def _unsqueeze(a: HyperTensor, dim: int) -> HyperTensor:
    return _wrap(a._coeffs.unsqueeze(_dim(dim, a.ndim + 1)))


def _atleast(n: int, real: Callable[..., Any]) -> Callable[..., Any]:
    # torch's padding rules: 0-d -> (1,)*n; 1-d (m,) -> (1, m) [-> (1, m, 1)]; 2-d -> (.., 1).
    table: dict[int, dict[int, tuple[int, ...]]] = {
        1: {0: (1,)},
        2: {0: (1, 1), 1: (1, -1)},
        3: {0: (1, 1, 1), 1: (1, -1, 1)},
    }
    pads = table[n]

    def one(t: Any) -> Any:
        if not _is_hyper(t):
            return real(t)
        if t.ndim in pads:
            return _reshape(t, tuple(t.shape[0] if s == -1 else s for s in pads[t.ndim]))
        if n == 3 and t.ndim == 2:
            return _unsqueeze(t, -1)
        return t

    def impl(*tensors: Any) -> Any:
        if len(tensors) == 1 and not isinstance(tensors[0], (list, tuple)):
            return one(tensors[0])
        seq = tensors[0] if len(tensors) == 1 else tensors
        return tuple(one(t) for t in seq)

    return impl


for _k, _f in [(1, torch.atleast_1d), (2, torch.atleast_2d), (3, torch.atleast_3d)]:
    # A list argument skips the Python-level override and arrives as the _VF builtin.
    implements(_f, getattr(torch._C._VariableFunctions, _f.__name__))(_atleast(_k, _f))


@implements(*_ops("squeeze"))
def _squeeze(a: HyperTensor, dim: Any = None) -> HyperTensor:
    if dim is None:
        dims = tuple(i + 1 for i, s in enumerate(a.shape) if s == 1)
        return _wrap(a._coeffs.squeeze(dims) if dims else a._coeffs)
    return _wrap(a._coeffs.squeeze(_dims(dim, a.ndim)))


@implements(Tensor.expand)
def _expand(a: HyperTensor, *sizes: Any) -> HyperTensor:
    s = _shape_arg(sizes)
    return _wrap(a._coeffs.expand((a.order + 1,) + s))


@implements(*_ops("broadcast_to"))
def _broadcast_to(a: HyperTensor, size: Any) -> HyperTensor:
    return _wrap(torch.broadcast_to(a._coeffs, (a.order + 1,) + tuple(size)))


@implements(Tensor.expand_as)
def _expand_as(a: HyperTensor, other: Tensor) -> HyperTensor:
    return _expand(a, tuple(other.shape))


@implements(Tensor.repeat)
def _repeat(a: HyperTensor, *sizes: Any) -> HyperTensor:
    s = _shape_arg(sizes)
    return _wrap(a._coeffs.repeat((1,) + s))


@implements(*_ops("flip"))
def _flip(a: HyperTensor, *dims: Any) -> HyperTensor:
    return _wrap(a._coeffs.flip(_dims(_shape_arg(dims), a.ndim)))


@implements(*_ops("narrow"))
def _narrow(a: HyperTensor, dim: int, start: int, length: int) -> HyperTensor:
    return _wrap(a._coeffs.narrow(_dim(dim, a.ndim), start, length))


@implements(*_ops("select"))
def _select_index(a: HyperTensor, dim: int, index: int) -> HyperTensor:
    return _wrap(a._coeffs.select(_dim(dim, a.ndim), index))


@implements(*_ops("diagonal"))
def _diagonal(a: HyperTensor, offset: int = 0, dim1: int = 0, dim2: int = 1) -> HyperTensor:
    return _wrap(a._coeffs.diagonal(offset, _dim(dim1, a.ndim), _dim(dim2, a.ndim)))


@implements(*_ops("unbind"))
def _unbind(a: HyperTensor, dim: int = 0) -> tuple[HyperTensor, ...]:
    return tuple(_wrap(c) for c in a._coeffs.unbind(_dim(dim, a.ndim)))


@implements(Tensor.__iter__)
def _iter(a: HyperTensor):
    if a.ndim == 0:
        raise TypeError("iteration over a 0-d HyperTensor")
    return iter(_unbind(a, 0))


@implements(*_ops("split"))
def _split(a: HyperTensor, split_size_or_sections: Any, dim: int = 0):
    return tuple(_wrap(c) for c in a._coeffs.split(split_size_or_sections, _dim(dim, a.ndim)))


@implements(*_ops("chunk"))
def _chunk(a: HyperTensor, chunks: int, dim: int = 0):
    return tuple(_wrap(c) for c in a._coeffs.chunk(chunks, _dim(dim, a.ndim)))


def _join(tensors: Sequence[Any], dim: int, joiner: Callable[..., Tensor]) -> HyperTensor:
    tensors = list(tensors)
    order = _common_order(*tensors)
    like = next(t._coeffs for t in tensors if _is_hyper(t))
    cs = [_coeffs_of(t, order, like) for t in tensors]
    nd = cs[0].ndim - 1
    return _wrap(joiner(cs, dim=_dim(dim, nd + (1 if joiner is torch.stack else 0))))


@implements(torch.stack)
def _stack(tensors: Sequence[Any], dim: int = 0) -> HyperTensor:
    return _join(tensors, dim, torch.stack)


@implements(torch.cat, torch.concat, torch.concatenate)
def _cat(tensors: Sequence[Any], dim: int = 0, **kw: Any) -> HyperTensor:
    if "axis" in kw:
        dim = kw.pop("axis")
    return _join(tensors, dim, torch.cat)


def _index(idx: Any) -> tuple:
    idx = idx if isinstance(idx, tuple) else (idx,)
    for i in idx:
        if _is_hyper(i):
            raise TypeError("torch_hyper: a HyperTensor cannot be used as an index")
    return (slice(None),) + idx


@implements(Tensor.__getitem__)
def _getitem(a: HyperTensor, idx: Any) -> HyperTensor:
    return _wrap(a._coeffs[_index(idx)])


@implements(Tensor.__setitem__)
def _setitem(a: Any, idx: Any, value: Any) -> None:
    if not _is_hyper(a):
        raise TypeError(
            "torch_hyper: cannot write a HyperTensor into a plain tensor (its derivatives "
            "would be lost); create the buffer as a HyperTensor, e.g. under "
            "`with torch_hyper.lift(order):`"
        )
    ix = _index(idx)
    if _is_hyper(value):
        _common_order(a, value)
        target_ndim = a._coeffs[0][ix[1:]].ndim
        a._coeffs[ix] = _align(value._coeffs, target_ndim)
    else:
        v = _plain(value, a._coeffs)
        a._coeffs[0][ix[1:]] = v
        a._coeffs[1:][ix] = 0


@implements(*_ops("clone"))
def _clone(a: HyperTensor, *, memory_format: Any = None) -> HyperTensor:
    return _wrap(a._coeffs.clone())


@implements(*_ops("detach"))
def _detach(a: HyperTensor) -> HyperTensor:
    return _wrap(a._coeffs.detach())


@implements(Tensor.contiguous)
def _contiguous(a: HyperTensor, memory_format: Any = None) -> HyperTensor:
    return _wrap(a._coeffs.contiguous())


@implements(Tensor.to)
def _to(a: HyperTensor, *args: Any, **kwargs: Any) -> HyperTensor:
    args = tuple(x._coeffs if _is_hyper(x) else x for x in args)
    return _wrap(a._coeffs.to(*args, **kwargs))


@implements(Tensor.type_as)
def _type_as(a: HyperTensor, other: Tensor) -> HyperTensor:
    return _wrap(a._coeffs.to(other.dtype))


for _n in ["double", "float", "half", "bfloat16", "cpu", "cuda"]:
    implements(getattr(Tensor, _n))(
        lambda a, *args, _n=_n, **kw: _wrap(getattr(a._coeffs, _n)(*args, **kw))
    )


@implements(Tensor.requires_grad.__get__)  # type: ignore[attr-defined]
def _requires_grad(a: HyperTensor) -> bool:
    return a._coeffs.requires_grad


@implements(Tensor.requires_grad_)
def _requires_grad_(a: HyperTensor, requires_grad: bool = True) -> HyperTensor:
    a._coeffs.requires_grad_(requires_grad)
    return a


# --------------------------------------------------------------- factories (*_like, new_*)
def _const_like(a: HyperTensor, value: Tensor) -> HyperTensor:
    return _wrap(S.constant(value, a.order))


@implements(torch.zeros_like)
def _zeros_like(a: HyperTensor, *, dtype: Any = None, device: Any = None, **kw: Any):
    return _const_like(a, torch.zeros_like(a.primal, dtype=dtype, device=device))


@implements(torch.ones_like)
def _ones_like(a: HyperTensor, *, dtype: Any = None, device: Any = None, **kw: Any):
    return _const_like(a, torch.ones_like(a.primal, dtype=dtype, device=device))


@implements(torch.empty_like)
def _empty_like(a: HyperTensor, *, dtype: Any = None, device: Any = None, **kw: Any):
    return _const_like(a, torch.zeros_like(a.primal, dtype=dtype, device=device))


@implements(torch.full_like)
def _full_like(
    a: HyperTensor, fill_value: Any, *, dtype: Any = None, device: Any = None, **kw: Any
):
    return _const_like(a, torch.full_like(a.primal, fill_value, dtype=dtype, device=device))


def _new(kind: str) -> Callable[..., Any]:
    def impl(a: HyperTensor, *args: Any, **kwargs: Any) -> Any:
        out = getattr(a.primal, kind)(*args, **kwargs)
        return _const_like(a, out) if out.is_floating_point() else out

    return impl


for _n in ["new_zeros", "new_ones", "new_empty", "new_full", "new_tensor"]:
    implements(getattr(Tensor, _n))(_new(_n))


# ---------------------------------------------------------------------------- lift mode
_FACTORIES = {
    torch.zeros,
    torch.ones,
    torch.empty,
    torch.eye,
    torch.full,
    torch.zeros_like,
    torch.ones_like,
    torch.empty_like,
    torch.full_like,
    Tensor.new_zeros,
    Tensor.new_ones,
    Tensor.new_empty,
    Tensor.new_full,
}


_REQUIRES_GRAD_GET = Tensor.requires_grad.__get__  # type: ignore[attr-defined]


class LiftMode(TorchFunctionMode):
    """Float tensors created by factories become hyper constants of one order.

    Third-party code (pytorch-kinematics among it) builds transforms by allocating a buffer with
    ``torch.zeros``/``eye``/... and writing joint-dependent values into it. Under this mode those
    buffers are HyperTensors, so writing hyper values into them keeps every coefficient.
    Integer and boolean factories are left alone (index buffers stay plain).
    """

    def __init__(self, order: int) -> None:
        super().__init__()
        check_order(order)
        self.order = order

    def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[override]
        kwargs = kwargs or {}
        if func == _REQUIRES_GRAD_GET and args and _is_hyper(args[0]):
            # Third-party code tests `x.requires_grad` to pick a custom autograd.Function
            # (pytorch-kinematics' default analytical_grad=True path runs FK on x.detach() and
            # attaches a first-order backward). A custom Function never sees the coefficient
            # graph of a HyperTensor, so that shortcut would drop gradients silently. The wrapper
            # is never an autograd node, so under lift it reports False; `x.coeffs.requires_grad`
            # still tells the truth.
            return False
        out = func(*args, **kwargs)
        if func in _FACTORIES and isinstance(out, Tensor) and not _is_hyper(out):
            if out.is_floating_point():
                return _wrap(S.constant(out, self.order))
        return out


def lift(order: int) -> LiftMode:
    """Context manager: ``with torch_hyper.lift(K):`` lifts float factory outputs to order K.

    Example:
        >>> with torch_hyper.lift(4):
        ...     m = torch.zeros(3, 3, dtype=torch.float64)  # a HyperTensor of order 4
        ...     m[0, 0] = torch.sin(torch_hyper.variable(0.0, 4))
    """
    return LiftMode(order)


# ------------------------------------------------------------------------- jet interface
def jet(
    f: Callable[..., Any], primals: Sequence[Tensor], series: Sequence[Sequence[Tensor]]
) -> tuple[Any, Any]:
    """Taylor-mode propagation with the signature and convention of ``jax.experimental.jet``.

    ``series[i]`` lists the *derivatives* ``[x', x'', ..., x^(K)]`` of ``primals[i]`` along a
    curve (jet's convention, not the normalised coefficients). Returns ``(f(primals), terms)``
    where ``terms`` are the derivatives of the output along the same curve, with the output's
    structure (a tensor gives a list of K tensors; a tuple/list of tensors gives a tuple of lists).

    Args:
        f: function of len(primals) tensors, returning a tensor or a tuple/list of tensors.
        primals: tensors ``x_i`` (*shape_i).
        series: for each primal, K tensors of its shape.
    """
    if len(primals) != len(series):
        raise ValueError(f"jet: {len(primals)} primals but {len(series)} series")
    orders = {len(s) for s in series}
    if len(orders) != 1:
        raise ValueError(f"jet: every series needs the same number of terms, got {sorted(orders)}")
    order = orders.pop()
    check_order(order)
    args = []
    for p, s in zip(primals, series):
        p = torch.as_tensor(p)
        d = torch.stack([p] + [torch.as_tensor(x, dtype=p.dtype).expand(p.shape) for x in s], 0)
        args.append(HyperTensor.from_derivatives(d))
    out = f(*args)

    def split(y: Any) -> tuple[Tensor, list[Tensor]]:
        if _is_hyper(y):
            d = y.derivatives()
            return d[0], list(d[1:])
        y = torch.as_tensor(y)
        return y, [torch.zeros_like(y) for _ in range(order)]

    if isinstance(out, (tuple, list)):
        parts = [split(y) for y in out]
        return type(out)(p for p, _ in parts), type(out)(s for _, s in parts)
    return split(out)
