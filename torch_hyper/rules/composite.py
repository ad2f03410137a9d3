"""Composite ops: ``F.linear`` and the ``add*`` family, softmax, products, moments, losses, ...

Most rules are written in terms of HyperTensor ops that have exact rules (matmul, mul, sum,
the series kernels), so each is exact as long as each step is. torch's own op runs on the
primals first: its argument checks and errors, its result's shape and dtype, and coefficient
0 (bit-identical to torch's value).

Conventions at kinks and ties (what nested ``torch.func.jvp`` through torch's op gives):

* ``l1_loss``, ``vector_norm(ord=1)``: ``|x|`` at 0 has every coefficient 0 (abs's 0 there);
* ``smooth_l1_loss``/``huber_loss``: the quadratic piece for ``|d| < beta`` (strict);
* ``vector_norm(ord=p)``: a zero entry contributes 0 to every coefficient (torch masks it);
* ``vector_norm(ord=+-inf)``: the mean of the series of all entries tied at the extremum of
  ``|x|`` (torch's ``evenly_read_jvp``), each with abs's sign convention;
* ``prod``/``cumprod`` multiply series (no division): exact with any number of zeros.
"""

from __future__ import annotations

import inspect
import math
import sys
from types import FrameType
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor
from torch.nn import _reduction

from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import dims, is_hyper, no_out, ops, primal_of, wrap
from .reductions import _reduce_dims, _two_norm


def _with(p0: Tensor, h: Any) -> Any:
    """``h`` (a HyperTensor or plain) with coefficient 0 replaced by torch's ``p0``."""
    if not is_hyper(h):
        return p0
    c = h._coeffs
    return wrap(
        torch.cat([p0.unsqueeze(0), c[1:].to(p0.dtype).expand((c.shape[0] - 1,) + p0.shape)])
    )


def _scaled(x: Any, s: Any) -> Any:
    return x if isinstance(s, (int, float)) and s == 1 else x * s


# ------------------------------------------------------------------ linear and the add* family
@implements(F.linear)
def linear(input: Any, weight: Any, bias: Any = None) -> Any:
    if is_hyper(input) and not is_hyper(weight) and not is_hyper(bias):
        # a layer of plain parameters: the bias enters coefficient 0 only, so coefficients
        # 1..K are one matmul of the input's, and coefficient 0 is torch's own F.linear. One
        # split (its backward is one concatenation, a read of c[0] and c[1:] would zero-fill
        # the whole stack twice) and one stack at the end
        c0, hi = input._coeffs.split([1, input._coeffs.shape[0] - 1])
        p0 = F.linear(c0.squeeze(0), weight, bias)  # torch's checks, dtype and value
        out = torch.matmul(hi, weight.t() if weight.ndim == 2 else weight)
        return wrap(torch.cat([p0.unsqueeze(0), out], 0))
    p0 = F.linear(primal_of(input), primal_of(weight), primal_of(bias))
    w_t = weight.t() if weight.ndim == 2 else weight
    out = torch.matmul(input, w_t)
    return _with(p0, out if bias is None else out + bias)


def _add_product(real: Any, product: Any) -> Any:
    def rule(input: Any, a: Any, b: Any, *, beta: Any = 1, alpha: Any = 1) -> Any:
        p0 = real(primal_of(input), primal_of(a), primal_of(b), beta=beta, alpha=alpha)
        prod = _scaled(product(a, b), alpha)
        # torch: beta == 0 ignores input (its NaN and inf do not propagate)
        out = prod if beta == 0 else _scaled(input, beta) + prod
        return _with(p0, out)

    return rule


for _n, _p in (("addmm", torch.matmul), ("addmv", torch.matmul), ("baddbmm", torch.matmul)):
    implements(*ops(_n))(_add_product(getattr(torch, _n), _p))


def _addc(name: str, op: Any) -> None:
    real = getattr(torch, name)

    @implements(*ops(name))
    def rule(input: Any, t1: Any, t2: Any, *, value: Any = 1) -> Any:
        p0 = real(primal_of(input), primal_of(t1), primal_of(t2), value=value)
        return _with(p0, input + _scaled(op(t1, t2), value))


_addc("addcdiv", torch.div)
_addc("addcmul", torch.mul)


@implements(*ops("lerp"))
def lerp(start: Any, end: Any, weight: Any) -> Any:
    p0 = torch.lerp(primal_of(start), primal_of(end), primal_of(weight))
    return _with(p0, start + weight * (end - start))


# ------------------------------------------------------------------ softmax family
def _shift_max(c: Tensor, d: int) -> Tensor:
    """``c`` minus the primal's max along stack dim ``d`` (coefficient 0 only; a constant, so
    exact); a non-finite max shifts by 0."""
    m = c[0].detach().amax(d - 1, keepdim=True) if c[0].numel() else c[0].detach()
    m = torch.where(torch.isfinite(m), m, torch.zeros_like(m))
    return torch.cat([(c[0] - m).unsqueeze(0), c[1:]], 0)


def _lse(c: Tensor, ds: tuple[int, ...], keepdim: bool) -> Tensor:
    """Series of ``logsumexp`` over stack dims ``ds`` (coefficient 0 not torch's: replace)."""
    # one shift for all reduced dims (a shift per dim would differ between the summands)
    m = c[0].detach().amax(tuple(d - 1 for d in ds), keepdim=True) if c[0].numel() else c[0]
    m = torch.where(torch.isfinite(m), m, torch.zeros_like(m)).detach()
    e = torch.cat([(c[0] - m).unsqueeze(0), c[1:]], 0)
    return S.log(S.exp(e).sum(ds, keepdim=keepdim))


def _softmax_args(a: HyperTensor, dim: Any, dtype: Any, name: str) -> tuple[Tensor, int]:
    c = a._coeffs if dtype is None else a._coeffs.to(dtype)
    if dim is None:
        dim = 0 if a.ndim in (0, 1, 3) else 1  # torch's legacy implicit dim (it warns)
    return c, dims(dim, a.ndim)


def _softmax_rule(log: bool) -> Any:
    real = torch.log_softmax if log else torch.softmax

    def rule(a: HyperTensor, dim: Any = None, _stacklevel: int = 3, dtype: Any = None) -> Any:
        if dim is None:
            # F.softmax's legacy implicit dim (torch's own warning and choice)
            fn = F.log_softmax if log else F.softmax
            p0 = fn(a.primal, dim, _stacklevel, dtype)
        else:
            p0 = real(a.primal, dim, dtype=dtype)
        c, d = _softmax_args(a, dim, dtype, "softmax")
        if c[0].ndim == 0:
            c, d = c.unsqueeze(-1), 1
        if log:
            out = c - _lse(c, (d,), True)
        else:
            e = S.exp(_shift_max(c, d))
            out = S.div(e, e.sum(d, keepdim=True))
        return _with(p0, wrap(out.reshape((c.shape[0],) + p0.shape)))

    return rule


implements(*ops("softmax"), F.softmax, torch.special.softmax)(_softmax_rule(False))
implements(*ops("log_softmax"), F.log_softmax, torch.special.log_softmax)(_softmax_rule(True))


@implements(*ops("logsumexp"), torch.special.logsumexp)
def logsumexp(a: HyperTensor, dim: Any = None, keepdim: bool = False) -> Any:
    p0 = torch.logsumexp(a.primal, dim, keepdim) if dim is not None else torch.logsumexp(a.primal)  # type: ignore[call-arg]
    d = _reduce_dims(a, dim)
    if not d:
        return _with(p0, a)
    return _with(p0, wrap(_lse(a._coeffs, d, keepdim)))


# ------------------------------------------------------------------ products and scans
def _prod_last(c: Tensor) -> Tensor:
    """Series product over the last axis of ``c`` (K+1, ..., n): a tree of ``log2 n`` Cauchy
    products, no division (exact with zeros)."""
    while c.shape[-1] > 1:
        n = c.shape[-1]
        if n % 2:
            c = torch.cat([c, S.constant(torch.ones_like(c[0, ..., :1]), c.shape[0] - 1)], -1)
        c = S.mul(c[..., 0::2], c[..., 1::2])
    return c.squeeze(-1)


@implements(*ops("prod"))
def prod(a: HyperTensor, *args: Any, **kw: Any) -> Any:
    no_out("prod", kw)
    p0 = torch.prod(a.primal, *args, **kw)
    dtype = kw.get("dtype")
    c = a._coeffs if dtype is None else a._coeffs.to(dtype)
    d = args[0] if args else kw.get("dim")
    if d is None:
        flat = c.reshape(c.shape[0], -1)
        if flat.shape[1] == 0:
            return _with(p0, wrap(S.constant(torch.ones_like(p0), c.shape[0] - 1)))
        return _with(p0, wrap(_prod_last(flat)))
    if a.ndim == 0:
        return _with(p0, wrap(c.clone()))
    sd = dims(d, a.ndim)
    moved = c.movedim(sd, -1)
    if moved.shape[-1] == 0:
        return _with(p0, wrap(S.constant(torch.ones_like(p0), c.shape[0] - 1)))
    return _with(p0, wrap(_prod_last(moved).reshape((c.shape[0],) + p0.shape)))


def _prefix_products(c: Tensor, d: int) -> Tensor:
    """Prefix products of a series along stack dim ``d`` by a Hillis-Steele scan: ``log2 n``
    Cauchy products, no division (exact with zeros)."""
    c = c.movedim(d, -1)
    n, step = c.shape[-1], 1
    while step < n:
        head, tail = c[..., :step], S.mul(c[..., step:], c[..., : n - step])
        c = torch.cat([head, tail], -1)
        step *= 2
    return c.movedim(-1, d)


def _cumulative(name: str, scan: Any) -> None:
    """``cumsum``/``cumprod``: torch's op on the primal, ``scan`` on the coefficient stack."""
    real = getattr(torch, name)

    @implements(*ops(name))
    def rule(a: HyperTensor, dim: int, *, dtype: Any = None) -> Any:
        p0 = real(a.primal, dim, dtype=dtype)
        c = a._coeffs if dtype is None else a._coeffs.to(dtype)
        if a.ndim == 0:
            return _with(p0, wrap(c.clone()))
        return _with(p0, wrap(scan(c, dims(dim, a.ndim))))

    rule.__name__ = rule.__qualname__ = name


_cumulative("cumsum", torch.cumsum)  # linear: every coefficient alike
_cumulative("cumprod", _prefix_products)


# ------------------------------------------------------------------ moments
def _var_args(args: tuple, kw: dict) -> tuple[Any, float, bool]:
    """(dim, correction, keepdim) from any of torch's var/std signatures."""
    rest = list(args)
    dim, unbiased, keepdim = kw.get("dim"), kw.get("unbiased"), kw.get("keepdim", False)
    if rest and isinstance(rest[0], bool):
        unbiased = rest.pop(0)
    elif rest:
        dim = rest.pop(0)
        if rest and (isinstance(rest[0], bool) and "correction" not in kw):
            unbiased = rest.pop(0)
        if rest:
            keepdim = rest.pop(0)
    corr = kw.get("correction")
    if corr is None:
        corr = 1 if unbiased is None or unbiased else 0
    return dim, float(corr), bool(keepdim)


def _var_series(a: HyperTensor, dim: Any, corr: float, keepdim: bool) -> Tensor:
    c = a._coeffs
    d = _reduce_dims(a, dim)
    if not d:
        d, c = (1,), c.unsqueeze(1)
    n = math.prod(c.shape[i] for i in d)
    if n == 0:  # torch: NaN value, derivatives 0
        return torch.zeros_like(c.sum(d, keepdim=keepdim))
    dev = c - c.mean(d, keepdim=True)
    return S.mul(dev, dev).sum(d, keepdim=keepdim) / max(n - corr, 0)


def _moment(name: str, root: bool) -> None:
    real = getattr(torch, name)

    @implements(*ops(name))
    def rule(a: HyperTensor, *args: Any, **kw: Any) -> Any:
        no_out(name, kw)
        p0 = real(a.primal, *args, **kw)
        dim, corr, keepdim = _var_args(args, kw)
        v = _var_series(a, dim, corr, keepdim)
        if root:
            v = S.pow_scalar(v, 0.5)
        return _with(p0, wrap(v.reshape((v.shape[0],) + p0.shape)))


_moment("var", False)
_moment("std", True)


# ------------------------------------------------------------------ determinant
def _det_series(c: Tensor) -> Tensor:
    """Series of ``det`` of (K+1, ..., n, n) matrices.

    n <= 3: the Leibniz formula in Cauchy products (exact for singular primals too).
    n >= 4: ``det(A) = det(A_0) exp(tr log(I + M))`` with the nilpotent ``M = A_0^-1 (A - A_0)``,
    ``tr log(I + M) = sum_k (-1)^(k+1) tr(M^k) / k`` (finite: ``M^(K+1) = 0``); needs an
    invertible primal (NaN otherwise).
    """
    n = c.shape[-1]
    if n == 0:
        return S.constant(torch.ones(c.shape[1:-2], dtype=c.dtype, device=c.device), c.shape[0] - 1)
    if n <= 3:
        e = [[c[..., i, j] for j in range(n)] for i in range(n)]
        if n == 1:
            return e[0][0]
        if n == 2:
            return S.mul(e[0][0], e[1][1]) - S.mul(e[0][1], e[1][0])
        m = S.mul
        return (
            m(e[0][0], m(e[1][1], e[2][2]) - m(e[1][2], e[2][1]))
            - m(e[0][1], m(e[1][0], e[2][2]) - m(e[1][2], e[2][0]))
            + m(e[0][2], m(e[1][0], e[2][1]) - m(e[1][1], e[2][0]))
        )
    order = c.shape[0] - 1
    mt = torch.linalg.solve(c[0].unsqueeze(0), torch.cat([torch.zeros_like(c[:1]), c[1:]], 0))
    pk, tr = mt, torch.zeros_like(c[..., 0, 0])
    for k in range(1, order + 1):
        tr = tr + ((-1) ** (k + 1) / k) * torch.diagonal(pk, dim1=-2, dim2=-1).sum(-1)
        if k < order:
            pk = S.matmul(pk, mt)
    return S.mul(S.constant(torch.linalg.det(c[0]), order), S.exp(tr))


@implements(torch.linalg.det, torch.det, Tensor.det)
def det(a: HyperTensor) -> Any:
    return _with(torch.linalg.det(a.primal), wrap(_det_series(a._coeffs)))


# ------------------------------------------------------------------ norms
def _abs(c: Tensor) -> Tensor:
    return c * torch.sign(c[0])  # abs's convention at 0: every coefficient 0


@implements(torch.linalg.vector_norm)
def vector_norm(a: Any, ord: Any = 2, dim: Any = None, keepdim: bool = False, **kw: Any) -> Any:
    no_out("linalg.vector_norm", kw)
    dtype = kw.pop("dtype", None)
    if kw:
        raise TypeError(f"linalg.vector_norm() got unexpected keyword arguments {sorted(kw)}")
    p0 = torch.linalg.vector_norm(a.primal, ord, dim, keepdim, dtype=dtype)
    if ord in (2, 2.0):
        return _two_norm(a, dim, keepdim, dtype)
    c = a._coeffs if dtype is None else a._coeffs.to(dtype)
    h = wrap(c)
    d = _reduce_dims(h, dim)
    if not d:
        d, c = (1,), c.unsqueeze(1)
    ac = _abs(c)
    if ord in (math.inf, -math.inf):
        x = ac[0]
        pd = tuple(i - 1 for i in d)
        v = x.amax(pd, keepdim=True) if ord == math.inf else x.amin(pd, keepdim=True)
        tie = (x == v) | torch.isnan(x)
        hi = torch.where(tie, ac[1:], 0.0).sum(d, keepdim) / tie.sum(pd, keepdim)
        return _with(p0, wrap(torch.cat([p0.unsqueeze(0), hi.reshape((-1,) + p0.shape)])))
    if not isinstance(ord, (int, float)) or isinstance(ord, bool) or ord <= 0:
        raise NotImplementedError(
            f"torch_hyper: linalg.vector_norm with ord={ord!r}; ord must be inf, -inf or > 0"
        )
    if ord == 1:
        return _with(p0, wrap(ac.sum(d, keepdim=keepdim).reshape((-1,) + p0.shape)))
    pw = S.pow_scalar(ac, float(ord)) if not float(ord).is_integer() else S.pow_int(ac, int(ord))
    # a zero entry adds nothing (torch's jvp masks it; |x|^p has no series there for p < K)
    pw = torch.where(c[0] == 0, torch.zeros_like(pw), pw)
    s = pw.sum(d, keepdim=keepdim)
    return _with(p0, wrap(S.pow_scalar(s, 1.0 / float(ord)).reshape((-1,) + p0.shape)))


@implements(F.normalize)
def normalize(input: Any, p: float = 2.0, dim: int = 1, eps: float = 1e-12, out: Any = None) -> Any:
    no_out("normalize", {"out": out})
    p0 = F.normalize(input.primal, p, dim, eps)
    den = torch.linalg.vector_norm(input, p, dim, keepdim=True)
    return _with(p0, input / torch.clamp(den, min=eps))


@implements(F.cosine_similarity)
def cosine_similarity(x1: Any, x2: Any, dim: int = 1, eps: float = 1e-8) -> Any:
    p0 = F.cosine_similarity(primal_of(x1), primal_of(x2), dim, eps)
    shape = torch.broadcast_shapes(x1.shape, x2.shape)
    x1, x2 = x1.expand(shape), x2.expand(shape)

    def unit(x: Any) -> Any:
        if not is_hyper(x):
            return x / torch.linalg.vector_norm(x, 2, dim, keepdim=True).clamp_min(eps)
        return x / torch.clamp(torch.linalg.vector_norm(x, 2, dim, keepdim=True), min=eps)

    return _with(p0, (unit(x1) * unit(x2)).sum(dim))


@implements(torch.linalg.vecdot)
def vecdot(x: Any, y: Any, *, dim: int = -1) -> Any:
    p0 = torch.linalg.vecdot(primal_of(x), primal_of(y), dim=dim)
    return _with(p0, (x * y).sum(dim))


@implements(*ops("kron"))
def kron(a: Any, b: Any) -> Any:
    p0 = torch.kron(primal_of(a), primal_of(b))
    nd = max(a.ndim, b.ndim)
    sa = (1,) * (nd - a.ndim) + tuple(a.shape)
    sb = (1,) * (nd - b.ndim) + tuple(b.shape)
    ai = a.reshape([s for n in sa for s in (n, 1)])
    bi = b.reshape([s for n in sb for s in (1, n)])
    return _with(p0, (ai * bi).reshape(p0.shape))


@implements(torch.tensordot)
def tensordot(a: Any, b: Any, dims: Any = 2, out: Any = None) -> Any:
    no_out("tensordot", {"out": out})
    p0 = torch.tensordot(primal_of(a), primal_of(b), dims)
    if isinstance(dims, Tensor):
        dims = dims.tolist()
    if isinstance(dims, int):
        da, db = list(range(a.ndim - dims, a.ndim)), list(range(dims))
    else:
        da, db = ([d] if isinstance(d, int) else list(d) for d in dims)
    da, db = [d % max(a.ndim, 1) for d in da], [d % max(b.ndim, 1) for d in db]
    # torch broadcasts a size-1 contracted dim against the other operand's size
    sa, sb = list(a.shape), list(b.shape)
    for i, j in zip(da, db):
        sa[i] = sb[j] = max(sa[i], sb[j])
    a, b = a.expand(sa), b.expand(sb)
    fa = [i for i in range(a.ndim) if i not in da]
    fb = [i for i in range(b.ndim) if i not in db]
    k = math.prod(a.shape[i] for i in da)
    am = a.permute(fa + da).reshape(-1, k)
    bm = b.permute(db + fb).reshape(k, -1)
    return _with(p0, (am @ bm).reshape(p0.shape))


# ------------------------------------------------------------------ losses
def _reduce(loss: Any, reduction: str) -> Any:
    if reduction == "none":
        return loss
    if reduction == "sum":
        return loss.sum()
    if reduction == "mean":
        return loss.mean()
    raise ValueError(f"{reduction} is not a valid value for reduction")


def _dropped_weight(real: Any) -> Any:
    """The ``weight`` a caller gave ``real`` when torch did not pass it on, else None.

    torch 2.13's ``F.l1_loss`` names ``weight`` among the overridable arguments but leaves it
    out of the call it hands to ``__torch_function__``: without this, a weighted L1 loss of a
    HyperTensor would be the unweighted one. The weight is read from the frame of that
    ``F.l1_loss`` call (the nearest one up the stack); other callers get None.
    """
    code = getattr(real, "__code__", None)
    frame: FrameType | None = sys._getframe(1)
    while frame is not None and code is not None:
        if frame.f_code is code:
            return frame.f_locals.get("weight")
        frame = frame.f_back
    return None


def _loss(name: str, elementwise: Any, weighted_mean_by_weight: bool) -> None:
    real = getattr(F, name)

    @implements(real)
    def rule(input: Any, target: Any, *args: Any, **kw: Any) -> Any:
        bound = inspect.signature(real).bind(input, target, *args, **kw)
        bound.apply_defaults()
        ka = dict(bound.arguments)
        if "weight" in ka and ka["weight"] is None:
            ka["weight"] = _dropped_weight(real)
        plain = {k: primal_of(v) for k, v in ka.items() if k not in ("input", "target")}
        p0 = real(primal_of(input), primal_of(target), **plain)  # torch's checks, warnings
        reduction = ka["reduction"]
        if ka.get("size_average") is not None or ka.get("reduce") is not None:
            reduction = _reduction.legacy_get_string(ka["size_average"], ka["reduce"])
        shape = torch.broadcast_shapes(input.shape, target.shape)
        x, y = input.expand(shape), target.expand(shape)
        loss = elementwise(x - y, ka)
        w = ka.get("weight")
        if w is not None:
            loss = loss * w
            if reduction == "mean" and weighted_mean_by_weight:
                return _with(
                    p0, loss.sum() / primal_of(w).sum() if not is_hyper(w) else loss.sum() / w.sum()
                )
        return _with(p0, _reduce(loss, reduction))


def _smooth(d: Any, beta: float, scale_quadratic: bool) -> Any:
    """``0.5 d^2 / beta`` (or ``0.5 d^2``) where ``|d| < beta``, else the linear piece."""
    ad = torch.abs(d)
    quad = 0.5 * d * d
    if scale_quadratic:
        lin = ad - 0.5 * beta
        quad = quad / beta if beta != 0 else quad
    else:
        lin = beta * (ad - 0.5 * beta)
    return torch.where(torch.as_tensor(primal_of(ad)) < beta, quad, lin)


_loss("mse_loss", lambda d, ka: d * d, True)
_loss("l1_loss", lambda d, ka: torch.abs(d), True)
_loss("smooth_l1_loss", lambda d, ka: _smooth(d, ka["beta"], True), False)
_loss("huber_loss", lambda d, ka: _smooth(d, ka["delta"], False), False)


# ------------------------------------------------------------------ layer norm
@implements(F.layer_norm)
def layer_norm(
    input: Any, normalized_shape: Any, weight: Any = None, bias: Any = None, eps: float = 1e-5
) -> Any:
    p0 = F.layer_norm(primal_of(input), normalized_shape, primal_of(weight), primal_of(bias), eps)
    n = len(tuple(normalized_shape)) if not isinstance(normalized_shape, int) else 1
    d = tuple(range(-n, 0))
    mean = input.mean(d, keepdim=True)
    dev = input - mean
    var = (dev * dev).mean(d, keepdim=True)
    out = dev * torch.rsqrt(var + eps)
    if weight is not None:
        out = out * weight
    if bias is not None:
        out = out + bias
    return _with(p0, out)
