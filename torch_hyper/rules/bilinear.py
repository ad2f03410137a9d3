"""Bilinear products (Cauchy products, eq. (14)): matmul family, dot/inner/outer, cross, einsum.

Ops with a shape contract (``mm``, ``bmm``, ``mv``, ``dot``, ``vdot``, ``inner``, ``outer``)
first run torch's own op on the primals: that raises exactly torch's error for inputs torch
rejects and gives the primal of the result.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import align, common_order, dim, is_hyper, ops, pair, plain, primal_of, wrap
from .arithmetic import mul
from .reductions import sum_


def _vec_to_mat(c: Tensor, logical_ndim: int, side: str) -> tuple[Tensor, bool]:
    if logical_ndim == 1:
        return (c.unsqueeze(-2) if side == "left" else c.unsqueeze(-1)), True
    return c, False


@implements(*ops("matmul", dunder=True))
def matmul(a: Any, b: Any) -> HyperTensor:
    order = common_order(a, b)
    like = a._coeffs if is_hyper(a) else b._coeffs
    a_t = a if is_hyper(a) else plain(a, like)
    b_t = b if is_hyper(b) else plain(b, like)
    if a_t.ndim == 0 or b_t.ndim == 0:
        raise RuntimeError("both arguments to matmul need to be at least 1D")
    ca = a_t._coeffs if is_hyper(a_t) else a_t.unsqueeze(0)  # type: ignore[union-attr]
    cb = b_t._coeffs if is_hyper(b_t) else b_t.unsqueeze(0)  # type: ignore[union-attr]
    ca, sq_left = _vec_to_mat(ca, a_t.ndim, "left")
    cb, sq_right = _vec_to_mat(cb, b_t.ndim, "right")
    nd = max(ca.ndim, cb.ndim) - 1
    ca, cb = align(ca, nd), align(cb, nd)
    if is_hyper(a_t) and is_hyper(b_t):
        out = S.matmul(ca, cb)
    else:
        out = torch.matmul(ca, cb)  # the plain side has a length-1 leading axis
        if out.shape[0] != order + 1:
            raise RuntimeError("internal: plain operand broadcast over the order axis")
    if sq_left:
        out = out.squeeze(-2)
    if sq_right:
        out = out.squeeze(-1)
    return wrap(out)


@implements(Tensor.__rmatmul__)
def rmatmul(a: HyperTensor, b: Any) -> HyperTensor:
    """``a.__rmatmul__(b)`` is ``b @ a``."""
    return matmul(b, a)


def _checked(real: Callable[..., Tensor], series: Callable[..., HyperTensor]):
    """Run torch's ``real`` on the primals (its errors, its primal), then the series rule."""

    def impl(a: Any, b: Any, **kw: Any) -> HyperTensor:
        if kw:
            raise NotImplementedError(
                f"torch_hyper: {real.__name__} with keyword arguments {sorted(kw)} on HyperTensors"
            )
        p0 = real(primal_of(a), primal_of(b))
        out = series(a, b)._coeffs
        return wrap(torch.cat([p0.unsqueeze(0), out[1:].to(p0.dtype)], 0))

    return impl


def _inner(a: Any, b: Any) -> HyperTensor:
    if a.ndim == 0 or b.ndim == 0:
        return mul(a, b)
    n = a.shape[-1]
    a2 = a.reshape(-1, n)
    b2 = b.reshape(-1, n)
    return matmul(a2, b2.mT).reshape(tuple(a.shape[:-1]) + tuple(b.shape[:-1]))


def _outer(a: Any, b: Any) -> HyperTensor:
    return mul(a.unsqueeze(-1), b)


_CHECKED: list[tuple[Callable[..., Tensor], Callable[..., HyperTensor]]] = [
    (torch.mm, matmul),
    (torch.bmm, matmul),
    (torch.mv, matmul),
    (torch.dot, lambda a, b: sum_(mul(a, b))),
    (torch.vdot, lambda a, b: sum_(mul(a, b))),
    (torch.inner, _inner),
    (torch.outer, _outer),
    (torch.ger, _outer),
]
for _real, _series in _CHECKED:
    implements(*ops(_real.__name__))(_checked(_real, _series))


def _cross_impl(a: Any, b: Any, d: int) -> HyperTensor:
    ca, cb, _ = pair(a, b)
    nd = ca.ndim - 1
    dd = dim(d, nd) - (nd + 1)  # negative dim: valid for the pair-stacked tensors too

    def cross(x: Tensor, y: Tensor) -> Tensor:
        return torch.linalg.cross(x, y, dim=dd)

    if is_hyper(a) and is_hyper(b):
        return wrap(S.bilinear(cross, ca, cb))
    # One plain side: a constant series, the product is just a cross of every coefficient.
    plain_first = not is_hyper(a)
    p = (ca if plain_first else cb)[:1]
    h = cb if plain_first else ca
    return wrap(cross(p, h) if plain_first else cross(h, p))


@implements(torch.linalg.cross)
def linalg_cross(a: Any, b: Any, *, dim: int = -1) -> HyperTensor:
    torch.linalg.cross(primal_of(a), primal_of(b), dim=dim)  # torch's shape checks
    return _cross_impl(a, b, dim)


@implements(*ops("cross"))
def cross(a: Any, b: Any, dim: int | None = None) -> HyperTensor:
    torch.cross(primal_of(a), primal_of(b), dim=dim)  # torch's shape checks
    if dim is None:
        shape = torch.broadcast_shapes(a.shape, b.shape)
        dims = [i for i, s in enumerate(shape) if s == 3]
        if not dims:
            raise RuntimeError("no dimension of size 3 in input")
        dim = dims[0]
    return _cross_impl(a, b, dim)


@implements(torch.einsum)
def einsum(equation: str, *operands: Any) -> Any:
    if len(operands) == 1 and isinstance(operands[0], (list, tuple)):
        operands = tuple(operands[0])
    if not any(is_hyper(o) for o in operands):
        return torch.einsum(equation, *operands)
    order = common_order(*operands)
    eq = equation.replace(" ", "")
    if "->" not in eq:
        raise NotImplementedError("torch_hyper: einsum needs an explicit '->' output")
    if "..." in eq:
        raise NotImplementedError("torch_hyper: einsum with '...' is not supported; name the axes")
    # torch's checks, and the primal (torch's contraction order may differ from the fold below)
    p0 = torch.einsum(equation, *[primal_of(o) for o in operands])
    lhs, out = eq.split("->")
    subs = lhs.split(",")
    used = set(eq)
    free = [c for c in "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ" if c not in used]
    k = free[0]
    # Fold left to right: the accumulated series carries the order letter ``k``; after each
    # step keep only the labels that the output or a later operand still needs.
    acc_sub, acc = subs[0], operands[0]
    for i in range(1, len(subs)):
        needed = set(out).union(*subs[i + 1 :])
        keep = "".join(dict.fromkeys(c for c in acc_sub + subs[i] if c in needed))
        acc = _einsum_pair(acc_sub, acc, subs[i], operands[i], keep, k, order)
        acc_sub = keep
    if acc_sub != out:
        if is_hyper(acc):
            acc = wrap(torch.einsum(f"{k}{acc_sub}->{k}{out}", acc._coeffs))
        else:
            acc = torch.einsum(f"{acc_sub}->{out}", acc)
    if not is_hyper(acc):
        return acc
    return wrap(torch.cat([p0.unsqueeze(0), acc._coeffs[1:].to(p0.dtype)], 0))


def _einsum_pair(sa: str, a: Any, sb: str, b: Any, so: str, k: str, order: int) -> Any:
    if is_hyper(a) and is_hyper(b):
        eq = f"{k}{sa},{k}{sb}->{k}{so}"
        return wrap(S.bilinear(lambda x, y: torch.einsum(eq, x, y), a._coeffs, b._coeffs))
    if is_hyper(a):
        return wrap(torch.einsum(f"{k}{sa},{sb}->{k}{so}", a._coeffs, b))
    if is_hyper(b):
        return wrap(torch.einsum(f"{sa},{k}{sb}->{k}{so}", a, b._coeffs))
    return torch.einsum(f"{sa},{sb}->{so}", a, b)
