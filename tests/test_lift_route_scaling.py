"""The lift route (pk's own FK on HyperTensors) after its batch-scaling fix.

Its backward once grew faster than the batch: pk's FK writes its frame buffer level by level
and reads the parents' rows back, and the indexing rules ran one op per Taylor coefficient (so
K+1 whole-buffer gradients per read and per write), the frames were handed out as one select
each (one zero-filled gradient of the whole stack per frame), and a large batch ran as one
buffer too large for the caches. The rules now index and write the whole coefficient stack in
one op, the frames come from one unbind, and large batches run in chunks
(``_bridge._LIFT_CHUNK_BYTES``). Checked here against independent references:

* values and gradients of the lift route against the tree kernel (Theorem 2, another
  algorithm) and against nested ``torch.func.jvp`` through pk's plain FK (reverse mode over
  it for the gradients), on the iiwa 7 and a branched tree, B in {1, 7, 300}, orders 1..4;
* chunked against unchunked runs (ragged last chunk, a 2-d batch, differentiated geometry);
* the indexing rules ``x[idx]`` and ``x[idx] = v`` against nested jvp through torch's own
  indexing of plain series, values and gradients of both operands, for every kind of index.

Timings are not asserted here: ``benchmarks/bench_lift.py`` measures them.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import pytest
import pytorch_kinematics as pk
import torch
from torch import Tensor

import torch_hyper.pk as thpk
from tests._refs import nested_jvp_derivatives
from tests.pk_models import Trajectory
from torch_hyper import HyperTensor
from torch_hyper.pk import _bridge
from torch_hyper.robots import iiwa7
from torch_hyper.robots._generate import branched_tree_urdf

f64 = torch.float64
#: lift route vs the tree kernel: the same maths to rounding
RTOL_TREE = 1e-12
#: vs nested jvp through pk's plain FK (other rounding, derivatives up to the 4th)
RTOL_JVP = 1e-10


def _chain(name: str) -> pk.Chain:
    if name == "iiwa7":
        return iiwa7().chain
    return thpk.build_chain_from_urdf(branched_tree_urdf(0))


def _close(got: Tensor, ref: Tensor, rtol: float, what: str) -> None:
    got, ref = got.detach(), ref.detach()
    assert got.shape == ref.shape, f"{what}: shape {tuple(got.shape)} vs {tuple(ref.shape)}"
    scale = max(1.0, float(ref.abs().max()))
    err = float((got - ref).abs().max())
    assert err <= rtol * scale, f"{what}: error {err:.3e} vs scale {scale:.3e}"


def _times(b: int) -> Tensor:
    return torch.linspace(-0.9, 0.8, b, dtype=f64)


def _stack(frames: dict[str, HyperTensor]) -> Tensor:
    """(K+1, F, B, 4, 4) coefficients of a dict of frames."""
    return torch.stack([t.coeffs for t in frames.values()], 1)


def _weights(order: int, chain: pk.Chain, b: int, seed: int) -> Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(order + 1, chain._num_frames, b, 4, 4, generator=g, dtype=f64)


def _jvp_coeffs(chain: pk.Chain, traj: Trajectory, t: Tensor, order: int) -> Tensor:
    """(K+1, F, B, 4, 4) normalised Taylor coefficients of pk's plain FK by nested jvp."""
    fk = lambda s: chain.forward_kinematics_tensor(traj(s), analytical_grad=False)  # noqa: E731
    ds = nested_jvp_derivatives(fk, t, order)
    return torch.stack([d / math.factorial(j) for j, d in enumerate(ds)])


CHAINS = ["iiwa7", "branched"]
SIZES = [1, 7, 300]
ORDERS = [1, 2, 3, 4]


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("b", SIZES)
@pytest.mark.parametrize("name", CHAINS)
def test_values_match_tree_kernel_and_nested_jvp(name: str, b: int, order: int) -> None:
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=10 * order + b)
    t = _times(b)
    q = HyperTensor.from_coeffs(traj.coeffs(t, order))
    lift = thpk.forward_kinematics(chain, q, method="lift")
    tree = thpk.forward_kinematics(chain, q)
    assert list(lift) == list(tree) == chain.get_frame_names(exclude_fixed=False)
    _close(_stack(lift), _stack(tree), RTOL_TREE, f"{name} B={b} K={order} lift vs tree")
    # forward_kinematics_tensor's layout is pk's frame order
    ref = _jvp_coeffs(chain, traj, t, order)
    stacked = thpk.forward_kinematics_tensor(chain, q, method="lift").coeffs
    _close(stacked, ref, RTOL_JVP, f"{name} B={b} K={order} lift vs nested jvp")


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("b", SIZES)
@pytest.mark.parametrize("name", CHAINS)
def test_gradients_match_tree_kernel_and_nested_autograd(name: str, b: int, order: int) -> None:
    chain = _chain(name)
    traj = Trajectory.random(chain.n_joints, seed=20 + order + b, degree=3, requires_grad=True)
    t = _times(b)
    w = _weights(order, chain, b, seed=order + b)
    params = (traj.theta, traj.amp)

    # w.r.t. the joint coefficients: the lift route vs the tree kernel (its own adjoint)
    qc = traj.coeffs(t, order).detach().requires_grad_(True)
    grads = {}
    for method in ("lift", "tree"):
        frames = thpk.forward_kinematics_tensor(chain, HyperTensor.from_coeffs(qc), method=method)
        (grads[method],) = torch.autograd.grad((frames.coeffs * w).sum(), qc)
    _close(grads["lift"], grads["tree"], RTOL_TREE, f"{name} B={b} K={order} grad vs tree")

    # w.r.t. the trajectory's parameters: reverse mode over nested forward-mode jvp of pk's FK
    q = HyperTensor.from_coeffs(traj.coeffs(t, order))
    lift = thpk.forward_kinematics_tensor(chain, q, method="lift").coeffs
    got = torch.autograd.grad((lift * w).sum(), params)
    ref = torch.autograd.grad((_jvp_coeffs(chain, traj, t, order) * w).sum(), params)
    for g, r, what in zip(got, ref, ("theta", "amp")):
        _close(g, r, RTOL_JVP, f"{name} B={b} K={order} d/d{what} vs nested autograd")


@pytest.mark.parametrize("name", CHAINS)
def test_chunks_give_the_unchunked_values_and_gradients(
    name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A chunk of 7 samples over a (3, 100) batch (43 chunks, the last one of 6): the same
    values (bit for bit: samples are independent in pk's FK) and gradients as one run; the
    batch layout survives the chunking, and so does pk's differentiation of the geometry."""
    chain = _chain(name)
    order = 3
    g = torch.Generator().manual_seed(5)
    qc = torch.randn(order + 1, 3, 100, chain.n_joints, generator=g, dtype=f64)
    w = torch.randn(order + 1, chain._num_frames, 3, 100, 4, 4, generator=g, dtype=f64)
    offsets = chain._static_offsets
    per_sample = (order + 1) * chain._num_frames * 16 * 8

    def run(chunk_bytes: int) -> tuple[Tensor, Tensor, Tensor]:
        monkeypatch.setattr(_bridge, "_LIFT_CHUNK_BYTES", chunk_bytes)
        chain._static_offsets = offsets.detach().clone().requires_grad_(True)
        x = qc.clone().requires_grad_(True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the tree kernel's notice: differentiated geometry
            out = thpk.forward_kinematics_tensor(chain, HyperTensor.from_coeffs(x)).coeffs
        gx, go = torch.autograd.grad((out * w).sum(), (x, chain._static_offsets))
        return out.detach(), gx, go

    try:
        one = run(10**12)
        chunked = run(7 * per_sample)
    finally:
        chain._static_offsets = offsets
    assert chunked[0].shape == (order + 1, chain._num_frames, 3, 100, 4, 4)
    assert torch.equal(chunked[0], one[0])
    _close(chunked[1], one[1], 1e-13, f"{name} chunked grad q")
    _close(chunked[2], one[2], 1e-13, f"{name} chunked grad offsets")
    assert float(one[2].abs().max()) > 0  # the geometry is on the graph


def test_chunks_match_the_tree_kernel_on_the_dict_route(monkeypatch: pytest.MonkeyPatch) -> None:
    """forward_kinematics (the dict route, frames from one unbind) in chunks: a subset of the
    frames, named out of order and one twice, against the tree kernel, values and gradient."""
    chain = _chain("branched")
    monkeypatch.setattr(_bridge, "_LIFT_CHUNK_BYTES", 11 * 4 * chain._num_frames * 16 * 8)
    names = chain.get_frame_names(exclude_fixed=False)
    frames = [names[5], names[1], names[-1], names[5]]
    g = torch.Generator().manual_seed(9)
    qc = torch.randn(4, 50, chain.n_joints, generator=g, dtype=f64, requires_grad=True)
    w = torch.randn(4, 3, 50, 4, 4, generator=g, dtype=f64)
    res = {}
    for method in ("lift", "tree"):
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), frames, method=method)
        assert list(out) == [names[5], names[1], names[-1]]
        c = _stack(out)
        (gq,) = torch.autograd.grad((c * w).sum(), qc)
        res[method] = (c, gq)
    _close(res["lift"][0], res["tree"][0], RTOL_TREE, "chunked dict values")
    _close(res["lift"][1], res["tree"][1], RTOL_TREE, "chunked dict gradient")


# ----------------------------------------------------------------- the indexing rules
def _series(c: Tensor, t: Tensor) -> Tensor:
    """The plain function t -> sum_j c_j t^j, whose j-th normalised coefficient at 0 is c_j."""
    return sum((c[j] * t**j for j in range(c.shape[0])), torch.zeros_like(c[0]))


def _reference(f: Callable[..., Tensor], cs: list[Tensor], order: int) -> Tensor:
    """Coefficients (K+1, ...) of ``f`` applied to the plain series of ``cs``, by nested jvp."""
    ds = nested_jvp_derivatives(
        lambda t: f(*[_series(c, t) for c in cs]), torch.zeros((), dtype=f64), order
    )
    return torch.stack([d / math.factorial(j) for j, d in enumerate(ds)])


I = torch.tensor([2, 0])  # noqa: E741
J = torch.tensor([1, 3])
MASK = torch.tensor([True, False, True])

#: (index, value shape or None for a Python number) for a (3, 4, 5) buffer; covers the run of
#: advanced indices (one op on the stack), separated ones (per coefficient), basic indices,
#: and values that broadcast or carry leading singleton dims
SETITEM_CASES: list[tuple[Any, tuple[int, ...] | None]] = [
    (I, (2, 4, 5)),  # pk: T_world_link[level] = ...
    ((slice(None), J), (3, 2, 5)),
    ((I, slice(None), 0), (1, 4)),  # broadcast over the index dim
    ((I, 0, torch.tensor([4, 1])), (2,)),  # ints inside the run
    ((Ellipsis, J), (3, 4, 2)),
    (MASK, (5,)),  # broadcast over the mask's count
    ((MASK, slice(1, 3)), (2, 2, 5)),
    ([1, 2], (1, 2, 4, 5)),  # a leading singleton dim torch drops
    ((torch.tensor([[0, 1], [2, 0]]), 1), (2, 2, 5)),
    ((None, I, 2), (1, 2, 5)),
    ((I, slice(None), J), (2, 4)),  # separated: per coefficient
    ((Ellipsis, slice(None, 3), slice(None, 3)), (3, 3, 3)),  # pk: mat44[..., :3, :3] = rot
    ((Ellipsis, 3, 3), None),  # pk: mat44[..., 3, 3] = 1.0
    ((I, 1), None),
    ((slice(None), 2), (1, 5)),
    (1, (1, 1, 5)),
]


@pytest.mark.parametrize("order", [1, 4])
@pytest.mark.parametrize(("idx", "vshape"), SETITEM_CASES, ids=[str(i) for i in range(16)])
def test_setitem_matches_nested_jvp_values_and_gradients(
    idx: Any, vshape: tuple[int, ...] | None, order: int
) -> None:
    g = torch.Generator().manual_seed(order)
    cx = torch.randn(order + 1, 3, 4, 5, generator=g, dtype=f64, requires_grad=True)
    shape = vshape if vshape is not None else ()
    cv = torch.randn((order + 1,) + shape, generator=g, dtype=f64, requires_grad=True)
    w = torch.randn(order + 1, 3, 4, 5, generator=g, dtype=f64)

    # the buffer as the result of an op (not a leaf), as pk's buffers under lift are
    x = HyperTensor.from_coeffs(cx * 1.0)
    if vshape is None:
        x[idx] = 0.75
    else:
        x[idx] = HyperTensor.from_coeffs(cv)
    got = x.coeffs
    ref = _reference(
        lambda a, v: _plain_setitem(a, idx, 0.75 if vshape is None else v), [cx, cv], order
    )
    _close(got, ref, 1e-13, f"x[{idx}] = v values")
    grads = torch.autograd.grad((got * w).sum(), (cx, cv), allow_unused=True)
    ref_grads = torch.autograd.grad((ref * w).sum(), (cx, cv), allow_unused=True)
    for gg, rg, what in zip(grads, ref_grads, ("buffer", "value")):
        if rg is None:
            assert gg is None or not bool(gg.any()), what
            continue
        assert gg is not None, f"no gradient for the {what}"
        _close(gg, rg, 1e-13, f"x[{idx}] = v gradient of the {what}")


def _plain_setitem(a: Tensor, idx: Any, v: Any) -> Tensor:
    a = a.clone()
    a[idx] = v
    return a


@pytest.mark.parametrize("order", [1, 4])
@pytest.mark.parametrize(("idx", "vshape"), SETITEM_CASES, ids=[str(i) for i in range(16)])
def test_getitem_matches_nested_jvp_values_and_gradients(
    idx: Any, vshape: tuple[int, ...] | None, order: int
) -> None:
    g = torch.Generator().manual_seed(order + 7)
    cx = torch.randn(order + 1, 3, 4, 5, generator=g, dtype=f64, requires_grad=True)
    got = HyperTensor.from_coeffs(cx)[idx].coeffs
    ref = _reference(lambda a: a[idx], [cx], order)
    _close(got, ref, 1e-14, f"x[{idx}] values")
    w = torch.randn(ref.shape, generator=g, dtype=f64)
    (gg,) = torch.autograd.grad((got * w).sum(), cx)
    (rg,) = torch.autograd.grad((ref * w).sum(), cx)
    _close(gg, rg, 1e-14, f"x[{idx}] gradient")


def test_setitem_into_a_leaf_that_requires_grad_raises_before_writing() -> None:
    """The primal's check write runs on the graph for a leaf: torch's error, nothing written
    (off the graph, the check would write the primal and only the stack's write would fail)."""
    c = torch.zeros(3, 4, dtype=f64, requires_grad=True)
    x = HyperTensor.from_coeffs(c)
    v = HyperTensor.from_coeffs(torch.ones(3, 2, dtype=f64))
    with pytest.raises(RuntimeError, match="leaf Variable"):
        x[I] = v
    assert not bool(c.detach().any())


def test_setitem_shape_error_writes_nothing() -> None:
    x = HyperTensor.from_coeffs(torch.zeros(3, 3, 4, 5, dtype=f64) * 1.0)
    v = HyperTensor.from_coeffs(torch.ones(3, 3, 5, dtype=f64))
    with pytest.raises(RuntimeError):
        x[I] = v  # (2, 4, 5) target, (3, 5) value
    assert not bool(x.coeffs.any())


def test_setitem_with_a_plain_value_that_requires_grad() -> None:
    """A plain tensor written into a hyper buffer is a constant series; its gradient is the
    primal's cotangent at the written elements."""
    x = HyperTensor.from_coeffs(torch.zeros(3, 3, 4, dtype=f64) * 1.0)
    p = torch.randn(2, 4, dtype=f64, requires_grad=True)
    x[I] = p
    w = torch.randn(3, 3, 4, dtype=f64)
    (gp,) = torch.autograd.grad((x.coeffs * w).sum(), p)
    torch.testing.assert_close(gp, w[0][I], rtol=0, atol=0)
    assert torch.equal(x.coeffs[0][I], p.detach()) and not bool(x.coeffs[1:][:, I].any())
