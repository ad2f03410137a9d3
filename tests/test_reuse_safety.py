"""Reused memory never changes a result, a gradient or a pending backward that someone still
holds, and concurrent use from threads neither raises nor changes a number.

References are independent of the reused path: a clone taken before the later calls, the same
computation on a fresh chain with the pools off (``reusable`` handing fresh buffers), plain
autograd through the out-of-place twin, and single-threaded results.
"""

from __future__ import annotations

import gc
import sys
import threading
import types

import pytest
import torch
from torch.utils.checkpoint import checkpoint

import torch_hyper as th
import torch_hyper._reuse as reuse
import torch_hyper.pk as thpk
from tests._chains import random_chain
from torch_hyper.chain import _frame
from torch_hyper.pk import _tree_pool
from torch_hyper.robots._generate import branched_tree_urdf

F64 = torch.float64
# the end frame's block and H of B_SERIAL samples, order 4, 6 joints: 2 MB, inside the pooled
# range of ``_reuse``; the gradient (5, B_GRAD, 6) too
B_SERIAL, B_GRAD, B_TREE = 2000, 5000, 300

_SERIAL = random_chain(6, seed=2, prismatic=(3,))
_TREE = thpk.build_chain_from_urdf(branched_tree_urdf(0))


def _q(batch: int, n: int, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(5, batch, n, generator=gen, dtype=F64) * 0.6


def _end_frame(q: torch.Tensor) -> torch.Tensor:
    return _SERIAL.hyper_transform_coeffs(q)


def _tree_frame(q: torch.Tensor) -> torch.Tensor:
    out = thpk.forward_kinematics(_TREE, th.HyperTensor.from_coeffs(q))
    return list(out.values())[5].coeffs  # a view of the kernel's result block


_ROUTES = {"end frame": (_end_frame, 6, B_SERIAL), "tree": (_tree_frame, _TREE.n_joints, B_TREE)}


def _receiver(t: torch.Tensor) -> torch.Tensor:
    """What another process gets for ``t`` sent through ``torch.multiprocessing``: ``t``'s
    storage moved to shared memory and mapped again under a storage of its own."""
    t.share_memory_()
    fd, size = t.untyped_storage()._share_fd_cpu_()
    other = torch.UntypedStorage._new_shared_fd_cpu(fd, size)
    return torch.empty(0, dtype=t.dtype).set_(other, t.storage_offset(), t.shape, t.stride())


_LINUX_FD = sys.platform.startswith("linux") and (
    torch.multiprocessing.get_sharing_strategy() == "file_descriptor"
)


@pytest.mark.skipif(not _LINUX_FD, reason="shares by file descriptor (Linux)")
@pytest.mark.parametrize("route", list(_ROUTES))
def test_a_result_sent_to_another_process_is_not_overwritten_by_later_calls(route):
    """A result put on a ``torch.multiprocessing`` queue and then dropped by the sender: the
    receiver's tensor maps the same pages, which the sender's pool must not hand to its next
    call (the use count of the sender's storage no longer shows the receiver)."""
    fwd, n, batch = _ROUTES[route]
    with torch.no_grad():
        sent = fwd(_q(batch, n, 0))
        got = _receiver(sent)
        want = got.clone()
        del sent
        gc.collect()
        for seed in (1, 2):
            fwd(_q(batch, n, seed))
    assert torch.equal(got, want)


@pytest.mark.skipif(not _LINUX_FD, reason="shares by file descriptor (Linux)")
def test_a_gradient_sent_to_another_process_is_not_overwritten_by_later_backwards():
    """Hogwild-style: a ``.grad`` from the pool shared with another process, then dropped."""
    x = _q(B_GRAD, 6, 0).requires_grad_(True)
    _SERIAL.hyper_state_coeffs(x).coeffs.square().sum().backward()
    got = _receiver(x.grad)
    want = got.clone()
    x.grad = None
    for seed in (1, 2):
        y = _q(B_GRAD, 6, seed).requires_grad_(True)
        _SERIAL.hyper_state_coeffs(y).coeffs.square().sum().backward()
        del y
    assert torch.equal(got, want)


def test_is_free_sees_holders_and_shared_memory():
    buf = torch.empty(1 << 10)
    assert reuse.is_free(buf)
    view = buf[2:]
    assert not reuse.is_free(buf)
    del view
    arr = buf.numpy()
    assert not reuse.is_free(buf)
    del arr
    assert reuse.is_free(buf)
    buf.share_memory_()
    assert not reuse.is_free(buf)


def _race(work, args: list, errors: list[BaseException], timeout: float) -> None:  # noqa: ANN001
    """Run ``work(a)`` for every ``a`` in threads of their own, switching as often as the
    interpreter can; every thread must finish and none may have recorded an error."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=work, args=(a,)) for a in args]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout)
    finally:
        sys.setswitchinterval(old)
    assert not any(t.is_alive() for t in threads)
    assert not errors, repr(errors[0])


def test_result_blocks_tolerate_other_threads_changing_the_pool():
    """``output_blocks`` from several threads at once on one kernel (each thread its own sets):
    no thread sees the pool change under its walk over it (it raised ``RuntimeError:
    dictionary keys changed during iteration``)."""
    kern = types.SimpleNamespace(_out_pool={})
    like = torch.empty(0, dtype=F64)
    errors: list[BaseException] = []
    go = threading.Barrier(8)

    def work(seed: int) -> None:
        try:
            go.wait(10)
            for i in range(3000):
                got = _tree_pool.output_blocks(kern, [(1 + (seed + i) % 4,)], like)
                assert len(got) == 1
        except BaseException as err:  # noqa: BLE001 - reported below
            errors.append(err)

    _race(work, list(range(8)), errors, timeout=60)


def test_trim_keeps_the_newest_and_tolerates_entries_dropped_by_others():
    cache = {k: k for k in range(10)}
    reuse.trim(cache, 4)
    assert list(cache) == [6, 7, 8, 9]
    reuse.trim(cache, 4)  # nothing beyond the bound: nothing dropped
    assert list(cache) == [6, 7, 8, 9]


def test_plan_caches_tolerate_threads_trimming_them():
    """Many threads, each with chunk sizes of its own (more plans than the caches keep), on one
    serial chain and one tree: trimming a cache another thread trims at the same time raised
    ``KeyError``/``RuntimeError``; every result equals the single-threaded one."""
    sizes = [3 + i for i in range(8)]
    qs = {b: _q(b, 6, b) for b in sizes}
    qt = {b: _q(b, _TREE.n_joints, b) for b in sizes}
    with torch.no_grad():
        want = {b: _SERIAL.hyper_transform_coeffs(qs[b]).clone() for b in sizes}
        want_t = {
            b: thpk.forward_kinematics_tensor(_TREE, th.HyperTensor(qt[b])).coeffs.clone()
            for b in sizes
        }
    errors: list[BaseException] = []
    go = threading.Barrier(len(sizes))

    def work(b: int) -> None:
        try:
            go.wait(10)
            with torch.no_grad():
                for _ in range(40):
                    got = _SERIAL.hyper_transform_coeffs(qs[b])
                    assert torch.equal(got, want[b])
                    got = thpk.forward_kinematics_tensor(_TREE, th.HyperTensor(qt[b])).coeffs
                    assert torch.equal(got, want_t[b])
        except BaseException as err:  # noqa: BLE001 - reported below
            errors.append(err)

    _race(work, sizes, errors, timeout=120)


def test_result_blocks_stay_within_the_budget_over_all_threads(monkeypatch):
    """The kept result blocks of a kernel stay within ``_POOL_BYTES`` counting every thread's
    sets, those of threads that have finished too (each thread kept its own budget before)."""
    kern = types.SimpleNamespace(_out_pool={})
    like = torch.empty(0, dtype=F64)
    shape = [(1 << 14,)]  # 128 KB
    monkeypatch.setattr(_tree_pool, "_POOL_BYTES", 3 * (1 << 17))

    def work() -> None:
        for k in range(3):
            _tree_pool.output_blocks(kern, [(1 << 14, k + 1)], like)

    for _ in range(3):
        t = threading.Thread(target=work)
        t.start()
        t.join(10)
    _tree_pool.output_blocks(kern, shape, like)
    kept = sum(b.numel() * b.element_size() for v in kern._out_pool.values() for b in v)
    assert kept <= _tree_pool._POOL_BYTES
    assert any(k[0] == threading.get_ident() for k in kern._out_pool)  # the latest is kept


@pytest.mark.parametrize("route", list(_ROUTES))
def test_concurrent_forward_and_backward_from_threads_match_single_threaded(route):
    """Two threads at once on one chain, same and different batch sizes: every result and
    gradient equals the single-threaded one bit for bit."""
    fwd, n, batch = _ROUTES[route]
    inputs = [_q(b, n, s) for s, b in enumerate((batch, batch, batch // 2 + 3))]

    def call(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = q.clone().requires_grad_(True)
        out = fwd(x)
        w = torch.linspace(-1.0, 1.0, out.numel(), dtype=F64).reshape(out.shape)
        (out * w).square().sum().backward()
        return out.detach().clone(), x.grad.clone()

    want = [call(q) for q in inputs]
    bad: list[object] = []

    def work(order: list[int]) -> None:
        try:
            for _ in range(2):
                for i in order:
                    got = call(inputs[i])
                    if not all(torch.equal(a, b) for a, b in zip(got, want[i])):
                        bad.append(i)
        except BaseException as err:  # noqa: BLE001 - reported below
            bad.append(err)

    threads = [threading.Thread(target=work, args=(o,)) for o in ([0, 1, 2], [2, 1, 0])]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not any(t.is_alive() for t in threads)
    assert not bad, bad


def _frame_grad_reference(q: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """The end frame's gradient by plain autograd through the out-of-place twin."""
    x = q.clone().requires_grad_(True)
    state = _SERIAL.hyper_state(th.HyperTensor.from_coeffs(x), method="poe")
    ref = _frame.frame_series(state.coeffs, state.pose)
    (g,) = torch.autograd.grad((ref * w).sum(), x)
    return g


@pytest.mark.parametrize("hooks", ["checkpoint", "pack hooks"])
def test_end_frame_backward_after_a_later_call_under_saved_tensor_hooks(hooks):
    """``torch.utils.checkpoint(use_reentrant=False)`` and ``saved_tensors_hooks`` that copy
    (offloading) keep the saved result out of the use count: a later call must still not
    change what the pending backward reads."""
    q1, q2 = _q(B_SERIAL, 6, 0), _q(B_SERIAL, 6, 1)
    w = torch.randn(5, B_SERIAL, 4, 4, generator=torch.Generator().manual_seed(3), dtype=F64)
    want = _frame_grad_reference(q1, w)
    x = q1.clone().requires_grad_(True)

    def loss(y: torch.Tensor) -> torch.Tensor:
        return (_SERIAL.hyper_transform_coeffs(y) * w).sum()

    if hooks == "checkpoint":
        total = checkpoint(loss, x, use_reentrant=False)
    else:
        with torch.autograd.graph.saved_tensors_hooks(lambda t: t.clone(), lambda t: t):
            total = loss(x)
    with torch.no_grad():
        held = _SERIAL.hyper_transform_coeffs(q2)  # the block the pending backward kept
    total.backward()
    torch.testing.assert_close(x.grad, want, rtol=1e-11, atol=1e-11)
    del held


@pytest.mark.parametrize("route", list(_ROUTES))
def test_results_held_in_any_form_survive_later_calls(route):
    """A result held as numpy, a view, DLPack, ``.detach()``, in a list, edited in place (and
    an edited one dropped) is unchanged by later calls, and those calls' results are exact."""
    fwd, n, batch = _ROUTES[route]
    q1, q2 = _q(batch, n, 0), _q(batch, n, 1)
    with torch.no_grad():
        want1, want2 = fwd(q1).clone(), fwd(q2).clone()
        r = fwd(q1)
        held = [r.numpy(), r[2], torch.from_dlpack(r), r.detach(), [r[0, ..., 0, :]]]
        del r
        edited = fwd(q1)
        edited.fill_(float("nan"))  # the user's own edit: kept in theirs, not leaked
        dropped = fwd(q1)
        dropped.numpy()[...] = 7.0  # an edit no version counter sees, then dropped
        del dropped
        gc.collect()
        again = [fwd(q2) for _ in range(2)]
    assert torch.equal(torch.from_numpy(held[0]), want1)
    assert torch.equal(held[1], want1[2])
    assert torch.equal(held[2], want1) and torch.equal(held[3], want1)
    assert torch.equal(held[4][0], want1[0, ..., 0, :])
    assert bool(edited.isnan().all())
    for got in again:
        assert torch.equal(got, want2)
