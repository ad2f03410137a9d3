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
* The rules live in :mod:`torch_hyper.rules`, one module per family (as in
  ``jax.experimental.jet``); they register themselves here with :func:`implements`. This module
  imports none of them, so there is no import cycle; ``torch_hyper/__init__`` imports the rules.

Division (and ``log``, ...) at a zero primal follows torch's convention: the primal is whatever
torch gives for the real function (``inf``/``nan``), and every higher coefficient that divides by
the primal is ``inf`` or ``nan`` as well. Nothing is clamped. Real powers (``sqrt``, ``x ** r``)
at a zero primal are exact where the series exists (coefficients below ``r`` are 0) and carry
torch's signed infinite derivatives above. Primals, result dtypes and errors are torch's own on
the primals; complex dtypes are refused (the rules are written for real series).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from . import _lift
from . import _series as S
from ._lift import LiftMode as LiftMode
from ._lift import lift as lift
from ._lift import no_lift as no_lift
from ._lift import suspend_lift as suspend_lift
from ._series import check_order as check_order

__all__ = [
    "HyperTensor",
    "variable",
    "constant",
    "lift",
    "LiftMode",
    "implements",
    "suspend_lift",
    "no_lift",
    "check_order",
]

_TABLE: dict[Callable[..., Any], Callable[..., Any]] = {}
# Rules that implement ``out=`` themselves; every other rule refuses it in the dispatcher.
_TAKES_OUT: set[Callable[..., Any]] = set()


def _accessor(name: str, kind: str = "__get__") -> Callable[..., Any]:
    """``Tensor.<name>.__get__`` (or ``__set__``...): the function torch passes for a property."""
    return getattr(getattr(Tensor, name), kind)  # type: ignore[no-any-return]


# Metadata queries answered by the wrapper itself (its logical shape, dtype, device).
_METADATA: set[Callable[..., Any]] = {
    *(
        _accessor(name)
        for name in (
            "shape",
            "dtype",
            "device",
            "ndim",
            "layout",
            "itemsize",
            "is_cuda",
            "is_meta",
            "is_cpu",
            "is_xpu",
            "is_mps",
            "is_sparse",
            "is_sparse_csr",
            "is_mkldnn",
            "is_quantized",
            "is_nested",
        )
    ),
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
    Tensor.__dir__,
    torch.is_floating_point,
    torch.is_complex,
    torch.numel,
}

# Ops with no rule that users reach through torch's own machinery (optimisers, load_state_dict,
# DataLoader workers): the generic message's hint (``x.primal``) would mislead, so these name
# what to use instead. Consulted only after a table miss, never on the hot path.
_AUTOGRAD_HINT = (
    "is not defined on a HyperTensor: the wrapper is not an autograd node; its coefficient "
    "stack x.coeffs (a plain tensor) carries autograd. Use x.requires_grad_(), x.coeffs.grad, "
    "or backward() of a plain tensor such as x.coeff(j).sum()"
)
_STORAGE_HINT = (
    "is not defined on a HyperTensor: it owns no storage, its coefficients live in the plain "
    "tensor x.coeffs of shape (K+1, *shape); ask x.coeffs (a DataLoader worker's default "
    "collate needs storage: pass collate_fn=torch.stack)"
)


_AUTOGRAD_OPS: list[Callable[..., Any]] = [
    *(_accessor("grad", k) for k in ("__get__", "__set__", "__delete__")),
    _accessor("requires_grad", "__set__"),
    *(_accessor(n) for n in ("is_leaf", "grad_fn", "retains_grad", "data")),
    _accessor("data", "__set__"),
    Tensor.backward,
    Tensor.retain_grad,
    Tensor.register_hook,
    Tensor.register_post_accumulate_grad_hook,
    torch.autograd.grad,
    torch.autograd.backward,
]
_STORAGE_OPS: list[Callable[..., Any]] = [
    Tensor.storage,
    Tensor.untyped_storage,
    Tensor._typed_storage,
    Tensor.data_ptr,
    Tensor.storage_offset,
    Tensor.stride,
    Tensor.is_contiguous,
    Tensor.share_memory_,
    Tensor.is_shared,
]
_REFUSED: dict[Callable[..., Any], str] = {
    **dict.fromkeys(_AUTOGRAD_OPS, _AUTOGRAD_HINT),
    **dict.fromkeys(_STORAGE_OPS, _STORAGE_HINT),
}
# torch's leading operands by keyword (``torch.sin(input=x)``, ``torch.add(x, other=y)``,
# ``x.add(other=y)``): the rules take them by position. Functions whose rule already takes
# these names (``where(condition, input, other)``) keep their keywords.
_SECOND = ("other", "exponent")
_OPERAND_NAMES = frozenset(("input", *_SECOND))


def _leading_positional(
    args: tuple[Any, ...], kwargs: dict[str, Any]
) -> tuple[tuple[Any, ...], dict[str, Any]]:
    """Move ``input`` (first) and ``other``/``exponent`` (second) from kwargs into args."""
    kwargs = dict(kwargs)
    if not args and "input" in kwargs:
        args = (kwargs.pop("input"),)
    if len(args) == 1:
        for name in _SECOND:
            if name in kwargs:
                args = (args[0], kwargs.pop(name))
                break
    return args, kwargs


_NAMED_INPUT: set[Callable[..., Any]] = {torch.where, Tensor.where}

_REFUSED_NAMES = {
    torch.autograd.grad: "torch.autograd.grad",
    torch.autograd.backward: "torch.autograd.backward",
}


def implements(
    *funcs: Callable[..., Any], takes_out: bool = False
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register ``impl`` as the hyper rule for each torch function in ``funcs``.

    The implementation is called with the torch function's own arguments. Unless ``takes_out``,
    the dispatcher refuses ``out=`` for these functions (and drops ``out=None``).
    """

    def deco(impl: Callable[..., Any]) -> Callable[..., Any]:
        for f in funcs:
            _TABLE[f] = impl
            if takes_out:
                _TAKES_OUT.add(f)
            else:
                _TAKES_OUT.discard(f)
        return impl

    return deco


def unregister(*funcs: Callable[..., Any]) -> None:
    """Take ``funcs`` out of the table: they then raise ``NotImplementedError`` naming them."""
    for f in funcs:
        _TABLE.pop(f, None)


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
        if coeffs.is_complex():
            # The rules are written for real series (conjugation, norms, in-place casts).
            raise TypeError(
                f"torch_hyper: complex HyperTensors are not supported (got {coeffs.dtype}; "
                "the series are real floating point): carry x.real and x.imag as two series"
            )
        if not coeffs.is_floating_point():
            raise TypeError(f"HyperTensor needs a floating dtype, got {coeffs.dtype}")
        if coeffs.layout != torch.strided:
            # the wrapper reports a strided layout and the rules index and write strided stacks
            raise TypeError(
                f"HyperTensor needs a dense (strided) coefficient stack, got {coeffs.layout}; "
                "pass coeffs.to_dense()"
            )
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
        return cls(S.scale_to_coeffs(d))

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
        """(*shape) the j-th derivative ``d^j x/dt^j`` (``j!`` times :meth:`coeff`).

        ``j!`` is a float (``inf`` past 170!), so any order works; the result is ``inf`` only
        where ``j!`` times the coefficient overflows the dtype.
        """
        c = self._coeffs[self._check_j(j)]
        if S._overflows(j, c.dtype):  # e.g. 35! > float32's max: form the product in float64
            return (c.to(torch.float64) * S.factorial(j)).to(c.dtype)
        return c * S.factorial(j)

    def derivatives(self) -> Tensor:
        """(K+1, *shape) all derivatives: slot j is ``j! * coeff(j)``."""
        return S.scale_to_derivatives(self._coeffs)

    def truncate(self, order: int) -> HyperTensor:
        """The same series cut after e^order (``1 <= order <= self.order``)."""
        if not isinstance(order, int) or not 1 <= order <= self.order:
            raise ValueError(f"truncate order must be an int in [1, {self.order}], got {order!r}")
        return HyperTensor(self._coeffs[: order + 1])

    def _check_j(self, j: int) -> int:
        if isinstance(j, bool) or not isinstance(j, int) or not 0 <= j <= self.order:
            raise IndexError(f"coefficient index must be an int in [0, {self.order}], got {j!r}")
        return j

    def __repr__(self, *, tensor_contents: Any = None) -> str:  # type: ignore[override]
        return (
            f"HyperTensor(order={self.order}, shape={tuple(self.shape)}, dtype={self.dtype}, "
            f"device={self.device},\n  coeffs={self._coeffs!r})"
        )

    def __format__(self, spec: str) -> str:
        if spec:
            raise TypeError(
                f"torch_hyper: format spec {spec!r} on a HyperTensor would show one number and "
                "drop its derivatives; format x.primal or x.derivatives() instead"
            )
        return repr(self)

    def __reduce_ex__(self, proto: Any) -> Any:
        return (HyperTensor, (self._coeffs,))

    def __deepcopy__(self, memo: dict[int, Any]) -> HyperTensor:
        out = HyperTensor(copy.deepcopy(self._coeffs, memo))
        memo[id(self)] = out
        return out

    # ------------------------------------------------------------------- dispatching
    @classmethod
    def __torch_function__(cls, func, types, args=(), kwargs=None):  # type: ignore[override]
        kwargs = kwargs or {}
        impl = _TABLE.get(func)
        if impl is not None:
            if "out" in kwargs and func not in _TAKES_OUT:
                if kwargs["out"] is not None:
                    raise NotImplementedError(
                        f"torch_hyper: {_user_name(func)}(..., out=) is not supported for "
                        "HyperTensor; assign the result instead"
                    )
                kwargs = {k: v for k, v in kwargs.items() if k != "out"}
            if kwargs and not _OPERAND_NAMES.isdisjoint(kwargs) and func not in _NAMED_INPUT:
                args, kwargs = _leading_positional(args, kwargs)
            return impl(*args, **kwargs)
        if func in _METADATA:
            with torch._C.DisableTorchFunctionSubclass():
                return func(*args, **kwargs)
        hint = _REFUSED.get(func)
        if hint is not None:
            raise NotImplementedError(
                f"torch_hyper: {_REFUSED_NAMES.get(func) or _name(func)} {hint}"
            )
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
            "this op has no hypercomplex rule. This happens where torch bypasses "
            "__torch_function__: a HyperTensor passed into or returned from a torch.func "
            "transform (vmap/grad/jacrev: pass x.coeffs across and build HyperTensor(coeffs) "
            "inside), torch.tensor(x) or torch's C++ directly; use x.coeffs there"
        )

    # nn.Parameter(x) marks a custom tensor by setting ``_is_param``: refused here, because
    # optimisers read ``p.grad`` and update ``p`` in place, neither of which exists for a series
    # (e.g. Adam's ``grad * grad`` would be a Cauchy product).
    @property
    def _is_param(self) -> bool:
        return False

    @_is_param.setter
    def _is_param(self, value: bool) -> None:
        if value:
            raise NotImplementedError(
                "torch_hyper: nn.Parameter(HyperTensor) is not supported (optimisers update "
                "p and read p.grad, which a series does not have); register "
                "nn.Parameter(x.coeffs) and build HyperTensor(self.coeffs) in forward"
            )

    def __copy__(self) -> HyperTensor:
        # copy.copy of a plain tensor: a new tensor sharing storage, with its own autograd
        # identity; the same for the coefficient stack (the default would share ``_coeffs``).
        return HyperTensor(copy.copy(self._coeffs))


_lift._HYPER.append(HyperTensor)
# torch.load's default weights_only=True unpickler accepts only registered globals.
torch.serialization.add_safe_globals([HyperTensor])


def _user_name(func: Any) -> str:
    """The spelling a user wrote: ``torch.mm``, where ``resolve_name`` says ``torch.spmm``."""
    own = getattr(func, "__name__", None)
    if own and getattr(torch, own, None) is func:
        return f"torch.{own}"
    return _name(func)


def _name(func: Any) -> str:
    resolved = torch.overrides.resolve_name(func)
    if resolved:
        return resolved
    return getattr(func, "__qualname__", None) or getattr(func, "__name__", None) or repr(func)


# ---------------------------------------------------------------------- construction helpers
def _real_tensor(x: Any, who: str) -> Tensor:
    """``x`` as a real floating tensor for :func:`variable`/:func:`constant` (never lossy)."""
    if isinstance(x, HyperTensor):
        if x._coeffs[1:].count_nonzero().item() != 0:
            raise TypeError(
                f"torch_hyper.{who}(x): x is already a HyperTensor with nonzero higher "
                "coefficients; pass x.primal to start a new series, or use x itself"
            )
        # A hyper constant (e.g. made by a factory inside `with lift(K)`): its value.
        return x._coeffs[0]
    if isinstance(x, Tensor):
        t = x
    elif isinstance(x, complex):
        raise TypeError(f"torch_hyper.{who}: complex input {x!r} is not supported (real series)")
    else:
        t = torch.as_tensor(x)  # a Python float becomes torch's default float dtype
    if t.is_complex():
        raise TypeError(
            f"torch_hyper.{who}: complex input ({t.dtype}) is not supported; the series are "
            "real. Pass x.real and x.imag as two real series if you need both"
        )
    if not t.is_floating_point():
        if isinstance(x, Tensor):
            raise TypeError(
                f"torch_hyper.{who}: needs a floating tensor, got {t.dtype}; convert it first "
                "(x.double() or x.float())"
            )
        t = torch.as_tensor(float(x))  # a Python int: as torch.tensor(float(x))
    return t


@no_lift
def variable(t0: Tensor | float, order: int = 4) -> HyperTensor:
    """The seed ``t0 + e``: evaluating ``f`` at it gives all derivatives of ``f`` (eq. (36)).

    Args:
        t0: (*shape) real floating time value(s); a Python number becomes a 0-d tensor as
            ``torch.tensor(float(t0))`` makes it. A hyper constant (a factory output under
            ``lift``) gives its value.
        order: truncation order K >= 1.

    Returns:
        HyperTensor (*shape) with coefficients ``[t0, 1, 0, ..., 0]``.
    """
    check_order(order)
    t = _real_tensor(t0, "variable")
    # one concatenation: [t0, 1, 0, ..., 0]
    ones = torch.ones_like(t).unsqueeze(0)
    c = torch.cat([t.unsqueeze(0), ones, t.new_zeros((order - 1,) + t.shape)], 0)
    return HyperTensor(c)


@no_lift
def constant(x: Tensor | float, order: int = 4) -> HyperTensor:
    """A hyper constant: ``x`` (*shape, real floating) with all higher coefficients zero."""
    check_order(order)
    return HyperTensor(S.constant(_real_tensor(x, "constant"), order))
