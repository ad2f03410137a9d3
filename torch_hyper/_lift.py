"""Lift mode: float tensors made by torch factories become hyper constants of one order.

Third-party code (pytorch-kinematics among it) builds transforms by allocating a buffer with
``torch.zeros``/``eye``/... and writing joint-dependent values into it. Under :func:`lift` those
buffers are HyperTensors, so writing hyper values into them keeps every coefficient.

This module sits below the tensor type (``_tensor`` imports it for :func:`no_lift`); the
HyperTensor class registers itself in :data:`_HYPER` when it is defined, so no import cycle.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator
from typing import Any

import torch
from torch import Tensor
from torch.overrides import TorchFunctionMode

from . import _series as S

__all__ = ["LiftMode", "lift", "suspend_lift", "no_lift"]

# The HyperTensor class, appended by torch_hyper._tensor at import.
_HYPER: list[type] = []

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

    Integer and boolean factories are left alone (index buffers stay plain).
    """

    def __init__(self, order: int) -> None:
        super().__init__()
        S.check_order(order)
        self.order = order

    def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[override]
        kwargs = kwargs or {}
        hyper = _HYPER[0]
        if func == _REQUIRES_GRAD_GET and args and isinstance(args[0], hyper):
            # Third-party code tests `x.requires_grad` to pick a custom autograd.Function
            # (pytorch-kinematics' default analytical_grad=True path runs FK on x.detach() and
            # attaches a first-order backward). A custom Function never sees the coefficient
            # graph of a HyperTensor, so that shortcut would drop gradients silently. The wrapper
            # is never an autograd node, so under lift it reports False; `x.coeffs.requires_grad`
            # still tells the truth.
            return False
        out = func(*args, **kwargs)
        if func in _FACTORIES and isinstance(out, Tensor) and not isinstance(out, hyper):
            if out.is_floating_point():
                return hyper(S.constant(out, self.order))
        return out


def lift(order: int) -> LiftMode:
    """Context manager: ``with torch_hyper.lift(K):`` lifts float factory outputs to order K.

    Example:
        >>> with torch_hyper.lift(4):
        ...     m = torch.zeros(3, 3, dtype=torch.float64)  # a HyperTensor of order 4
        ...     m[0, 0] = torch.sin(torch_hyper.variable(0.0, 4))
    """
    return LiftMode(order)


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
