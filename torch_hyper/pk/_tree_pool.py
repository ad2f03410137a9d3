"""Result blocks of the frame-tree kernel, reused across calls once the caller dropped them."""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

__all__ = ["chunking", "output_blocks"]


def _use_count(t: Tensor) -> int:
    return int(torch._C._storage_Use_Count(t.untyped_storage()._cdata))


try:  # what a tensor nobody else shares storage with reports (the query holds one reference)
    _SOLE = _use_count(torch.empty(1))
except (AttributeError, RuntimeError):  # pragma: no cover - private API gone: no reuse
    _SOLE = -1


def output_blocks(kern: Any, shapes: Sequence[tuple[int, ...]], like: Tensor) -> list[Tensor]:
    """Result blocks of ``shapes`` (dtype and device of ``like``): the previous call's blocks
    when nothing outside this cache refers to their memory any more, else new ones.

    Fresh memory is paid for in page faults on first touch, a large part of the cost at large
    B (all frames of the iiwa 7 at B = 1e4, order 4, are 57 MB: about 20 ms to fill fresh, 6 ms
    reused, on the 2-core test machine); a loop that drops each result before the next call
    reuses it instead. A result still held anywhere (a view,
    an autograd graph, a numpy array) keeps its storage's use count up and is never reused. At
    most one set of blocks, of at most :data:`_POOL_BYTES`, is kept per kernel and thread.
    """
    key = (threading.get_ident(), like.dtype, like.device, tuple(shapes))
    pool = kern._out_pool
    got = pool.pop(key, None)
    if got is None or not all(_use_count(b) == _SOLE for b in got):
        got = [like.new_empty(s) for s in shapes]
    for k in [k for k in pool if k[0] == key[0]]:
        del pool[k]  # one set per thread
    if sum(math.prod(s) for s in shapes) * like.element_size() <= _POOL_BYTES:
        pool[key] = got
    return got


#: largest result (bytes) whose blocks are kept for reuse
_POOL_BYTES = 256 << 20


def chunking(batch: int, limit: int) -> tuple[int, int]:
    """(samples per chunk, padded lanes): equal chunks of at most ``limit`` samples, rounded up
    to 16 lanes (a single chunk is exact)."""
    n_chunks = max(1, math.ceil(batch / limit))
    step = -(-batch // (16 * n_chunks)) * 16 if n_chunks > 1 else max(batch, 1)
    return step, step * n_chunks
