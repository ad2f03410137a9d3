"""Machinery of the op sweep (tests/test_rules_sweep.py): samples, hyper inputs, references.

For one torch function ``key`` of the rule table and one sample input (torch's own OpInfo
samples, ``torch.testing._internal.common_methods_invocations.op_db`` as torch 2.13 ships it,
or a sample of ours where an op has none), :func:`check` builds hyper inputs (every floating
tensor of the sample becomes a series whose primal is the sample's value), runs ``key`` on them
and compares:

* the primal with torch's result on the plain primals (values, shape, dtype, NaN/inf),
* the derivatives with nested ``torch.func.jvp`` (``torch_hyper.baselines``) through the same
  call on the polynomial curves ``x(t) = x0 + t x1 + ... + t^K xK`` whose Taylor coefficients
  are the hyper inputs, or with a 50-digit mpmath reference where torch's nested jvp is wrong
  (``linalg.solve`` at order >= 2), or with nested jvp through the op's elementary formula
  (``FORMULA``: det, prod, layer_norm, huber_loss, where torch's is wrong or missing).

The end of this file holds what the OpInfo database lacks: ``EXTRA`` (our samples for entries
without an OpInfo), ``NAME_MAP`` (entries whose OpInfo spells them differently), ``RAISING``
(entries that exist to raise a clearer error) and ``EMPTY`` (factories with undefined values).

It returns ``"match"``, ``"raises"`` (NotImplementedError), ``"torch-rejects"`` (torch raises on
the plain sample and so does the rule) or raises AssertionError describing the mismatch.
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mpmath
import torch
from torch import Tensor
from torch.utils._pytree import tree_flatten, tree_unflatten

from torch_hyper import HyperTensor
from torch_hyper.baselines import nested_jvp_derivatives


@dataclass
class Sample:
    """A call ``fn(input, *args, **kwargs)`` (fields as torch's SampleInput)."""

    input: Any
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    broadcasts_input: bool = False


@dataclass(frozen=True)
class Config:
    """How the floating tensors of a sample become hyper inputs."""

    dtype: torch.dtype
    order: int
    mode: str  # "variable": all series; "mixed": first a series, rest plain; "constant": see below


# variable: every floating tensor a random series; mixed: the first a series, the others plain
# tensors; constant: the first a hyper constant (higher coefficients 0), the others series.
CONFIGS = (
    Config(torch.float64, 4, "variable"),
    Config(torch.float64, 1, "mixed"),
    Config(torch.float32, 4, "constant"),
    Config(torch.float32, 1, "variable"),
)


def _is_float(x: Any) -> bool:
    return isinstance(x, Tensor) and x.is_floating_point()


def _seed(*parts: Any) -> int:
    return zlib.crc32(repr(parts).encode())


def _coeffs(leaves: list, cfg: Config, seed: int) -> dict[int, Tensor | None]:
    """Coefficient stacks for the hyper leaves (None: the leaf stays plain)."""
    gen = torch.Generator().manual_seed(seed)
    fl = [i for i, x in enumerate(leaves) if _is_float(x)]
    out: dict[int, Tensor | None] = {}
    for n, i in enumerate(fl):
        x = leaves[i]
        if cfg.mode == "mixed" and n > 0:
            out[i] = None
            continue
        c = torch.zeros((cfg.order + 1,) + tuple(x.shape), dtype=x.dtype)
        c[0] = x.detach()
        if not (cfg.mode == "constant" and n == 0):
            c[1:] = torch.randn(c[1:].shape, generator=gen, dtype=torch.float64).to(x.dtype)
        out[i] = c
    return out


def _hyper_args(leaves: list, spec: Any, coeffs: dict) -> tuple[Any, Any, Any]:
    cur = list(leaves)
    for i, c in coeffs.items():
        cur[i] = HyperTensor.from_coeffs(c.clone()) if c is not None else leaves[i].clone()
    return tree_unflatten(cur, spec)


def _plain_args(leaves: list, spec: Any) -> tuple[Any, Any, Any]:
    cur = [x.clone() if isinstance(x, Tensor) else x for x in leaves]
    return tree_unflatten(cur, spec)


def _float_outputs(y: Any) -> list:
    return [x for x in tree_flatten(y)[0] if _is_float(x)]


def _jvp_reference(fn: Callable, leaves: list, spec: Any, coeffs: dict, order: int) -> Tensor:
    """(K+1, n) derivatives of the concatenated float outputs by nested torch.func.jvp."""

    def g(t: Tensor) -> Tensor:
        cur = list(leaves)
        for i, c in coeffs.items():
            if c is None:
                continue
            acc = c[order] * t  # Horner: x0 + t (x1 + t (x2 + ...)), no powers of t
            for j in range(order - 1, 0, -1):
                acc = (acc + c[j]) * t
            cur[i] = acc + c[0]
        inp, args, kwargs = tree_unflatten(cur, spec)
        outs = _float_outputs(fn(inp, *args, **kwargs))
        return torch.cat([o.reshape(-1) for o in outs])

    dtype = next(c.dtype for c in coeffs.values() if c is not None)
    return torch.stack(nested_jvp_derivatives(g, torch.zeros((), dtype=dtype), order), 0)


def _mp_solve_reference(leaves: list, spec: Any, coeffs: dict, order: int) -> Tensor:
    """Derivatives of ``linalg.solve(A(t), B(t))`` at 50 digits (Cauchy integral on a circle).

    Taylor coefficient j of X(t) is ``(1/N) sum_k X(t_k) t_k^-j`` for ``t_k = h w^k`` (w an
    N-th root of unity): exact up to aliasing ``c_(j+N) h^N``, negligible for h = 1e-3, N = 16.
    """
    mpmath.mp.dps = 50
    ia, (ib, *_), _ = tree_unflatten(list(range(len(leaves))), spec)

    def curve(i: int) -> Tensor:
        c = coeffs.get(i)
        if c is None:
            return leaves[i].detach().to(torch.float64).unsqueeze(0)
        return c.to(torch.float64)

    ca, cb = curve(ia), curve(ib)
    pa, pb = leaves[ia], leaves[ib]
    vec = pb.ndim == 1 or (pb.ndim == pa.ndim - 1 and pb.shape == pa.shape[:-1])
    if vec:
        cb = cb.unsqueeze(-1)
    batch = torch.broadcast_shapes(ca.shape[1:-2], cb.shape[1:-2])
    ka, kb = ca.shape[0], cb.shape[0]
    nb = math.prod(batch)
    ca = ca.expand((ka,) + batch + ca.shape[-2:]).reshape(ka, nb, *ca.shape[-2:])
    cb = cb.expand((kb,) + batch + cb.shape[-2:]).reshape(kb, nb, *cb.shape[-2:])
    n_pts, h = 16, mpmath.mpf("1e-3")
    ts = [h * mpmath.exp(2j * mpmath.pi * k / n_pts) for k in range(n_pts)]
    m, r = ca.shape[-1], cb.shape[-1]
    out = torch.zeros((order + 1, ca.shape[1], m, r), dtype=torch.float64)
    if m == 0 or r == 0:
        return out.reshape(order + 1, -1)
    for bi in range(ca.shape[1]):
        sols = []
        for t in ts:
            at = mpmath.matrix(m, m)
            bt = mpmath.matrix(m, r)
            for u in range(m):
                for v in range(m):
                    at[u, v] = sum(mpmath.mpf(float(ca[j, bi, u, v])) * t**j for j in range(ka))
                for v in range(r):
                    bt[u, v] = sum(mpmath.mpf(float(cb[j, bi, u, v])) * t**j for j in range(kb))
            sol = mpmath.matrix(m, r)
            for v in range(r):
                col = mpmath.lu_solve(at, bt.column(v))
                for u in range(m):
                    sol[u, v] = col[u]
            sols.append(sol)
        for j in range(order + 1):
            fact = mpmath.factorial(j)
            for u in range(m):
                for v in range(r):
                    s = sum(sols[k][u, v] * ts[k] ** (-j) for k in range(n_pts)) / n_pts
                    out[j, bi, u, v] = float(mpmath.re(s * fact))
    return out.reshape(order + 1, -1)


def _our_derivatives(got: Any, order: int) -> Tensor:
    parts = []
    for y in _float_outputs(got):
        if isinstance(y, HyperTensor):
            parts.append(y.derivatives().reshape(order + 1, -1))
        else:
            z = torch.zeros((order,) + tuple(y.shape), dtype=y.dtype)
            parts.append(torch.cat([y.unsqueeze(0), z], 0).reshape(order + 1, -1))
    return torch.cat(parts, 1)


def _close(got: Tensor, want: Tensor, cfg: Config, what: str) -> None:
    low = got.dtype in (torch.float16, torch.bfloat16)
    got = got.detach().to(torch.float64)
    want = want.detach().to(torch.float64)
    if got.shape != want.shape:
        raise AssertionError(f"{what}: shape {tuple(got.shape)} != {tuple(want.shape)}")
    bad_want = ~torch.isfinite(want)
    if (bad_want & torch.isfinite(got)).any():
        raise AssertionError(f"{what}: finite where the reference is not:\n{got}\n{want}")
    ok = torch.isfinite(want)
    rtol = 1e-7 if cfg.dtype == torch.float64 else 2e-3
    if low:
        rtol = 2e-2  # half precision: casting the coefficients, or the derivatives, differs
    for j in range(want.shape[0]):
        w, g = want[j][ok[j]], got[j][ok[j]]
        if w.numel() == 0:
            continue
        scale = max(1.0, w.abs().max().item())
        err = (g - w).abs()
        if not (err <= rtol * (w.abs() + scale)).all():
            raise AssertionError(
                f"{what}: derivative {j} differs (max err {err.max().item():.3g}, "
                f"scale {scale:.3g}):\n got {g}\nwant {w}"
            )


def _same_value(g: Any, w: Any, what: str, values: bool = True) -> None:
    if isinstance(w, Tensor):
        if not isinstance(g, Tensor):
            raise AssertionError(f"{what}: torch gives a tensor, the rule {type(g).__name__}")
        gp = g.primal if isinstance(g, HyperTensor) else g
        if not values:  # torch.empty_like & co.: only the metadata is defined
            if gp.shape != w.shape or gp.dtype != w.dtype:
                raise AssertionError(f"{what}: {gp.shape}/{gp.dtype} != {w.shape}/{w.dtype}")
        elif w.is_floating_point() or w.is_complex():
            torch.testing.assert_close(gp, w, equal_nan=True, msg=lambda m: f"{what}: {m}")
        else:
            if isinstance(g, HyperTensor) or gp.dtype != w.dtype or not torch.equal(gp, w):
                raise AssertionError(f"{what}: {gp!r} != {w!r}")
    elif g != w and g is not w:
        raise AssertionError(f"{what}: {g!r} != {w!r}")


def check(
    fn: Callable,
    sample: Sample,
    cfg: Config,
    seed_key: Any,
    reference: str = "jvp",
    ref_fn: Callable | None = None,
    values: bool = True,
) -> str:
    """Run one sample in one configuration (see the module docstring for what is compared)."""
    leaves, spec = tree_flatten((sample.input, sample.args, sample.kwargs))
    leaves = [x.to(cfg.dtype) if _is_float(x) else x for x in leaves]
    if not any(_is_float(x) for x in leaves):
        return "skip"
    coeffs = _coeffs(leaves, cfg, _seed(seed_key, cfg))
    try:
        inp, args, kwargs = _plain_args(leaves, spec)
        want = fn(inp, *args, **kwargs)
    except Exception:  # torch rejects the sample: the rule must reject it too
        try:
            inp, args, kwargs = _hyper_args(leaves, spec, coeffs)
            fn(inp, *args, **kwargs)
        except Exception:
            return "torch-rejects"
        raise AssertionError("torch rejects this sample but the rule returns a value") from None
    inp, args, kwargs = _hyper_args(leaves, spec, coeffs)
    try:
        got = fn(inp, *args, **kwargs)
    except NotImplementedError:
        return "raises"
    g_leaves, w_leaves = tree_flatten(got)[0], tree_flatten(want)[0]
    if len(g_leaves) != len(w_leaves):
        raise AssertionError(f"output structure differs: {got!r} vs {want!r}")
    for n, (g, w) in enumerate(zip(g_leaves, w_leaves)):
        _same_value(g, w, f"output {n} primal", values)
    if not values or not _float_outputs(want):
        return "match"
    ours = _our_derivatives(got, cfg.order)
    if reference == "mp-solve" and cfg.order >= 2:
        ref = _mp_solve_reference(leaves, spec, coeffs, cfg.order)
    else:
        ref = _jvp_reference(ref_fn or fn, leaves, spec, coeffs, cfg.order)
    _close(ours, ref, cfg, "derivatives")
    return "match"


# ------------------------------------------- references where torch's nested jvp is wrong
# torch 2.13's forward-over-forward AD is wrong from order 2 for det (``det(2 + t + t^2/2)``
# gives 1.5 for the second derivative, not 1), layer_norm and prod at zeros, and has no rule
# for huber_loss there: their references are nested jvp through the elementary formula.


def _leibniz_det(a: Tensor) -> Tensor:
    n = a.shape[-1]
    if n == 0:
        return torch.ones(a.shape[:-2], dtype=a.dtype)
    total: Any = 0.0
    for perm in itertools.permutations(range(n)):
        inversions = sum(perm[i] > perm[j] for i in range(n) for j in range(i + 1, n))
        term = a[..., 0, perm[0]]
        for i in range(1, n):
            term = term * a[..., i, perm[i]]
        total = total + (-1) ** inversions * term
    return total


def _product(x: Tensor, dim: Any = None, keepdim: bool = False, *, dtype: Any = None) -> Tensor:
    x = x if dtype is None else x.to(dtype)
    if dim is None:
        x, dim = x.reshape(-1), 0
    if x.ndim == 0:
        return x
    if x.shape[dim] == 0:
        return torch.ones_like(x.sum(dim, keepdim=keepdim))
    out = x.select(dim, 0)
    for i in range(1, x.shape[dim]):
        out = out * x.select(dim, i)
    return out.unsqueeze(dim) if keepdim else out


def _layer_norm(x: Tensor, shape: Any, weight: Any = None, bias: Any = None, eps: float = 1e-5):
    dims = tuple(range(-len(shape), 0))
    mean = x.mean(dims, keepdim=True)
    var = ((x - mean) ** 2).mean(dims, keepdim=True)
    y = (x - mean) / torch.sqrt(var + eps)
    y = y if weight is None else y * weight
    return y if bias is None else y + bias


def _huber(x: Tensor, y: Tensor, reduction: str = "mean", delta: float = 1.0, weight: Any = None):
    d = x - y
    loss = torch.where(d.abs() < delta, 0.5 * d * d, delta * (d.abs() - 0.5 * delta))
    loss = loss if weight is None else loss * weight
    return {"none": loss, "sum": loss.sum(), "mean": loss.mean()}[reduction]


FORMULA: dict[str, Callable] = {
    "torch.det": _leibniz_det,
    "torch.Tensor.det": _leibniz_det,
    "torch.linalg.det": _leibniz_det,
    "torch.prod": _product,
    "torch.Tensor.prod": _product,
    "torch.nn.functional.layer_norm": _layer_norm,
    "torch.nn.functional.huber_loss": _huber,
}


# ----------------------------------------------- our samples and spellings (add yours here)
# Factories whose values torch leaves undefined: only shape and dtype are compared.
EMPTY = {"torch.empty_like", "torch.Tensor.new_empty"}

# Entries that exist to raise a clearer NotImplementedError than the generic one.
RAISING = {
    "torch.Tensor.item",
    "torch.Tensor.tolist",
    "torch.Tensor.numpy",
    "torch.Tensor.__float__",
    "torch.Tensor.__int__",
    "torch.Tensor.__index__",
    "torch.Tensor.__array__",
    "torch.isnan",
    "torch.Tensor.isnan",
    "torch.isinf",
    "torch.Tensor.isinf",
    "torch.isfinite",
    "torch.Tensor.isfinite",
}

# Table entries whose OpInfo spells them differently: name -> (OpInfo name, how to call).
# "op": the OpInfo's own callable (it reaches the entry); "key": the entry itself;
# "inplace": the entry itself, on samples that do not broadcast the input.
_DUNDER = {
    "add": "add",
    "sub": "sub",
    "mul": "mul",
    "matmul": "matmul",
    "pow": "pow",
    "truediv": "div",
    "lt": "lt",
    "le": "le",
    "gt": "gt",
    "ge": "ge",
    "eq": "eq",
    "ne": "ne",
}
NAME_MAP: dict[str, tuple[str, str]] = {
    "torch.Tensor.T.__get__": ("T", "op"),
    "torch.Tensor.mT.__get__": ("mT", "op"),
    "torch.where": ("where", "op"),
    "torch.functional.einsum": ("einsum", "op"),
    "torch.relu": ("nn.functional.relu", "key"),
    "torch.Tensor.relu": ("nn.functional.relu", "key"),
}
for _d, _o in _DUNDER.items():
    NAME_MAP[f"torch.Tensor.__{_d}__"] = (_o, "key")
    NAME_MAP[f"torch.Tensor.__i{_d}__"] = (_o, "inplace")


def _t(*shape: int, lo: float = -2.0, hi: float = 2.0) -> Tensor:
    g = torch.Generator().manual_seed(len(shape) * 7 + sum(shape))
    return torch.rand(shape, generator=g, dtype=torch.float64) * (hi - lo) + lo


def _setitem(idx: Any) -> Callable[[Tensor, Any], Tensor]:
    def f(x: Tensor, v: Any) -> Tensor:
        x = x.clone()
        x[idx] = v
        return x

    return f


def _identity(x: Tensor, *a: Any, **k: Any) -> Tensor:
    return x


# Our own samples, for entries without an OpInfo: name -> (call, samples, reference call).
def _extra() -> dict[str, tuple[Callable, list[Sample], Callable | None]]:
    vf = torch._C._VariableFunctions
    ex: dict[str, tuple[Callable, list[Sample], Callable | None]] = {}
    for n in (1, 2, 3):
        f = getattr(vf, f"atleast_{n}d")
        ex[f"_VariableFunctionsClass.atleast_{n}d"] = (
            lambda xs, f=f: f(xs),
            [Sample([_t(), _t(3), _t(2, 3), _t(2, 3, 1)])],
            None,
        )
    scalar = [Sample(_t()), Sample(_t(1))]
    for name in RAISING:
        if name.startswith("torch.Tensor.") and not name.split(".")[-1].startswith("is"):
            attr = name.split(".")[-1]
            ex[name] = (lambda x, attr=attr: getattr(Tensor, attr)(x), scalar, None)
    ex["torch.Tensor.__bool__"] = (lambda x: bool(x), scalar, None)
    ex["torch.Tensor.__iter__"] = (lambda x: tuple(x), [Sample(_t(3, 2)), Sample(_t(2))], None)
    ex["torch.Tensor.cpu"] = (lambda x: x.cpu(), [Sample(_t(2, 3))], None)
    for name in ("torch.detach", "torch.Tensor.detach"):
        ex[name] = (lambda x: x.detach(), [Sample(_t(2, 3))], _identity)
    ex["torch.Tensor.requires_grad_"] = (
        lambda x: x.requires_grad_(False),
        [Sample(_t(3))],
        _identity,
    )
    ex["torch.Tensor.requires_grad.__get__"] = (lambda x: x.requires_grad, [Sample(_t(3))], None)
    ex["torch.Tensor.new_tensor"] = (
        lambda x: x.new_tensor([1.5, -2.0]),
        [Sample(_t(3))],
        None,
    )
    ex["torch.Tensor.copy_"] = (
        lambda x, v: x.clone().copy_(v),
        [Sample(_t(2, 3), (_t(2, 3),)), Sample(_t(2, 3), (_t(3),)), Sample(_t(3), (_t(1),))],
        None,
    )
    ex["torch.Tensor.type_as"] = (
        lambda x, o: x.type_as(o),
        [Sample(_t(3), (torch.zeros(2, dtype=torch.float32),))],
        None,
    )
    return ex


EXTRA = _extra()
SETITEM_CASES = [
    (1, lambda: _t(4)),
    (slice(1, 3), lambda: _t(2, 4)),
    ((0, slice(None, None, 2)), lambda: _t(2)),
    (torch.tensor([2, 0]), lambda: _t(2, 4)),
    ((Ellipsis, 1), lambda: 0.5),
    (torch.tensor([True, False, True]), lambda: _t(4)),
]
