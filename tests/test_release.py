"""``torch_hyper.release_buffers()``: the kernels' kept buffers go, results and pending
backwards stay exact (against the same computation without a release)."""

from __future__ import annotations

import torch

import torch_hyper as th
import torch_hyper.pk as thpk
from torch_hyper.chain import _pool
from torch_hyper.pk import _tree
from torch_hyper.robots import iiwa7
from torch_hyper.robots._generate import branched_tree_urdf
from torch_hyper.trajectory import BASIS_CACHE


def _chain_grad(chain, qc, release_between: bool) -> tuple[torch.Tensor, torch.Tensor]:
    leaf = qc.clone().requires_grad_(True)
    state = chain.hyper_state_coeffs(leaf)
    w = torch.linspace(-1.0, 1.0, state.coeffs.numel(), dtype=qc.dtype).reshape(state.coeffs.shape)
    loss = (state.coeffs * w).sum() + state.pose.square().sum()
    if release_between:
        assert _pool.held_bytes() > 0  # several chunks: the forward kept tape slots
        th.release_buffers()
        assert _pool.held_bytes() == 0
    (g,) = torch.autograd.grad(loss, leaf)
    return state.coeffs.detach(), g


def test_release_between_forward_and_backward_keeps_the_chain_gradient_exact():
    chain = iiwa7(torch.float64).screw_chain
    gen = torch.Generator().manual_seed(3)
    qc = torch.randn(5, 5000, 7, dtype=torch.float64, generator=gen) * 0.5  # 3 chunks
    want_h, want_g = _chain_grad(chain, qc, release_between=False)
    got_h, got_g = _chain_grad(chain, qc, release_between=True)
    torch.testing.assert_close(got_h, want_h, rtol=0, atol=0)
    torch.testing.assert_close(got_g, want_g, rtol=1e-12, atol=1e-12)
    # and the next call, which rebuilds its plan, agrees too
    again_h, again_g = _chain_grad(chain, qc, release_between=False)
    torch.testing.assert_close(again_g, want_g, rtol=1e-12, atol=1e-12)


def test_release_empties_the_tree_pools_and_keeps_results_and_gradients():
    chain = thpk.build_chain_from_urdf(branched_tree_urdf(0))
    gen = torch.Generator().manual_seed(4)
    qc = torch.randn(5, 600, chain.n_joints, dtype=torch.float64, generator=gen) * 0.5

    def run(release_between: bool):
        leaf = qc.clone().requires_grad_(True)
        out = thpk.forward_kinematics(chain, th.HyperTensor.from_coeffs(leaf))
        vals = {k: v.coeffs.detach().clone() for k, v in out.items()}
        loss = sum((v.coeffs * (i + 1)).square().sum() for i, v in enumerate(out.values()))
        if release_between:
            kern = _tree.tree_kernel(chain)
            assert kern._plans and kern._out_pool
            th.release_buffers()
            assert not kern._plans and not kern._out_pool and not kern._out_adjoints
        (g,) = torch.autograd.grad(loss, leaf)
        return vals, g

    want_v, want_g = run(False)
    got_v, got_g = run(True)
    for k in want_v:
        torch.testing.assert_close(got_v[k], want_v[k], rtol=0, atol=0)
    torch.testing.assert_close(got_g, want_g, rtol=1e-12, atol=1e-12)


def test_release_clears_the_basis_cache():
    ctrl = torch.randn(12, 7, dtype=torch.float64)
    spline = th.trajectory.BSpline(ctrl, degree=7, duration=4.0)
    t = th.variable(torch.linspace(0.0, 4.0, 41, dtype=torch.float64), 4)
    want = spline(t).coeffs
    assert len(BASIS_CACHE) > 0
    th.release_buffers()
    assert len(BASIS_CACHE) == 0
    torch.testing.assert_close(spline(t).coeffs, want, rtol=0, atol=0)
