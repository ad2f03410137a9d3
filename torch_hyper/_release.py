"""Release the buffers the kernels keep between calls (:func:`release_buffers`)."""

from __future__ import annotations

from . import _reuse
from .chain import _pool
from .pk import _tree
from .trajectory import BASIS_CACHE

__all__ = ["release_buffers"]


def release_buffers() -> None:
    """Free the memory the kernels keep for the next call, now.

    The serial Theorem-2 kernel keeps its preallocated plans and the tape slots of its fast
    backward (up to ``torch_hyper.chain.SAVE_BYTES``, 64 MB), the frame-tree kernel its plans
    and a pool of result blocks (up to 256 MB), both kernels a pool of large gradients and
    one-frame results (``torch_hyper._reuse``, up to 128 MB), the trajectory families their
    cached bases (``BASIS_CACHE``, up to 64 MiB): reused by the next call of the same shape,
    released only when the robot is dropped. This drops them all; the next call rebuilds what
    it needs (one allocation each, so the first call after it is slower). Results already
    returned and backward passes still pending keep their own buffers and stay exact. Call it
    while no other thread is computing with the library.
    """
    _pool.release()
    _tree.release()
    _reuse.release()
    BASIS_CACHE.clear()
