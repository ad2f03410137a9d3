"""Selections decided on the primal (max/min, amax/amin, argmax/argmin, sort, argsort, topk,
median, kthvalue, cummax/cummin, msort): the series against nested ``torch.func.jvp`` through
torch's own op, integer outputs against torch's on the primal, gradients against autograd.

Inputs have ties (primals drawn from {-0, 0, 1, 2}) and, in the "nan" kind, NaN entries. The
references are independent of the rules: the derivatives of torch's op along the polynomial
curves ``x(t) = sum_j c_j t^j`` (:func:`torch_hyper.baselines.nested_jvp_derivatives`), up to
order 4 (orders 1..3 compare against its first derivatives: derivative j at t = 0 depends on
c_0..c_j only), computed in float64 for both dtypes (the float32 stacks are float64 ones whose
values are float32 numbers, so the same reference serves both). One exception, where nested
jvp gives NaN (the 0/0 of an empty tie mask in torch's ``evenly_read_jvp``): a reduction by
amax/amin/max()/min()/median() of an input with NaN, whose series is the mean of the NaN
entries' series (the project's NaN convention: the NaN entry is the one chosen). The reference
there is nested jvp with the NaN primals replaced by the largest (max) or smallest (min) finite
value, which makes them the tied extremes, or torch's backward of ``median()``
(``evenly_distribute_backward``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

import pytest
import torch
from torch import Tensor

import torch_hyper as th
from torch_hyper.baselines import nested_jvp_derivatives

f64, f32 = torch.float64, torch.float32
KMAX = 4
SHAPES = {"0d": (), "1d": (6,), "3d": (3, 4, 5)}
OPS = [
    "max",
    "min",
    "amax",
    "amin",
    "argmax",
    "argmin",
    "median",
    "kthvalue",
    "sort",
    "argsort",
    "topk",
    "cummax",
    "cummin",
    "msort",
]
EVENLY = {"amax", "amin", "max", "min", "median"}  # without a dim: the mean at ties


def _stack(shape: tuple[int, ...], dtype: torch.dtype, kind: str, seed: int) -> Tensor:
    """(KMAX+1, *shape) coefficients; primal in {-0, 0, 1, 2} (ties), NaN where kind='nan'."""
    g = torch.Generator().manual_seed(seed)
    x0 = torch.randint(0, 3, shape, generator=g).to(f64)
    # zeros of both signs: a tie under ==, which torch breaks by position
    x0 = torch.where((x0 == 0) & (torch.rand(shape, generator=g) < 0.5), -0.0, x0)
    if kind == "nan":
        nan = torch.rand(shape, generator=g) < 0.25
        x0 = torch.where(nan, math.nan, x0)
        if x0.numel() > 1 and not nan.any():
            x0.view(-1)[1] = math.nan
    # float32 values: the float32 stack is the float64 one rounded exactly (one reference)
    hi = torch.randn((KMAX,) + shape, generator=g, dtype=f32).to(f64)
    return torch.cat([x0.unsqueeze(0), hi]).to(dtype)


def _variants(name: str, shape: tuple[int, ...]) -> list[tuple[tuple, dict]]:
    """(args, kwargs) after the input: every dim (negative too), keepdim both ways, options."""
    nd = max(len(shape), 1)
    ints = list(range(-nd, nd))

    def size(d: int) -> int:
        return shape[d] if shape else 1

    kd = (False, True)
    if name in ("max", "min", "median"):
        return [((), {})] + [((d,), {"keepdim": k}) for d in ints for k in kd] + [((), {"dim": -1})]
    if name in ("amax", "amin"):
        out = [((), {}), ((), {"dim": ()})] + [((d, k), {}) for d in ints for k in kd]
        if len(shape) == 3:
            out += [(((0, 2),), {"keepdim": k}) for k in kd] + [(((-1, -3),), {}), (([1],), {})]
        return out
    if name in ("argmax", "argmin"):
        return [((), {}), ((), {"keepdim": True})] + [((d, k), {}) for d in ints for k in kd]
    if name == "kthvalue":
        out = [((1 + size(-1) // 2,), {})]
        return out + [((1 + size(d) // 2, d, k), {}) for d in ints for k in kd]
    if name in ("sort", "argsort"):
        out = [((), {}), ((), {"dim": 0, "stable": True, "descending": True})]
        return out + [((d, s), {}) for d in ints for s in (False, True)]
    if name == "topk":
        out = [((min(2, size(d)), d, lg), {}) for d in ints for lg in (True, False)]
        return out + [((), {"k": 1}), ((min(3, size(0)), 0, True, False), {})]
    if name in ("cummax", "cummin"):
        return [((d,), {}) for d in ints] + [((), {"dim": 0})]
    if name == "msort":
        return [((), {})]
    raise KeyError(name)


def _poly(c: Tensor) -> Callable[[Tensor], Tensor]:
    def x(t: Tensor) -> Tensor:
        acc = c[-1] * t
        for j in range(c.shape[0] - 2, 0, -1):
            acc = (acc + c[j]) * t
        return acc + c[0]

    return x


def _floats(y: Any) -> list[Tensor]:
    ys = list(y) if isinstance(y, tuple) else [y]
    return [v for v in ys if v.is_floating_point()]


def _jvp(fn: Callable[[Tensor], Any], c: Tensor) -> Tensor:
    """(KMAX+1, n) derivatives of the concatenated float outputs of ``fn`` along ``c``."""
    x = _poly(c)
    t0 = torch.zeros((), dtype=c.dtype)
    g = lambda t: torch.cat([v.reshape(-1) for v in _floats(fn(x(t)))])  # noqa: E731
    return torch.stack(nested_jvp_derivatives(g, t0, c.shape[0] - 1))


def _nan_reference(name: str, fn: Callable, c: Tensor) -> Tensor:
    """Derivatives of an evenly-read reduction of an input with NaN (see the module doc)."""
    x0 = c[0]
    if name == "median":  # median(): torch's backward weights (the NaN entries, evenly)
        x = x0.detach().clone().requires_grad_(True)
        (w,) = torch.autograd.grad(torch.median(x), x)
        d = torch.stack([c[j] * math.factorial(j) for j in range(c.shape[0])])
        return (d * w).reshape(c.shape[0], -1).sum(1, keepdim=True)
    big = torch.finfo(c.dtype).max * (1.0 if name in ("max", "amax") else -1.0)
    sub = c.clone()
    sub[0] = torch.where(torch.isnan(x0), big, x0)
    return _jvp(fn, sub)


def _ours(y: Any, order: int) -> Tensor:
    parts = []
    for v in _floats(y):
        assert isinstance(v, th.HyperTensor) and v.order == order
        parts.append(v.derivatives().reshape(order + 1, -1))
    return torch.cat(parts, 1)


def _check_structure(got: Any, want: Any) -> None:
    """Same return type; float outputs are series, integer outputs plain and equal to torch's."""
    if isinstance(want, tuple):  # torch.return_types.max & co.
        assert type(got) is type(want), (type(got), type(want))
    gs = list(got) if isinstance(want, tuple) else [got]
    ws = list(want) if isinstance(want, tuple) else [want]
    assert len(gs) == len(ws)
    for g, w in zip(gs, ws):
        if w.is_floating_point():
            assert isinstance(g, th.HyperTensor)
            torch.testing.assert_close(g.primal, w, equal_nan=True, rtol=0, atol=0)
        else:
            assert type(g) is Tensor and g.dtype == w.dtype and torch.equal(g, w), (g, w)
    if isinstance(want, tuple):
        assert got.indices is gs[1] and got.values is gs[0]  # the named fields


def _is_evenly(name: str, args: tuple, kwargs: dict) -> bool:
    return name in ("amax", "amin") or (name in EVENLY and not args and "dim" not in kwargs)


_REFS: dict[tuple, Tensor | None] = {}


@pytest.mark.parametrize("dtype", [f64, f32], ids=["f64", "f32"])
@pytest.mark.parametrize("kind", ["ties", "nan"])
@pytest.mark.parametrize("shape", list(SHAPES), ids=list(SHAPES))
@pytest.mark.parametrize("name", OPS)
def test_against_nested_jvp(name: str, shape: str, kind: str, dtype: torch.dtype) -> None:
    c = _stack(SHAPES[shape], dtype, kind, seed=OPS.index(name) * 7 + len(SHAPES[shape]))
    tol = {"rtol": 1e-12, "atol": 1e-12} if dtype == f64 else {"rtol": 2e-5, "atol": 2e-5}
    for n, (args, kwargs) in enumerate(_variants(name, SHAPES[shape])):
        real = getattr(torch, name)

        def fn(x: Any, real: Callable = real, args: tuple = args, kwargs: dict = kwargs) -> Any:
            return real(x, *args, **kwargs)

        want = fn(c[0])
        key = (name, shape, kind, n)
        if key not in _REFS:  # in float64, for both dtypes (the f32 stack is exact in f64)
            c64 = c.to(f64)
            _REFS[key] = None
            if _floats(want):
                evenly = _is_evenly(name, args, kwargs)
                nan = kind == "nan" and evenly and bool(torch.isnan(c64[0]).any())
                _REFS[key] = _nan_reference(name, fn, c64) if nan else _jvp(fn, c64)
        ref = _REFS[key]
        for order in range(1, KMAX + 1):
            h = th.HyperTensor(c[: order + 1].clone())
            # the method spelling on every other variant
            got = getattr(h, name)(*args, **kwargs) if n % 2 else fn(h)
            _check_structure(got, want)
            if ref is not None:
                what = f"{name}{args}{kwargs} order {order}"
                ours = _ours(got, order)
                want_d = ref[1 : order + 1].to(dtype)
                torch.testing.assert_close(ours[1:], want_d, **tol, msg=what)


# --------------------------------------------------------------- ties: what nested jvp shows
def test_tie_conventions_as_nested_jvp_shows() -> None:
    """amax and max() average the tied series; max(dim), sort and topk take the indexed one."""
    c = torch.tensor(
        [[1.0, 3.0, 3.0, 0.0, 3.0], [1.0, 2.0, 4.0, 8.0, 16.0], [0.0, 1.0, 0.0, 1.0, 3.0]],
        dtype=f64,
    )
    h = th.HyperTensor(c)
    mean = c[1:, [1, 2, 4]].mean(1)
    for y in (torch.amax(h), h.max(), torch.median(h)):
        torch.testing.assert_close(y.coeffs[1:], mean)
        torch.testing.assert_close(
            y.coeffs[1:], _jvp(torch.amax, c)[1:, 0] / torch.tensor([1.0, 2.0], dtype=f64)
        )
    r = h.max(0)
    torch.testing.assert_close(r.values.coeffs, c[:, int(r.indices)])
    assert torch.equal(torch.sort(h).values.coeffs, c[:, torch.sort(c[0]).indices])


# ------------------------------------------------------------------------- reverse mode
def _gathered(name: str, c: Tensor, args: tuple, kwargs: dict) -> Tensor:
    """The result's coefficients as torch ops on the stack at the primal's indices (or tie
    masks), slice by slice: the reference for autograd."""
    x0 = c[0].detach()
    r = getattr(torch, name)(x0, *args, **kwargs)
    nd = x0.ndim
    if _is_evenly(name, args, kwargs):
        dims = args[0] if args else kwargs.get("dim", ())
        dims = [dims] if isinstance(dims, int) else list(dims) or list(range(nd))
        v = r.reshape([1 if i in [d % nd for d in dims] else s for i, s in enumerate(x0.shape)])
        mask = ((x0 == v) | (x0.isnan() & v.isnan())).to(c.dtype)
        return torch.stack(
            [(c[j] * mask).sum(dims) / mask.sum(dims) for j in range(c.shape[0])]
        ).reshape((c.shape[0],) + r.shape)
    if name == "msort":
        idx, d = torch.sort(x0, 0).indices, 0
    else:
        pos = {"kthvalue": 1, "topk": 1}.get(name, 0)
        idx, d = r.indices, args[pos] if len(args) > pos else kwargs.get("dim", -1)
    if idx.ndim < nd:
        idx = idx.unsqueeze(d)
    return torch.stack([torch.gather(c[j], d, idx) for j in range(c.shape[0])]).reshape(
        (c.shape[0],) + (r.shape if isinstance(r, Tensor) else r.values.shape)
    )


REVERSE = [
    ("max", (1,), {}),
    ("min", (-1,), {"keepdim": True}),
    ("max", (), {}),
    ("amax", ((0, 2),), {}),
    ("amin", (-2, True), {}),
    ("median", (), {}),
    ("median", (0,), {}),
    ("kthvalue", (2, 1), {}),
    ("sort", (-1, True), {}),
    ("topk", (2, 0), {}),
    ("cummax", (2,), {}),
    ("cummin", (-3,), {}),
    ("msort", (), {}),
]


@pytest.mark.parametrize("kind", ["ties", "nan"])
@pytest.mark.parametrize("name,args,kwargs", REVERSE, ids=[f"{n}{a}" for n, a, _ in REVERSE])
def test_reverse_mode_matches_autograd_of_the_gathered_stack(
    name: str, args: tuple, kwargs: dict, kind: str
) -> None:
    c = _stack((3, 4, 5), f64, kind, seed=11).requires_grad_(True)
    out = getattr(torch, name)(th.HyperTensor(c), *args, **kwargs)
    out = out if isinstance(out, th.HyperTensor) else out.values
    ref = _gathered(name, c, args, kwargs)
    w = torch.randn(ref.shape, generator=torch.Generator().manual_seed(3), dtype=f64)
    # coefficients 1..K only: a NaN primal would make every gradient NaN
    (g,) = torch.autograd.grad((out.coeffs[1:] * w[1:]).sum(), c)
    (g_ref,) = torch.autograd.grad((ref[1:] * w[1:]).sum(), c)
    torch.testing.assert_close(out.coeffs.detach(), ref.detach(), equal_nan=True)
    torch.testing.assert_close(g, g_ref, rtol=1e-13, atol=1e-13)
    assert g.abs().sum() > 0


# ------------------------------------------------------------------ other spellings, errors
def test_binary_max_min_are_maximum_minimum() -> None:
    a = th.HyperTensor(_stack((4,), f64, "ties", 1))
    b = th.HyperTensor(_stack((4,), f64, "ties", 2))
    p = b.primal.clone()
    for got, want in [
        (torch.max(a, b), torch.maximum(a, b)),
        (a.min(b), torch.minimum(a, b)),
        (torch.max(p, a), torch.maximum(p, a)),
        (torch.min(a, other=p), torch.minimum(a, p)),
    ]:
        torch.testing.assert_close(got.coeffs, want.coeffs, rtol=0, atol=0)


def test_empty_inputs_follow_torch() -> None:
    e = torch.zeros(5, 0, 3, dtype=f64)
    h = th.HyperTensor(e)
    for f in [
        lambda x: torch.max(x),
        lambda x: torch.max(x, 0),
        lambda x: torch.amax(x),
        lambda x: torch.argmax(x),
        lambda x: torch.kthvalue(x, 1, 0),
    ]:
        with pytest.raises((RuntimeError, IndexError)) as want:
            f(e[0])
        with pytest.raises(type(want.value), match=re.escape(str(want.value))):
            f(h)
    for f in [lambda x: torch.max(x, 1), lambda x: torch.sort(x, 0), lambda x: torch.amax(x, 1)]:
        _check_structure(f(h), f(e[0]))
    m = torch.median(th.HyperTensor(torch.zeros(3, 0, dtype=f64)))  # torch: NaN, jvp: 0
    assert torch.isnan(m.primal) and torch.equal(m.coeffs[1:], torch.zeros(2, dtype=f64))


def test_out_is_refused_and_bad_arguments_are_torchs_errors() -> None:
    h = th.HyperTensor(_stack((3, 4), f64, "ties", 5))
    with pytest.raises(NotImplementedError, match="out="):
        torch.sort(h, out=(torch.empty(3, 4, dtype=f64), torch.empty(3, 4, dtype=torch.long)))
    with pytest.raises(IndexError):
        torch.max(h, 2)
    with pytest.raises(TypeError):
        h.max(keepdim=True)
    with pytest.raises(RuntimeError):
        torch.topk(h, 9)
