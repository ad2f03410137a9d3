"""The fused small-chunk layout of the Theorem-2 plan and its adjoint (issue 9, small batches).

Below ``FUSE_LANES`` lanes the plan runs its stages as ordered ``_foreach_addcmul_`` calls into
zeroed buffers and the adjoint its programs (wrench, pairing) likewise. Both layouts, and
their mixes with the adjoint's set-first layout of long chunks (and its sweep, for plans that
are not fused), are checked against the out-of-place autograd twin (values and gradients of
every coefficient), on every route of a chunk's tape.
"""

from __future__ import annotations

import pytest
import torch

import torch_hyper.chain._adjoint as adjoint
import torch_hyper.chain._backward as backward
import torch_hyper.chain._plan as plan
from tests._chains import random_chain as _chain
from tests._chains import rel as _rel
from torch_hyper.chain import theorem2_coeffs

F64 = torch.float64


@pytest.mark.parametrize("fuse", [True, False])
@pytest.mark.parametrize("batched", [True, False])
@pytest.mark.parametrize("order", [1, 2, 4, 6])
@pytest.mark.parametrize("prismatic", [(), (0, 3)])
def test_layouts_match_the_twin(fuse, batched, order, prismatic, monkeypatch):
    """Values, gradients, a second backward (rerun of the tape) and several chunks (slots)."""
    monkeypatch.setattr(plan, "FUSE_LANES", 1 << 30 if fuse else 0)
    monkeypatch.setattr(adjoint, "FUSE_LANES", 1 << 30 if batched else 0)
    chain = _chain(5, seed=order, prismatic=prismatic)  # fresh chain: fresh plans
    axes, points, _, consts = chain._consts(F64, torch.device("cpu"))
    gen = torch.Generator().manual_seed(order)
    for batch, chunk in ((1, None), (9, None), (50, 16)):
        qc = torch.randn(order + 1, batch, 5, generator=gen, dtype=F64)
        wh = torch.randn(order + 1, batch, 3, 4, generator=gen, dtype=F64)
        wp = torch.randn(batch, 3, 4, generator=gen, dtype=F64)
        x = qc.clone().requires_grad_(True)
        hc, pose = theorem2_coeffs(x, axes, points, chain._revolute, consts=consts, chunk=chunk)
        loss = (hc * wh).sum() + (pose * wp).sum()
        (g1,) = torch.autograd.grad(loss, x, retain_graph=True)
        (g2,) = torch.autograd.grad(loss, x)  # the tape is gone from the buffers: rerun
        y = qc.clone().requires_grad_(True)
        hc_t, pose_t = backward._twin(y, consts)
        (g_t,) = torch.autograd.grad((hc_t * wh).sum() + (pose_t * wp).sum(), y)
        assert _rel(hc, hc_t) < 1e-13 and _rel(pose, pose_t) < 1e-13
        assert _rel(g1, g_t) < 1e-12
        assert _rel(g2, g_t) < 1e-12
        lanes = backward._lanes(batch, chunk)
        assert consts.plan(order, lanes).fused == fuse
