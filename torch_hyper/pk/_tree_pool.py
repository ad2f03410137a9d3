"""Memory of the frame-tree kernel: result blocks reused across calls once the caller dropped
them, chunks of samples, the buffers of a level plan's products, fused op runs."""

from __future__ import annotations

import functools
import math
import threading
import weakref
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import pytorch_kinematics as pk
import torch
from torch import Tensor

from .._reuse import is_free

__all__ = [
    "KERNELS_MAX",
    "chunking",
    "forward_plan",
    "fuse",
    "hold_kernel",
    "level_buffers",
    "output_blocks",
]

#: chains that keep their kernel (its plans and result pools) cached: pk's own ``lru_cache``
#: on ``Chain.get_joint_parameter_names`` keeps up to 128 chains alive after their user drops
#: them, and with them their kernels (about 340 MB for a 101-joint tree at 1500 samples)
KERNELS_MAX = 8
_HOLDERS: OrderedDict[int, weakref.ref[pk.Chain]] = OrderedDict()  # least recently used first
_HOLDERS_LOCK = threading.Lock()


def _forget(key: int, dead: weakref.ref[pk.Chain]) -> None:
    """A dropped chain's entry (not a newer chain's that got the same id)."""
    if _HOLDERS.get(key) is dead:
        del _HOLDERS[key]


def hold_kernel(chain: pk.Chain, attr: str) -> None:
    """Mark ``chain``'s kernel cache (its attribute ``attr``) as the most recently used; drop
    the caches of the chains used least recently beyond :data:`KERNELS_MAX` (they rebuild on
    their next call; a backward still pending holds what it needs)."""
    with _HOLDERS_LOCK:
        key = id(chain)
        ref = _HOLDERS.pop(key, None)
        if ref is None or ref() is not chain:
            ref = weakref.ref(chain, functools.partial(_forget, key))
        _HOLDERS[key] = ref
        while len(_HOLDERS) > KERNELS_MAX:
            _, old = _HOLDERS.popitem(last=False)
            other = old()
            if other is not None and hasattr(other, attr):
                delattr(other, attr)


def output_blocks(kern: Any, shapes: Sequence[tuple[int, ...]], like: Tensor) -> list[Tensor]:
    """Result blocks of ``shapes`` (dtype and device of ``like``): an earlier call's blocks of
    the same shapes when nothing outside this cache refers to their memory any more, else new
    ones.

    Fresh memory is paid for in page faults on first touch, a large part of the cost at large
    B (all frames of the iiwa 7 at B = 1e4, order 4, are 57 MB: about 20 ms to fill fresh, 6 ms
    reused, on the 2-core test machine); a loop that drops each result before the next call
    reuses it instead. A result still held anywhere (a view, an autograd graph, a numpy array)
    keeps its storage's use count up and is never reused, nor is one sent to another process
    (:func:`torch_hyper._reuse.is_free`). Per kernel and thread the sets of the last
    :data:`_POOL_SETS` distinct shapes are kept (a loop that alternates, say, all frames and
    one frame, or a forward and a forward + backward, reuses each), at most
    :data:`_POOL_BYTES` per kernel in all (every thread's, a finished thread's too), the most
    recent first.
    """
    key = (threading.get_ident(), like.dtype, like.device, tuple(shapes))
    pool = kern._out_pool
    got = pool.pop(key, None)
    if got is None or not all(is_free(b) for b in got):
        with torch.inference_mode(False):  # pooled: a later call outside the block writes them
            got = [like.new_empty(s) for s in shapes]
    pool[key] = got  # most recent last
    # keep the most recent sets within the budget (all threads together) and the last
    # _POOL_SETS of each thread. Other threads add and drop their own sets meanwhile: walk a
    # snapshot of the keys (iterating the dict itself can raise) and drop tolerantly
    total = 0
    sets: dict[object, int] = {}
    for k in reversed(list(pool)):
        bufs = pool.get(k)
        if bufs is None:
            continue
        size = sum(b.numel() * b.element_size() for b in bufs)
        mine = sets.get(k[0], 0)
        if total + size > _POOL_BYTES or mine >= _POOL_SETS:
            pool.pop(k, None)
        else:
            total += size
            sets[k[0]] = mine + 1
    return got


#: most bytes of result blocks kept for reuse per kernel (all threads), and most sets of shapes
#: per thread.
#: The bytes are memory a kernel keeps after its call returns: kept at the first release's
#: 256 MB (a larger pool only helped loops that alternate several big shapes).
_POOL_BYTES = 256 << 20
_POOL_SETS = 3


def chunking(batch: int, limit: int) -> tuple[int, int]:
    """(samples per chunk, padded lanes): equal chunks of at most ``limit`` samples, rounded up
    to 16 lanes (a single chunk is exact)."""
    n_chunks = max(1, math.ceil(batch / limit))
    step = -(-batch // (16 * n_chunks)) * 16 if n_chunks > 1 else max(batch, 1)
    return step, step * n_chunks


Op = tuple[object, tuple[object, ...], dict[str, object]]


def fuse(ops: Sequence[Op]) -> list[Op]:
    """Merge runs of consecutive in-place ``addcmul_`` (same ``value``) and tensor ``add_`` ops
    of an op list into single ``torch._foreach_addcmul_`` / ``_foreach_add_`` calls.

    On the CPU those run their list in order, one in-place op after the other (so an op may
    read what an earlier one in the run wrote), and save about a microsecond of dispatch per
    op, which is most of an op's cost at small batches. Other devices keep the list as it is.
    """
    out: list[Op] = []
    kind: object = None
    run: list[tuple[object, ...]] = []

    def flush() -> None:
        if len(run) == 1:
            f = Tensor.addcmul_ if kind[0] == "addcmul" else Tensor.add_  # type: ignore[index]
            kw = {} if kind[0] == "add" or kind[1] == 1.0 else {"value": kind[1]}  # type: ignore[index]
            out.append((f, run[0], kw))
        elif run:
            cols = [list(c) for c in zip(*run)]
            if kind[0] == "addcmul":  # type: ignore[index]
                out.append((torch._foreach_addcmul_, tuple(cols), {"value": kind[1]}))  # type: ignore[index]
            else:
                out.append((torch._foreach_add_, tuple(cols), {}))
        run.clear()

    for f, args, kw in ops:
        k: object = None
        if all(isinstance(a, Tensor) and a.device.type == "cpu" for a in args):
            if f is Tensor.addcmul_ and len(args) == 3 and set(kw) <= {"value"}:
                k = ("addcmul", float(kw.get("value", 1.0)))  # type: ignore[arg-type]
            elif f is Tensor.add_ and len(args) == 2 and not kw:
                k = ("add", 1.0)
        if k is not None and k == kind:
            run.append(args)
            continue
        flush()
        kind = k
        if k is not None:
            run.append(args)
        else:
            out.append((f, args, kw))
    flush()
    return out


def level_buffers(
    levels: Sequence[tuple[int, int, Any]], parents: Sequence[Sequence[int]]
) -> tuple[list[int | None], list[bool], list[int]]:
    """Buffers of the products ``H`` of a plan run level by level (levels in run order).

    Returns, per level: the level that holds its parents' slots (None: the root, whose ``H``
    is zero), whether it continues its parents' ``H`` in place (it is the last level to read
    them and its joints continue them one to one), and the index of the buffer holding its
    ``H``. A level's ``H`` lives until the last level reading it is done; a new one takes the
    first buffer nothing live holds. Breadth first that is two buffers, alternating; depth
    first (one joint per level) one per branch still to be continued, plus one.
    """
    of_slot = {s: li for li, (i, j, _) in enumerate(levels) for s in range(i + 1, j + 1)}
    plevel: list[int | None] = []
    for li, ps in enumerate(parents):
        src = {of_slot.get(p) for p in ps}
        if len(src) != 1:
            raise RuntimeError(f"internal: level {li} has parents in several levels: {sorted(ps)}")
        plevel.append(src.pop())
    last = {lp: li for li, lp in enumerate(plevel) if lp is not None}
    inplace: list[bool] = []
    hsel: list[int] = []
    owner: list[int] = []  # the level whose H each buffer holds
    for li, lp in enumerate(plevel):
        same = (
            lp is not None
            and last[lp] == li
            and [p - levels[lp][0] - 1 for p in parents[li]]
            == list(range(levels[lp][1] - levels[lp][0]))
        )
        if same and lp is not None:
            buf = hsel[lp]
        else:
            free = [k for k, o in enumerate(owner) if last.get(o, o) < li]
            buf = free[0] if free else len(owner)
            if not free:
                owner.append(li)
        owner[buf] = li
        inplace.append(same)
        hsel.append(buf)
    return plevel, inplace, hsel


def _chain_runs(parents: Sequence[Sequence[int]], start: int) -> list[tuple[int, int, int]]:
    """Runs ``(i, j, p)`` of levels of one joint each, from ``start``: rows ``i:j`` whose
    parents are the slots ``p:p + j - i`` (their poses a view, no gather)."""
    ps = [pl[0] for pl in parents]
    runs: list[tuple[int, int, int]] = []
    i = start
    while i < len(ps):
        j = i + 1
        while j < len(ps) and ps[j] == ps[j - 1] + 1:
            j += 1
        runs.append((i, j, ps[i]))
        i = j
    return runs


#: wide chunks of a tree run depth first (``TreeKernel.wide``); False: breadth first
DEPTH_FIRST = True
#: from this many lanes: below it the depth-first plan's extra torch calls (a level per joint)
#: cost more than its buffers one joint wide save (29-frame tree, order 4, medians of 150
#: interleaved pairs against breadth first: 1.05 at 300 lanes, 1.03 at 600, 0.985 at 1500;
#: 0.86-0.93 at 2000, B = 1e4)
_DEPTH_FIRST_LANES = 1024


def forward_plan(kern: Any, order: int, b: int, frames: tuple[int, ...]) -> Any:
    """The plan (:class:`~torch_hyper.pk._tree_plan._Plan`) of a forward alone (no tape) on
    chunks of ``b`` lanes: on chunks of a tree of at least :data:`_DEPTH_FIRST_LANES` lanes
    (:data:`DEPTH_FIRST`) the level plan of the kernel's depth-first twin, else the kernel's
    own."""
    wide = kern.wide if DEPTH_FIRST and b >= _DEPTH_FIRST_LANES else kern
    return wide.plan(order, b, frames, keep=False)
