"""Large buffers reused across calls once nothing outside this pool refers to their memory.

Fresh memory is paid for in page faults on first touch, and on a virtual machine they are
dear: on the 2-core test machine (a microVM) writing a fresh 10 MB gradient chunk by chunk took
4-15 ms in a backward of 140 ms, a reused one 0.3 ms. The kernels' results and gradients
that are that large come from here: :func:`reusable` hands back an earlier call's buffers of
the same shapes when their storage's use count shows that only the pool holds them (a result
or gradient still held anywhere, as a view, a ``.grad``, in an autograd graph or a numpy
array, keeps the count up and is never reused), else fresh ones. Nor is a buffer whose CPU
storage has been moved to shared memory (``share_memory_()``, which ``torch.multiprocessing``
does to a tensor it sends to another process): the receiver maps the same pages under a
storage of its own, which this process's use count does not see (:func:`is_free`). Small
buffers (below :data:`MIN_BYTES`) are always fresh: malloc serves them from memory already
touched; so are very large ones (above :data:`MAX_BYTES`), which the pool would keep in memory.

A caller that keeps the buffers it was handed beyond its call (rather than views of them)
must not rely on the use count alone while it keeps them: the pool's own tensors add nothing
to it.

A gradient handed to autograd should be ``buf.detach()`` (a new tensor on the same memory):
autograd then keeps it as the leaf's ``.grad`` instead of cloning it (it clones a gradient
tensor that someone else, here the pool, also holds).
"""

from __future__ import annotations

import mmap
import sys
import threading
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

__all__ = [
    "MAX_BYTES",
    "MIN_BYTES",
    "PLAN_BYTES",
    "PLANS_MAX",
    "POOL_BYTES",
    "lazy_zeros",
    "release",
    "is_free",
    "reusable",
    "storage_bytes",
    "trim",
    "use_count",
]


def use_count(t: Tensor) -> int:
    """References to ``t``'s storage (tensors, views, autograd, numpy), plus the query's own."""
    return int(torch._C._storage_Use_Count(t.untyped_storage()._cdata))


#: bytes the cached plans of one chain (or adjoints of one tree kernel) may hold together
#: beyond their newest ``keep`` (:func:`trim`): many small plans (a training loop's odd batch
#: sizes, several orders) stay built, while the count alone would rebuild them on every call
PLAN_BYTES = 64 << 20

#: most cached plans per cache (:func:`trim` with a budget)
PLANS_MAX = 32


def trim(cache: dict[Any, Any], keep: int, budget: int = 0) -> None:
    """Drop the oldest entries of an insertion-ordered ``cache`` beyond its last ``keep``.

    With a ``budget`` (bytes), older entries stay too, newest first, while the entries kept
    hold at most ``budget`` bytes together (each entry's ``nbytes`` attribute, see
    :func:`storage_bytes`) and number at most :data:`PLANS_MAX`: cycling through five batch
    sizes of about 100 samples rebuilt the iiwa 7's plan on every call (0.39 -> 3.0 ms a call)
    when four entries were kept whatever their size.

    Safe while other threads add and drop entries of their own: the keys are read in one step
    (``list`` of a dict runs under the GIL) and an entry another thread dropped first is
    skipped (``next(iter(d))`` then ``pop`` could raise ``KeyError`` or ``RuntimeError``).
    """
    if len(cache) <= keep:
        return
    keys = list(cache)
    stay = keep
    if budget:
        total = 0
        for i, k in enumerate(reversed(keys)):
            total += int(getattr(cache.get(k), "nbytes", 0))
            if i >= keep and (total > budget or i >= PLANS_MAX):
                break
            stay = i + 1
    for k in keys[: max(len(keys) - stay, 0)]:
        cache.pop(k, None)


def storage_bytes(obj: object) -> int:
    """Bytes of the distinct storages of the tensors an object holds in its attributes and in
    lists, tuples and dicts of them (not in other objects it refers to)."""
    seen: set[int] = set()

    def walk(x: Any, depth: int) -> int:
        if isinstance(x, Tensor):
            s = x.untyped_storage()
            if s.data_ptr() in seen or x.device.type == "meta":
                return 0
            seen.add(s.data_ptr())
            return int(s.nbytes())
        if depth > 3:
            return 0
        if isinstance(x, dict):
            return sum(walk(v, depth + 1) for v in x.values())
        if isinstance(x, (list, tuple)):
            return sum(walk(v, depth + 1) for v in x)
        return 0  # other objects (the chain or kernel a plan refers to) are not its own

    return sum(walk(v, 0) for v in vars(obj).values())


def is_free(t: Tensor) -> bool:
    """Whether nothing but the pool (and this query) refers to ``t``'s memory.

    Its storage's use count is :data:`SOLE` and, on the CPU, the storage is not in shared
    memory: a tensor sent to another process (``torch.multiprocessing``, a ``DataLoader``
    worker's result) is moved there and the other process maps the same pages under a storage
    of its own, so writing into it would change the receiver's tensor.
    """
    s = t.untyped_storage()
    if torch._C._storage_Use_Count(s._cdata) != SOLE:
        return False
    return t.device.type != "cpu" or not s.is_shared()


try:  # what a tensor nobody else shares storage with reports (the query holds one reference)
    SOLE = use_count(torch.empty(1))
except (AttributeError, RuntimeError):  # pragma: no cover - private API gone: no reuse
    SOLE = -1

#: buffer sets smaller than this are allocated fresh (no pool lookup)
MIN_BYTES = 1 << 20

#: buffer sets larger than this are allocated fresh too: a pooled set is memory kept after the
#: call (a gradient added into an existing ``.grad`` stays in the pool), and from this size on
#: the work that fills a buffer outweighs its page faults
MAX_BYTES = 16 << 20

#: most bytes the pool keeps after the calls that used it return (all threads together)
POOL_BYTES = 128 << 20

_POOL: OrderedDict[tuple[object, ...], list[Tensor]] = OrderedDict()
_LOCK = threading.Lock()


def reusable(
    tag: str, shapes: Sequence[tuple[int, ...]], like: Tensor, slots: int = 1
) -> list[Tensor]:
    """Uninitialised buffers of ``shapes`` (dtype and device of ``like``) for ``tag``.

    An earlier call's set of the same tag, shapes, dtype, device and thread when nothing
    outside the pool refers to any of them any more, else a fresh set (kept for the next call
    within :data:`POOL_BYTES`, least recently used dropped first). Sets outside
    [:data:`MIN_BYTES`, :data:`MAX_BYTES`] are always fresh and not kept.

    ``slots`` > 1 keeps up to that many sets of the tag, for callers of which several results
    are alive at once (one gradient per frame until the kernel's backward reads them all):
    the first free one is handed back, a fresh one fills an empty slot, and with every slot
    busy the set is fresh and not kept.
    """
    nbytes = sum(_numel(s) for s in shapes) * like.element_size()
    if not MIN_BYTES <= nbytes <= MAX_BYTES or SOLE < 0:
        return [like.new_empty(s) for s in shapes]
    base = (tag, threading.get_ident(), like.dtype, like.device, tuple(map(tuple, shapes)))
    with _LOCK:
        got: list[Tensor] | None = None
        key: tuple[object, ...] = base
        for slot in range(slots):
            key = base if slot == 0 else base + (slot,)
            old = _POOL.pop(key, None)
            if old is None:
                break  # an empty slot: a fresh set goes there
            if all(is_free(b) for b in old):
                got = old
                break
            if slots == 1:
                break  # the one slot is busy: a fresh set replaces it
            _POOL[key] = old  # busy: stays pooled for a later call
        else:  # every slot busy: a fresh set, not kept
            with torch.inference_mode(False):
                return [like.new_empty(s) for s in shapes]
        if got is None:
            with torch.inference_mode(False):  # the buffers outlive an inference_mode block
                got = [like.new_empty(s) for s in shapes]
        _POOL[key] = got  # most recent last
        total = sum(_set_bytes(v) for v in _POOL.values())
        while total > POOL_BYTES and len(_POOL) > 1:
            total -= _set_bytes(_POOL.popitem(last=False)[1])
    return got


def lazy_zeros(shape: tuple[int, ...], like: Tensor) -> Tensor:
    """Zeros of ``shape`` (dtype and device of ``like``, contiguous) that cost the pages written.

    On Linux CPU from :data:`MIN_BYTES`: a fresh private anonymous mapping, whose pages the
    kernel zero-fills on first touch (huge pages where it can), returned to the system when the
    tensor's storage dies. A tensor that is zero but for a few columns then costs those columns,
    not a memset of the whole: an origin penalty's cotangents of the 29 frames of the benchmark
    tree at B = 1e4 (186 MB, 7 MB of it written) take 0.2 ms instead of 21 ms for zeroing a
    pooled buffer. Elsewhere ``torch.zeros``.
    """
    numel = _numel(shape)
    nbytes = numel * like.element_size()
    if like.device.type != "cpu" or nbytes < MIN_BYTES or not sys.platform.startswith("linux"):
        return torch.zeros(shape, dtype=like.dtype, device=like.device)
    try:
        mem = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE)
    except (OSError, ValueError):  # no address space or map left (strict overcommit, limits)
        return torch.zeros(shape, dtype=like.dtype, device=like.device)
    advice = getattr(mmap, "MADV_HUGEPAGE", None)
    if advice is not None:
        try:
            mem.madvise(advice)
        except OSError:  # pragma: no cover - a kernel without transparent huge pages
            pass
    # the storage keeps the mapping alive (frombuffer holds a reference to it)
    return torch.frombuffer(mem, dtype=like.dtype, count=numel).view(shape)


def release() -> None:
    """Drop every pooled buffer (held results and gradients keep theirs)."""
    with _LOCK:
        _POOL.clear()


def _numel(shape: Sequence[int]) -> int:
    n = 1
    for d in shape:
        n *= d
    return n


def _set_bytes(bufs: list[Tensor]) -> int:
    return sum(b.numel() * b.element_size() for b in bufs)
