"""Reductions and norms: sum, mean, trace (linear) and the 2-/Frobenius norm (sqrt of a sum)."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import dims, no_out, ops, wrap


def _reduce_dims(a: HyperTensor, dim: Any) -> tuple[int, ...]:
    # torch: dim=None and dim=() both reduce every dimension; a 0-d tensor has none.
    if a.ndim == 0:
        if dim is not None:
            dims(dim, 0)  # torch's range check: a 0-d tensor takes dim 0 or -1
        return ()
    if dim is None or (isinstance(dim, (tuple, list)) and len(dim) == 0):
        return tuple(range(1, a.ndim + 1))
    d = dims(dim, a.ndim)
    return (d,) if isinstance(d, int) else d


def _linear_reduce(real: Any):
    def impl(a: HyperTensor, dim: Any = None, keepdim: bool = False, **kw: Any) -> HyperTensor:
        no_out(real.__name__, kw)
        dtype = kw.pop("dtype", None)
        if kw:
            raise TypeError(f"{real.__name__}() got unexpected keyword arguments {sorted(kw)}")
        c = a._coeffs if dtype is None else a._coeffs.to(dtype)
        d = _reduce_dims(a, dim)
        if not d:
            return wrap(c.clone())  # a 0-d tensor: nothing to reduce (as torch)
        return wrap(real(c, dim=d, keepdim=keepdim))

    return impl


sum_ = _linear_reduce(torch.sum)
implements(*ops("sum"))(sum_)
implements(*ops("mean"))(_linear_reduce(torch.mean))


@implements(*ops("trace"))
def trace(a: HyperTensor) -> HyperTensor:
    torch.trace(a.primal)  # torch's shape check (2-D only)
    return wrap(torch.diagonal(a._coeffs, dim1=-2, dim2=-1).sum(-1))


def _two_norm(a: HyperTensor, dim: Any, keepdim: bool, dtype: Any) -> HyperTensor:
    # sqrt(sum x^2) by the real-power recurrence.
    if dtype is not None:
        a = wrap(a._coeffs.to(dtype))
    c = a._coeffs
    d = _reduce_dims(a, dim)
    sq = S.mul(c, c)
    s = torch.sum(sq, dim=d, keepdim=keepdim) if d else sq
    # At a zero norm the series of |x| is not analytic; torch's derivative there is 0 (the
    # subgradient convention of abs at 0), and so are the higher coefficients here. Double
    # where: the root runs on 1 there, so the untaken branch has no 1/0 in its backward.
    zero = s[0] == 0
    one = S.constant(torch.ones_like(s[0]), s.shape[0] - 1)
    out = S.pow_scalar(torch.where(zero, one, s), 0.5)
    out = torch.where(zero, torch.zeros_like(out), out)[1:]
    # the primal is torch's own norm (its reduction rounds differently from sqrt(sum x^2))
    p0 = torch.linalg.vector_norm(c[0], 2, tuple(i - 1 for i in d) or None, keepdim)
    return wrap(torch.cat([p0.unsqueeze(0), out], 0))


def _matrix_case(a: HyperTensor, ord: Any, dim: Any) -> bool:
    if isinstance(dim, (tuple, list)) and len(dim) == 2:
        return True
    return dim is None and ord is not None and a.ndim == 2


@implements(torch.norm, Tensor.norm)
def norm(
    a: HyperTensor, p: Any = "fro", dim: Any = None, keepdim: bool = False, **kw: Any
) -> HyperTensor:
    no_out("norm", kw)
    dtype = kw.pop("dtype", None)
    if kw:
        raise TypeError(f"norm() got unexpected keyword arguments {sorted(kw)}")
    if p not in ("fro", 2, 2.0, None):
        raise NotImplementedError(
            f"torch_hyper: norm with p={p!r}; only the 2-/Frobenius norm has a rule"
        )
    return _two_norm(a, dim, keepdim, dtype)


@implements(torch.linalg.norm)
def linalg_norm(
    a: HyperTensor, ord: Any = None, dim: Any = None, keepdim: bool = False, **kw: Any
) -> HyperTensor:
    no_out("linalg.norm", kw)
    dtype = kw.pop("dtype", None)
    if kw:
        raise TypeError(f"linalg.norm() got unexpected keyword arguments {sorted(kw)}")
    # torch's own argument checks (e.g. ord='fro' of a vector) on the primal's shape
    torch.linalg.norm(a.primal.detach(), ord, dim, keepdim, dtype=dtype)
    if _matrix_case(a, ord, dim):
        if ord not in (None, "fro"):
            raise NotImplementedError(
                f"torch_hyper: linalg.norm(A, ord={ord!r}) of a matrix (a spectral/nuclear/"
                "induced norm) has no rule; only ord='fro' (or None) is supported"
            )
    elif ord not in (None, 2, 2.0):
        raise NotImplementedError(
            f"torch_hyper: linalg.norm with ord={ord!r}; only the 2-norm of vectors has a rule"
        )
    return _two_norm(a, dim, keepdim, dtype)


@implements(torch.linalg.vector_norm)
def vector_norm(
    a: HyperTensor, ord: Any = 2, dim: Any = None, keepdim: bool = False, **kw: Any
) -> HyperTensor:
    no_out("linalg.vector_norm", kw)
    dtype = kw.pop("dtype", None)
    if kw:
        raise TypeError(f"linalg.vector_norm() got unexpected keyword arguments {sorted(kw)}")
    if ord not in (2, 2.0):
        raise NotImplementedError(
            f"torch_hyper: linalg.vector_norm with ord={ord!r}; only ord=2 has a rule"
        )
    return _two_norm(a, dim, keepdim, dtype)
