"""Tensors a module keeps between calls (caches of constants), made plain whatever the mode.

A constant cached on its first call is used by every later one, so it must not carry the mode
of that first call:

* made under ``torch.inference_mode()`` it is an inference tensor, which cannot be saved for
  backward or written outside inference mode;
* made inside a ``torch.func`` transform (``grad``, ``jacfwd``, ``hessian``) even a factory's
  result is a wrapper of that transform's level. Once the transform has returned, the wrapper
  has escaped, and a later transform trips over it (functorch's internal assert
  ``level <= current_level``).

:func:`building_constants` is the context to build such tensors in.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

__all__ = ["building_constants"]


@contextlib.contextmanager
def building_constants() -> Iterator[None]:
    """Build tensors kept past this call: outside inference mode and any ``torch.func``
    transform, so that they are plain tensors. Their inputs must be plain tensors as well (a
    module's own attributes), not values of the caller's computation."""
    with torch.inference_mode(False), torch._C._DisableFuncTorch():
        yield
