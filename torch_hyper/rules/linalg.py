"""Linear algebra: inverse and solve by the Neumann-type recurrences of ``_series``."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import align, coeffs_of, common_order, is_hyper, primal_of, wrap


@implements(torch.linalg.inv, torch.inverse, Tensor.inverse)
def inv(a: HyperTensor) -> HyperTensor:
    return wrap(S.inv(a._coeffs))


@implements(torch.linalg.solve)
def solve(a: Any, b: Any, *, left: bool = True, **kw: Any) -> HyperTensor:
    if kw.get("out") is not None:
        raise NotImplementedError("torch_hyper: linalg.solve(..., out=...) on HyperTensors")
    if not left:
        raise NotImplementedError("torch_hyper: linalg.solve with left=False")
    pa, pb = primal_of(a), primal_of(b)
    torch.linalg.solve(pa.detach(), pb.detach())  # torch's checks (shapes, singular A)
    order = common_order(a, b)
    like = a._coeffs if is_hyper(a) else b._coeffs
    ca, cb = coeffs_of(a, order, like), coeffs_of(b, order, like)
    # torch: B is a batch of vectors iff B.ndim == 1 or (B.ndim == A.ndim - 1 and the batch
    # shapes match) -- the rule of torch.linalg.solve's docs.
    vec = pb.ndim == 1 or (pb.ndim == pa.ndim - 1 and pb.shape == pa.shape[:-1])
    if vec:
        cb = cb.unsqueeze(-1)
    nd = max(ca.ndim, cb.ndim) - 1
    ca, cb = align(ca, nd), align(cb, nd)
    out = S.solve(ca, cb)
    return wrap(out.squeeze(-1) if vec else out)
