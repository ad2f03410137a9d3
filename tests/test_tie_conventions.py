"""Selections at ties (equal primals, a kink of the function): the series must be what nested
``torch.func.jvp`` through torch's own op gives (torch's convention, op by op), at orders 1-3.

References: :func:`torch_hyper.baselines.nested_jvp_derivatives` of the plain op along the
operands' polynomials ``sum_j c_j t^j``, never the rules themselves.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest
import torch

import torch_hyper as th
from torch_hyper.baselines import nested_jvp_derivatives

f64 = torch.float64
K = 3

# primals with ties at entries 0 and 2, strict orders elsewhere; an entry with min > max
X = [0.0, 1.0, 2.0, 3.0, 2.5]
LO = [0.0, 2.0, 2.0, 4.0, 3.0]
HI = [0.0, 1.0, 3.0, 3.0, 1.0]


def _stack(primal: list[float], seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    higher = torch.randn(K, len(primal), generator=g, dtype=f64)
    return torch.cat([torch.tensor([primal], dtype=f64), higher])


def _poly(c: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    return lambda t: sum(c[j] * t**j for j in range(c.shape[0]))


def _reference(op: Callable[..., torch.Tensor], stacks: list[torch.Tensor]) -> torch.Tensor:
    t0 = torch.tensor(0.0, dtype=f64)
    ds = nested_jvp_derivatives(lambda t: op(*[_poly(c)(t) for c in stacks]), t0, K)
    return torch.stack([d / math.factorial(j) for j, d in enumerate(ds)])


CASES = {
    "maximum": (lambda a, b: torch.maximum(a, b), [X, LO]),
    "minimum": (lambda a, b: torch.minimum(a, b), [X, HI]),
    "fmax": (lambda a, b: torch.fmax(a, b), [X, LO]),
    "fmin": (lambda a, b: torch.fmin(a, b), [X, LO]),
    "clamp-min-tensor": (lambda x, lo: torch.clamp(x, min=lo), [X, LO]),
    "clamp-max-tensor": (lambda x, hi: torch.clamp(x, max=hi), [X, HI]),
    "clamp-both-tensors": (lambda x, lo, hi: torch.clamp(x, lo, hi), [X, LO, HI]),
    "clip-min-tensor": (lambda x, lo: torch.clip(x, min=lo), [X, LO]),
    "clamp-min-number": (lambda x: torch.clamp(x, min=2.0), [X]),
    "clamp-max-number": (lambda x: torch.clamp(x, max=1.0), [X]),
    "clamp-both-numbers": (lambda x: torch.clamp(x, 1.0, 2.0), [X]),
    "clamp-min-above-max": (lambda x: torch.clamp(x, 2.0, 1.0), [X]),
    "relu": (lambda x: torch.relu(x - 2.0), [X]),
}


@pytest.mark.parametrize("name", list(CASES))
def test_ties_follow_torch_nested_jvp(name: str) -> None:
    op, primals = CASES[name]
    stacks = [_stack(p, seed) for seed, p in enumerate(primals)]
    got = op(*[th.HyperTensor(c) for c in stacks]).coeffs
    ref = _reference(op, stacks)
    torch.testing.assert_close(got, ref, rtol=1e-13, atol=1e-13)


def test_tie_of_one_series_with_itself_is_that_series() -> None:
    """maximum(x, x) at every entry a tie: the mean of a series with itself is the series."""
    x = th.HyperTensor(_stack(X, 3))
    torch.testing.assert_close(torch.maximum(x, x).coeffs, x.coeffs, rtol=0, atol=0)


def test_nan_primal_still_propagates() -> None:
    nan = float("nan")
    x = th.HyperTensor(_stack([nan, 1.0, 2.0], 4))
    lo = th.HyperTensor(_stack([0.0, nan, 2.0], 5))
    for got, want in [
        (torch.maximum(x, lo).primal, torch.maximum(x.primal, lo.primal)),
        (torch.fmax(x, lo).primal, torch.fmax(x.primal, lo.primal)),
        (torch.clamp(x, min=lo).primal, torch.clamp(x.primal, min=lo.primal)),
        (torch.clamp(x, lo, lo + 1.0).primal, torch.clamp(x.primal, lo.primal, lo.primal + 1)),
        (torch.clamp(x, min=nan).primal, torch.clamp(x.primal, min=nan)),
    ]:
        torch.testing.assert_close(got, want, equal_nan=True, rtol=0, atol=0)
