"""The tape-slot pool of the fast Theorem-2 backward (``torch_hyper.chain._pool``).

Every gradient is compared with reverse-mode autograd through the out-of-place twin (independent
of the plan, the slots and the adjoint). The cases are the ones where a slot could hand a chunk
another call's or another chunk's tape: slots reused across calls of different batch sizes, a
budget that fits only some chunks, pending graphs whose slots were taken by later calls, two
chains sharing the budget, and a pending single-chunk call whose buffers a slot's recompute
overwrites.
"""

from __future__ import annotations

import pytest
import torch

import torch_hyper.chain._backward as backward
from tests._chains import count_runs
from tests._chains import random_chain as _chain
from tests._chains import rel as _rel
from torch_hyper.chain import ScrewChain, theorem2_coeffs
from torch_hyper.chain._pool import held_bytes

F64 = torch.float64


class _Call:
    """One fast forward kept pending (graph alive), with the twin's gradient as reference."""

    def __init__(self, chain: ScrewChain, batch: int, seed: int, order: int = 4, chunk=16):
        gen = torch.Generator().manual_seed(seed)
        n = chain.dof
        qc = torch.randn(order + 1, batch, n, generator=gen, dtype=F64)
        wh = torch.randn(order + 1, batch, 3, 4, generator=gen, dtype=F64)
        wp = torch.randn(batch, 3, 4, generator=gen, dtype=F64)
        axes, points, _, consts = chain._consts(F64, torch.device("cpu"))
        self.x = qc.clone().requires_grad_(True)
        rev = chain._revolute
        hc, pose = theorem2_coeffs(self.x, axes, points, rev, consts=consts, chunk=chunk)
        self.loss = (hc * wh).sum() + (pose * wp).sum()
        y = qc.clone().requires_grad_(True)
        th, tp = backward._twin(y, consts)
        (self.ref,) = torch.autograd.grad((th * wh).sum() + (tp * wp).sum(), y)

    def check(self, retain: bool = False) -> None:
        (g,) = torch.autograd.grad(self.loss, self.x, retain_graph=retain)
        assert _rel(g, self.ref) < 1e-12


def test_slots_reused_across_calls_of_different_batch_sizes():
    """Calls of 50, 100, 37 and 64 samples in chunks of 16 lanes share one plan's slots."""
    chain = _chain(5, seed=1, prismatic=(2,))
    for seed, batch in enumerate([50, 100, 37, 64, 100]):
        _Call(chain, batch, seed).check()
    assert 0 < held_bytes() <= backward.SAVE_BYTES


def test_budget_for_some_chunks_only(monkeypatch):
    """A budget of two slots: 4 chunks keep 2 tapes plus the last, the other one reruns."""
    chain = _chain(4, seed=2)
    probe = chain._consts(F64, torch.device("cpu"))[3].plan(4, 16)
    monkeypatch.setattr(backward, "SAVE_BYTES", 2 * probe.tape_nbytes)
    runs = count_runs(monkeypatch, chain, 4)
    call = _Call(chain, 60, seed=3)
    assert len(runs) == 4  # the forward
    call.check()
    assert runs[4:] == ["rerun"]  # one rerun in the backward
    assert held_bytes() <= backward.SAVE_BYTES


@pytest.mark.parametrize("reverse", [False, True])
def test_pending_graphs_whose_slots_later_calls_took(reverse):
    """Three forwards on one plan before any backward: only the last call's slots are its own;
    the others rerun (their slots' stamps changed); a retained graph's second backward too."""
    chain = _chain(5, seed=4, prismatic=(0, 3))
    calls = [_Call(chain, batch, seed) for seed, batch in enumerate([70, 40, 64])]
    for call in reversed(calls) if reverse else calls:
        call.check(retain=True)
    for call in calls:
        call.check()


def test_two_chains_share_the_budget(monkeypatch):
    """A budget of three slots for two chains of 4 chunks each: the second call evicts the
    first's slots from the pool, but the first's pending graph still holds (and uses) them."""
    a, b = _chain(4, seed=5), _chain(6, seed=6, prismatic=(1, 4))
    probe = b._consts(F64, torch.device("cpu"))[3].plan(4, 16)
    monkeypatch.setattr(backward, "SAVE_BYTES", 3 * probe.tape_nbytes)
    for order in ([0, 1, 2, 3], [3, 2, 1, 0], [1, 0, 3, 2]):
        calls = [_Call(a, 64, 1), _Call(b, 64, 2), _Call(a, 50, 3), _Call(b, 33, 4)]
        for i in order:
            calls[i].check()
        assert held_bytes() <= backward.SAVE_BYTES


@pytest.mark.parametrize("first", ["many", "single"])
def test_slot_recompute_does_not_spoil_a_pending_single_chunk_call(first):
    """A call of one full chunk keeps its tape in the root plan's buffers, which the slots of
    another call on the same plan share: that call's backward (recomputing its chunks in those
    buffers) must not leave the single call's backward reading them."""
    chain = _chain(5, seed=7, prismatic=(2,))
    many = _Call(chain, 64, seed=1)  # 4 chunks of 16 lanes: 3 slots
    single = _Call(chain, 16, seed=2)  # one chunk of 16 lanes: the root plan only
    for call in (many, single) if first == "many" else (single, many):
        call.check()


@pytest.mark.parametrize("order", [0, 1, 3, 6])
def test_slots_every_order_and_float32(order):
    """Orders 0 (poses only) to 6, float64 and float32 (vs the float32 twin)."""
    chain = _chain(6, seed=order, prismatic=(1,))
    _Call(chain, 45, seed=order, order=order).check()
    gen = torch.Generator().manual_seed(order)
    qc = torch.randn(order + 1, 45, 6, generator=gen, dtype=torch.float32)
    wh = torch.randn(order + 1, 45, 3, 4, generator=gen, dtype=torch.float32)
    axes, points, _, consts = chain._consts(torch.float32, torch.device("cpu"))
    grads = []
    for route in ("fast", "twin"):
        x = qc.clone().requires_grad_(True)
        if route == "fast":
            hc, pose = theorem2_coeffs(x, axes, points, chain._revolute, consts=consts, chunk=16)
        else:
            hc, pose = backward._twin(x, consts)
        grads.append(torch.autograd.grad((hc * wh).sum() + pose.sum(), x)[0])
    assert _rel(*grads) < 2e-5


@pytest.mark.parametrize("order", [1, 2, 4, 6])
@pytest.mark.parametrize("prismatic", [(), (0,), (0, 2, 3)])
def test_rerun_route_joint_mixes(order, prismatic, monkeypatch):
    """No slots (budget 0): every chunk but the last reruns its tape (hyper screws, no
    last joint) in the backward; all-revolute and prismatic-first chains, every order."""
    monkeypatch.setattr(backward, "SAVE_BYTES", 0)
    chain = _chain(4, seed=order, prismatic=prismatic)
    for batch, chunk in ((37, 3), (50, 16)):
        _Call(chain, batch, seed=batch, order=order, chunk=chunk).check()


def test_backward_in_another_thread_reruns():
    """A backward run in another thread than its forward (another thread's plan) ignores the
    forward thread's slots and reruns: still the twin's gradient, and so is the next call."""
    import threading

    chain = _chain(4, seed=9, prismatic=(1,))
    call = _Call(chain, 64, seed=5)
    errors = []

    def work():
        try:
            call.check()
        except AssertionError as exc:  # pragma: no cover - reported below
            errors.append(exc)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert not errors
    _Call(chain, 64, seed=6).check()
