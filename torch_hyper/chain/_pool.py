"""A bounded pool of tape slots for the fast backward (:mod:`._backward`).

The backward of a chunk needs the forward's tape of that chunk (the hyper screws of the joints
and the plain end pose, :meth:`._plan._Plan._build_tape`). A tape slot is a
:class:`._plan._Plan` that owns only those buffers and shares every scratch buffer with its
root plan, so the forward of a chunk writes its tape straight into the slot (no copy) and the
slot's adjoint reads it in place.

Slots are allocated once and kept for the next call of the same plan: a fresh allocation of
several MB is a fresh mmap whose page faults cost about as much as the recomputation that the
slot saves. The bytes held by all slots of all plans stay within a budget
(``SAVE_BYTES`` of :mod:`._backward`): a plan asking for more takes them from the plans used
least recently; chunks without a slot recompute in the backward.
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict

import torch

from . import _plan
from ._plan import _Plan

_LOCK = threading.Lock()
#: plans holding slots, least recently used first
_HOLDERS: OrderedDict[int, weakref.ref[_Plan]] = OrderedDict()


def _held(skip: _Plan | None) -> int:
    total = 0
    for key, ref in list(_HOLDERS.items()):
        plan = ref()
        if plan is None:
            del _HOLDERS[key]
        elif plan is not skip:
            total += len(plan.slots) * plan.tape_nbytes
    return total


def tape_slots(plan: _Plan, count: int, budget: int) -> list[_Plan]:
    """Up to ``count`` tape slots of ``plan``, all slots of all plans within ``budget`` bytes.

    Args:
        plan: a root plan (from :meth:`._plan._ChainConsts.plan`).
        count: slots wanted (chunks of one call whose tape is kept).
        budget: bytes all slots may hold together.

    Returns:
        ``min(count, budget // plan.tape_nbytes)`` slots, reused from earlier calls where
        possible; the caller owns them until its backward (they may be handed to later calls).
    """
    if plan.root is not plan:
        raise ValueError("tape slots belong to a root plan")
    per = max(plan.tape_nbytes, 1)
    limit = max(0, budget // per)
    count = max(0, min(count, limit))
    with _LOCK:
        _HOLDERS.pop(id(plan), None)
        del plan.slots[limit:]  # a smaller budget than before
        if len(plan.slots) < count:
            # free the least recently used plans' slots until this plan's fit
            room = budget - count * per
            for key, ref in list(_HOLDERS.items()):
                if _held(plan) <= room:
                    break
                other = ref()
                if other is not None:
                    other.slots = []
                _HOLDERS.pop(key, None)  # (``_held`` drops dead entries itself)
            count = min(count, max(0, (budget - _held(plan)) // per))
            with torch.inference_mode(False):  # slots outlive an inference_mode block
                while len(plan.slots) < count:
                    plan.slots.append(_Plan(plan.cst, plan.order, plan.b, root=plan))
        if plan.slots:
            _HOLDERS[id(plan)] = weakref.ref(plan)
        return plan.slots[:count]


def held_bytes() -> int:
    """Bytes held by all tape slots now (for tests and benchmarks)."""
    with _LOCK:
        return _held(None)


def release() -> None:
    """Drop every tape slot and every cached plan of every chain (rebuilt on the next call).

    A backward still pending keeps the slots and plan of its forward alive and stays exact (it
    recomputes what a released plan no longer holds).
    """
    with _LOCK:
        for ref in _HOLDERS.values():
            plan = ref()
            if plan is not None:
                plan.slots = []
        _HOLDERS.clear()
    for cst in list(_plan._LIVE):
        cst._plans.clear()
