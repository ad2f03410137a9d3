"""Pooled large gradients and one-frame results (``torch_hyper._reuse``): reused only once
nobody holds them, so a held result or ``.grad`` is never overwritten by a later call.

References: the same computation with the pool switched off (fresh buffers every call) and a
clone taken before the later call.
"""

from __future__ import annotations

import pytest
import torch

import torch_hyper as th
import torch_hyper._reuse as reuse
import torch_hyper.chain._backward as backward
import torch_hyper.chain._frame as frame
import torch_hyper.pk as thpk
import torch_hyper.pk._tree_grad as tree_grad
from tests._chains import random_chain
from torch_hyper.robots._generate import branched_tree_urdf

F64 = torch.float64
# the three kinds of pooled buffers, each above reuse.MIN_BYTES here
B_SERIAL, B_TREE = 6000, 1500


def _fresh(tag, shapes, like):
    return [like.new_empty(s) for s in shapes]


@pytest.fixture
def no_pool(monkeypatch):
    def off() -> None:
        for mod in (backward, frame, tree_grad):
            monkeypatch.setattr(mod, "reusable", _fresh)

    return off


def _cases():
    gen = torch.Generator().manual_seed(0)
    serial = random_chain(6, seed=2, prismatic=(3,))
    tree = thpk.build_chain_from_urdf(branched_tree_urdf(0))
    qs = [torch.randn(5, B_SERIAL, 6, generator=gen, dtype=F64) * 0.6 for _ in range(2)]
    qt = [torch.randn(5, B_TREE, tree.n_joints, generator=gen, dtype=F64) * 0.6 for _ in range(2)]

    def state(x):
        s = serial.hyper_state_coeffs(x)
        return s.coeffs.square().sum() + s.pose.sum()

    def end_frame(x):
        return serial.hyper_transform_coeffs(x).square().sum()

    def all_frames(x):
        out = thpk.forward_kinematics(tree, th.HyperTensor.from_coeffs(x))
        return sum((v.coeffs * (i + 1)).square().sum() for i, v in enumerate(out.values()))

    return {"state": (state, qs), "end frame": (end_frame, qs), "all frames": (all_frames, qt)}


@pytest.mark.parametrize("case", ["state", "end frame", "all frames"])
def test_held_gradients_and_results_survive_later_calls(case, no_pool):
    loss, (q1, q2) = _cases()[case]
    # with the pool: keep the first call's .grad, run a second call on other values
    x1, x2 = q1.clone().requires_grad_(True), q2.clone().requires_grad_(True)
    loss(x1).backward()
    g1 = x1.grad
    g1_copy = g1.clone()
    loss(x2).backward()
    assert x1.grad is g1
    assert g1.untyped_storage().data_ptr() != x2.grad.untyped_storage().data_ptr()
    assert torch.equal(g1, g1_copy)  # not overwritten by the second call
    # a leaf whose .grad was dropped: its buffer is reused, and the values still match
    x2.grad = None
    loss(x2).backward()
    got = x2.grad.clone()
    # the same without the pool
    no_pool()
    y1, y2 = q1.clone().requires_grad_(True), q2.clone().requires_grad_(True)
    loss(y1).backward()
    loss(y2).backward()
    torch.testing.assert_close(g1, y1.grad, rtol=0, atol=0)
    torch.testing.assert_close(got, y2.grad, rtol=0, atol=0)


def test_gradients_accumulate_over_two_backwards():
    loss, (q1, _) = _cases()["end frame"]
    x = q1.clone().requires_grad_(True)
    val = loss(x)
    val.backward(retain_graph=True)
    once = x.grad.clone()
    val.backward()  # the second backward reruns what the first read in place: rounding only
    torch.testing.assert_close(x.grad, 2 * once, rtol=1e-11, atol=0)


def test_held_one_frame_result_is_not_overwritten():
    chain = random_chain(5, seed=4, prismatic=())
    gen = torch.Generator().manual_seed(1)
    qa = torch.randn(5, B_SERIAL, 5, generator=gen, dtype=F64)
    qb = torch.randn(5, B_SERIAL, 5, generator=gen, dtype=F64)
    with torch.no_grad():
        a = chain.hyper_transform_coeffs(qa)
        keep = a.clone()
        b = chain.hyper_transform_coeffs(qb)
    assert torch.equal(a, keep)
    assert a.untyped_storage().data_ptr() != b.untyped_storage().data_ptr()
    del a, b
    with torch.no_grad():
        again = chain.hyper_transform_coeffs(qa)  # dropped: the pooled block again
    assert torch.equal(again, keep)


def test_release_empties_the_pool():
    chain = random_chain(5, seed=4, prismatic=())
    q = torch.randn(5, B_SERIAL, 5, dtype=F64)
    with torch.no_grad():
        chain.hyper_transform_coeffs(q)
    assert reuse._POOL
    th.release_buffers()
    assert not reuse._POOL


def test_slots_hand_out_a_free_set_each_and_never_a_held_one() -> None:
    """``slots`` > 1: sets held at once are distinct; with every slot busy the set is fresh and
    not kept; once dropped, the kept ones come back (and only those)."""
    reuse.release()
    like = torch.empty(0, dtype=torch.float64)
    shape = [(1 << 18,)]  # 2 MB: inside the pooled range

    def take() -> torch.Tensor:
        return reuse.reusable("test.slots", shape, like, slots=3)[0].detach()  # held, as a grad

    held = [take() for _ in range(4)]
    assert len({t.data_ptr() for t in held}) == 4
    kept = {t.data_ptr() for t in held[:3]}
    for t in held:
        t.fill_(1.0)
    del held
    again = [take() for _ in range(3)]
    assert {t.data_ptr() for t in again} == kept
    extra = take()  # the three kept are held again: fresh
    assert extra.data_ptr() not in kept
    reuse.release()


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("numel", [10, 3 << 20])
def test_lazy_zeros_are_zeros_and_give_their_memory_back(dtype: torch.dtype, numel: int) -> None:
    """``lazy_zeros``: zeros of the shape and dtype asked for, contiguous and writable, below
    and above ``MIN_BYTES`` (a fresh mapping there); the memory of a dropped one goes back to
    the system (resident memory does not grow over many 24 MB-or-more tensors)."""
    like = torch.empty(0, dtype=dtype)
    shape = (numel // 2, 2)
    z = reuse.lazy_zeros(shape, like)
    assert z.shape == shape and z.dtype == dtype and z.is_contiguous()
    assert bool((z == 0).all())
    z[-1, 1] = 3.0
    assert float(z.sum()) == 3.0
    if numel * like.element_size() < reuse.MIN_BYTES:
        return

    def resident_mb() -> float:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * 4096 / 2**20

    try:
        resident_mb()
    except OSError:  # pragma: no cover - not Linux
        return
    for _ in range(3):  # the first few settle the allocator
        w = reuse.lazy_zeros(shape, like)
        w.fill_(1.0)
        del w
    start = resident_mb()
    for _ in range(20):
        w = reuse.lazy_zeros(shape, like)
        w.fill_(1.0)  # every page touched
        del w
    assert resident_mb() - start < 2 * numel * like.element_size() / 2**20


def test_lazy_zeros_fall_back_to_torch_zeros_without_a_mapping(monkeypatch) -> None:
    """Where the system refuses the mapping (strict overcommit, the map count), ``lazy_zeros``
    still returns zeros, from ``torch.zeros``."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise OSError(12, "Cannot allocate memory")

    monkeypatch.setattr(reuse.mmap, "mmap", refuse)
    z = reuse.lazy_zeros((3 << 20,), torch.empty(0, dtype=F64))
    assert z.shape == (3 << 20,) and z.dtype == F64 and bool((z == 0).all())


# -- plan caches: many small plans stay, large ones are bounded by bytes -----------------------


def _counted_builds(monkeypatch, cls):
    built = []
    init = cls.__init__

    def counting(self, *a, **k):
        built.append(a[2] if len(a) > 2 else None)
        init(self, *a, **k)

    monkeypatch.setattr(cls, "__init__", counting)
    return built


def test_cycling_batch_sizes_builds_each_plan_once(monkeypatch):
    """Five batch sizes of about 100 samples in turn (a loop with odd batch sizes): each plan
    is built once. Four cached plans whatever their size rebuilt one on every call."""
    import torch_hyper.chain._plan as chain_plan
    import torch_hyper.pk._tree_plan as tree_plan

    robot = th.robots.iiwa7(F64)
    serial = _counted_builds(monkeypatch, chain_plan._Plan)
    tree = _counted_builds(monkeypatch, tree_plan._Plan)
    sizes = [97, 99, 101, 103, 105, 107]
    gen = torch.Generator().manual_seed(0)
    qs = [torch.randn(5, b, 7, dtype=F64, generator=gen) for b in sizes]
    for _ in range(3):
        for qc in qs:
            robot.screw_chain.hyper_state_coeffs(qc)
            thpk.forward_kinematics(robot.chain, th.HyperTensor.from_coeffs(qc))
    assert len(serial) == len(sizes) and len(tree) == len(sizes)


def test_large_plans_stay_within_the_byte_budget(monkeypatch):
    """Beyond the newest four, plans are kept only while they fit PLAN_BYTES together (a
    budget of 1 MB here keeps just the newest four; the default keeps all seven)."""
    import torch_hyper.chain._plan as chain_plan

    chain = random_chain(7, seed=3)
    sizes = [150, 160, 170, 180, 190, 200, 210]
    gen = torch.Generator().manual_seed(1)
    qs = [torch.randn(4, b, 7, dtype=F64, generator=gen) for b in sizes]
    for budget, kept in [(1 << 20, sizes[-4:]), (chain_plan.PLAN_BYTES, sizes)]:
        monkeypatch.setattr(chain_plan, "PLAN_BYTES", budget)
        chain._cache.clear()
        for qc in qs:
            chain.hyper_state_coeffs(qc)
        consts = chain._cache[(F64, torch.device("cpu"))][-1]
        plans = list(consts._plans.values())
        assert all(p.nbytes > 100_000 for p in plans)
        assert [k[1] for k in consts._plans] == kept


def test_trim_keeps_the_newest_and_fits_the_budget():
    class E:
        def __init__(self, n):
            self.nbytes = n

    cache = {i: E(n) for i, n in enumerate([50, 10, 10, 10, 40, 30, 20, 10])}
    reuse.trim(cache, 2, budget=75)
    # newest first: 10, 20 (the two kept whatever their size), 30 (60), then 40 would pass 75
    assert list(cache) == [5, 6, 7]
    cache = {i: E(1) for i in range(reuse.PLANS_MAX + 10)}
    reuse.trim(cache, 4, budget=1 << 30)
    assert len(cache) == reuse.PLANS_MAX
    cache = {i: E(1) for i in range(10)}
    reuse.trim(cache, 4)
    assert list(cache) == [6, 7, 8, 9]
