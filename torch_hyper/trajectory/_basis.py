"""Cache of trajectory bases: the fixed linear map from a family's parameters to its values.

Every family in :mod:`torch_hyper.trajectory` is linear in its parameters: at a fixed (hyper or
plain) time ``t``, ``q(t) = B(t) @ P`` with ``P`` the ``(p, n)`` parameter matrix (control
points, polynomial or Fourier coefficients, ...) and ``B(t)`` the ``(K+1, *T, p)`` coefficient
stack of the family evaluated for unit parameters (``P = I``). :class:`BasisCache` keeps
``B(t)`` per family structure and per time, so that an optimiser that re-evaluates a trajectory
on the same time grid pays one matrix product (and its transpose in the backward pass) instead
of the hyper-arithmetic evaluation.

A B-spline also stores a *banded* basis (:mod:`._banded`): per sample only the ``d+1`` non-zero
weights of a degree-``d`` spline, with the layout that contracts them; such an entry is a tuple
of tensors, counted by its total number of elements.

Keys are safe: an entry matches only a family of the same structure (type, sizes, duration,
policies, parameter dtype and device) and a time of the same kind (hyper or plain), shape,
dtype, device and *values* (every coefficient compared exactly with :func:`torch.equal`), so
changing the times, in place or not, builds a new basis.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable
from typing import TypeVar

import torch
import torch.autograd.forward_ad as fwAD
from torch import Tensor

from .._constants import building_constants

__all__ = [
    "BasisCache",
    "BASIS_CACHE",
    "MAX_BANDED_ENTRY_ELEMENTS",
    "cache_blocker",
    "differentiated_reason",
    "plain_value",
]

#: largest basis kept (elements; 16 MiB in float64); larger ones take the hyper-arithmetic route
MAX_ENTRY_ELEMENTS = 1 << 21
#: total elements kept over all entries (64 MiB in float64)
MAX_TOTAL_ELEMENTS = 1 << 23
#: largest banded B-spline basis kept: the whole cache (a 1e5-sample order-4 septic grid is about
#: 5e6 elements); a larger one is rebuilt at each call, still without hyper arithmetic's backward
MAX_BANDED_ENTRY_ELEMENTS = MAX_TOTAL_ELEMENTS
#: entries kept (least recently used dropped first)
MAX_ENTRIES = 32

#: a stored basis: one tensor (dense) or a tuple of tensors (banded)
Entry = Tensor | tuple[Tensor, ...]
E = TypeVar("E", Tensor, tuple[Tensor, ...])


def _tensors(entry: Entry) -> tuple[Tensor, ...]:
    return entry if isinstance(entry, tuple) else (entry,)


def _numel(entry: Entry) -> int:
    return sum(x.numel() for x in _tensors(entry))


def _plain_detached(entry: E) -> E:
    if isinstance(entry, tuple):
        return tuple(plain_value(x.detach()) for x in entry)
    return plain_value(entry.detach())


def differentiated_reason(t: Tensor) -> str | None:
    """Why a derivative with respect to the time coefficients ``t`` may be taken, or None.

    The basis is a non-linear function of ``t``: contracting a constant basis would drop the
    derivative with respect to ``t``, so such times take the hyper-arithmetic route. Every level
    of ``torch.func`` wrapping is inspected (a time created inside ``torch.func.grad`` is wrapped
    without being differentiated; one batched by ``vmap`` has no single value to cache).
    """
    f = torch._C._functorch
    x = t
    while True:
        if f.is_batchedtensor(x):
            return "the time is batched by torch.func.vmap"
        if x.requires_grad and (torch.is_grad_enabled() or f.is_functorch_wrapped_tensor(x)):
            return "the time requires grad"
        if fwAD.unpack_dual(x).tangent is not None:
            return "the time carries a forward-mode tangent"
        if not f.is_functorch_wrapped_tensor(x):
            return None
        x = f.get_unwrapped(x)


def plain_value(t: Tensor) -> Tensor:
    """The plain tensor under any ``torch.func`` wrappers (for a time that is not differentiated,
    see :func:`differentiated_reason`): safe to keep after the transform has returned."""
    f = torch._C._functorch
    while f.is_functorch_wrapped_tensor(t):
        t = f.get_unwrapped(t)
    return t


def cache_blocker() -> str | None:
    """Why no basis can be looked up or stored now, or None."""
    if torch.is_inference_mode_enabled():
        return "in inference mode (a basis built there cannot be reused under autograd)"
    return None


class BasisCache:
    """A small least-recently-used store of bases, keyed by structure and time values.

    Args:
        max_entries: entries kept.
        max_entry_elements: a basis larger than this is not stored.
        max_total_elements: elements kept over all entries.
    """

    def __init__(
        self,
        max_entries: int = MAX_ENTRIES,
        max_entry_elements: int = MAX_ENTRY_ELEMENTS,
        max_total_elements: int = MAX_TOTAL_ELEMENTS,
    ) -> None:
        self.max_entries = max_entries
        self.max_entry_elements = max_entry_elements
        self.max_total_elements = max_total_elements
        self._entries: list[tuple[Hashable, Tensor, Entry]] = []  # oldest first
        self._total = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        """Drop every entry."""
        with self._lock:
            self._entries.clear()
            self._total = 0

    # under torch.compile the lookup runs eagerly (a graph break): it compares tensor values
    @torch.compiler.disable
    def get(
        self,
        key: Hashable,
        t: Tensor,
        build: Callable[[], E],
        *,
        max_elements: int | None = None,
    ) -> E:
        """The basis stored for ``(key, t)``, else ``build()`` (stored when small enough).

        Args:
            key: the family's structure (hashable, compared with ``==``).
            t: (K+1, *T) hyper-time coefficients or (*T) plain times; not differentiated
                (see :func:`differentiated_reason`).
            build: computes the basis (a tensor or a tuple of tensors) for ``t``; an exception
                propagates and stores nothing.
            max_elements: largest entry (basis and stored time, elements) kept; default
                ``max_entry_elements``.

        Returns:
            The basis (do not modify it in place: it is shared).
        """
        full_key = (key, tuple(t.shape), t.dtype, t.device)
        with self._lock:
            for i in range(len(self._entries) - 1, -1, -1):
                k, stored, basis = self._entries[i]
                if k == full_key and torch.equal(stored, t):
                    if i != len(self._entries) - 1:
                        self._entries.append(self._entries.pop(i))
                    self.hits += 1
                    return basis  # type: ignore[return-value]  # the key fixes the kind
            self.misses += 1
        with torch.no_grad():
            # inside torch.func.grad even constants come back wrapped: keep the plain value
            built = _plain_detached(build())
        size = _numel(built) + t.numel()
        bound = self.max_entry_elements if max_elements is None else max_elements
        if size <= min(bound, self.max_total_elements):
            with building_constants():  # a clone inside torch.func.grad is a wrapper again
                stored = plain_value(t).detach().clone()
            with self._lock:
                self._entries.append((full_key, stored, built))
                self._total += size
                while self._entries and (
                    len(self._entries) > self.max_entries or self._total > self.max_total_elements
                ):
                    _, old_t, old_b = self._entries.pop(0)
                    self._total -= old_t.numel() + _numel(old_b)
        return built


#: the cache the trajectory families share
BASIS_CACHE = BasisCache()
