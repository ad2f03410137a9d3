"""``ScrewChain.hyper_transform_coeffs``: the end frame's series ``g~ = h g`` from the plan.

References, independent of the plan and its adjoint: :meth:`ScrewChain.transform` (the POE on
HyperTensors, eq. (52)) for values, reverse-mode autograd through it for gradients and double
nested autograd through it for Hessian-vector products; plain FK at order 0.
"""

from __future__ import annotations

import pytest
import torch

import torch_hyper.chain._backward as backward
import torch_hyper.chain._screw as screw
from tests._chains import rel as _rel
from torch_hyper import HyperTensor
from torch_hyper.chain import ScrewChain

F64 = torch.float64


def _chain(n: int, seed: int, prismatic: tuple[int, ...], home: bool) -> ScrewChain:
    """Random axes and points, and (``home``) a random rigid home pose."""
    g = torch.Generator().manual_seed(seed)
    types = ["prismatic" if k in prismatic else "revolute" for k in range(n)]
    hm = None
    if home:
        a = torch.randn(3, generator=g, dtype=F64)
        hm = torch.eye(4, dtype=F64)
        hm[:3, :3] = torch.linalg.matrix_exp(torch.linalg.cross(torch.eye(3, dtype=F64), a[None]))
        hm[:3, 3] = torch.randn(3, generator=g, dtype=F64)
    return ScrewChain(
        torch.randn(n, 3, generator=g, dtype=F64),
        torch.randn(n, 3, generator=g, dtype=F64),
        types,
        home=hm,
    )


def _poe(chain: ScrewChain, x: torch.Tensor) -> torch.Tensor:
    return chain.transform(HyperTensor.from_coeffs(x)).coeffs


@pytest.mark.parametrize("order", [1, 2, 4, 5])
@pytest.mark.parametrize("batch", [1, 7, 3000])
@pytest.mark.parametrize("home", [True, False])
@pytest.mark.parametrize("save", [True, False])
def test_values_and_gradients_match_the_poe_route(order, batch, home, save, monkeypatch):
    """Every coefficient's gradient for a per-sample and a stride-0 cotangent (a sum).

    B = 3000 crosses the default chunk; ``save`` False sends all chunks but the last to the
    adjoint's rerun/sweep forms (no tape slots).
    """
    monkeypatch.setattr(backward, "SAVE_BYTES", 1 << 40 if save else 0)
    chain = _chain(6, seed=order + 10 * home, prismatic=(1, 4), home=home)
    gen = torch.Generator().manual_seed(batch + order)
    qc = torch.randn(order + 1, batch, 6, generator=gen, dtype=F64) * 0.7
    w = torch.randn(order + 1, batch, 4, 4, generator=gen, dtype=F64)
    ref_x = qc.clone().requires_grad_(True)
    ref = _poe(chain, ref_x)
    x = qc.clone().requires_grad_(True)
    got = chain.hyper_transform_coeffs(x)
    assert got.shape == ref.shape
    assert _rel(got, ref) < 1e-13
    for cot in (w, None):  # None: out.sum(), every cotangent stride 0
        (g,) = torch.autograd.grad(
            got.sum() if cot is None else (got * cot).sum(), x, retain_graph=True
        )
        (g_ref,) = torch.autograd.grad(
            ref.sum() if cot is None else (ref * cot).sum(), ref_x, retain_graph=True
        )
        assert g_ref.abs().max() > 1e-3
        assert _rel(g, g_ref) < 1e-12


def test_batch_shapes_float32_and_order_zero():
    chain = _chain(5, seed=3, prismatic=(2,), home=True)
    gen = torch.Generator().manual_seed(5)
    qc = torch.randn(4, 2, 3, 5, generator=gen, dtype=F64) * 0.7
    got = chain.hyper_transform_coeffs(qc)
    assert got.shape == (4, 2, 3, 4, 4)
    assert _rel(got, _poe(chain, qc)) < 1e-13
    # float32 against the float64 reference, values and gradients
    x32 = qc.float().requires_grad_(True)
    out32 = chain.hyper_transform_coeffs(x32)
    assert out32.dtype == torch.float32
    assert _rel(out32.double(), _poe(chain, qc)) < 1e-5
    (g32,) = torch.autograd.grad(out32.sum(), x32)
    x = qc.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(_poe(chain, x).sum(), x)
    assert _rel(g32.double(), g) < 1e-4
    # order 0: plain FK
    q0 = qc[:1].clone().requires_grad_(True)
    got0 = chain.hyper_transform_coeffs(q0)
    assert _rel(got0[0], chain.forward_kinematics(qc[0])) < 1e-14
    (g0,) = torch.autograd.grad(got0.pow(2).sum(), q0)
    x0 = qc[0].clone().requires_grad_(True)
    (g0_ref,) = torch.autograd.grad(chain.forward_kinematics(x0).pow(2).sum(), x0)
    assert _rel(g0[0], g0_ref) < 1e-12


def test_hessian_vector_product_matches_double_nested_autograd():
    """create_graph=True: the backward differentiates the twin, so second order is exact."""
    chain = _chain(5, seed=8, prismatic=(1,), home=True)
    gen = torch.Generator().manual_seed(2)
    qc = torch.randn(4, 3000, 5, generator=gen, dtype=F64) * 0.6
    v = torch.randn_like(qc)

    def hvp(f):
        x = qc.clone().requires_grad_(True)
        (g,) = torch.autograd.grad(f(x).pow(2).sum(), x, create_graph=True)
        return torch.autograd.grad((g * v).sum(), x)[0]

    ref = hvp(lambda x: _poe(chain, x))
    assert ref.abs().max() > 1e-3
    assert _rel(hvp(chain.hyper_transform_coeffs), ref) < 1e-10


def test_torch_func_and_compile_take_the_hyper_state_route(monkeypatch):
    """``torch.func`` wrapping and ``torch.compile`` tracing form ``h g`` from the hyper-state
    (the plan's buffers are not traceable): same values and gradients as eager."""
    chain = _chain(4, seed=4, prismatic=(3,), home=True)
    gen = torch.Generator().manual_seed(9)
    qcs = torch.randn(3, 5, 6, 4, generator=gen, dtype=F64) * 0.5

    def loss(x):
        return chain.hyper_transform_coeffs(x).pow(2).sum()

    loop = []
    for i in range(3):
        x = qcs[i].clone().requires_grad_(True)
        loop.append(torch.autograd.grad(loss(x), x)[0])
    assert _rel(torch.func.vmap(torch.func.grad(loss))(qcs), torch.stack(loop)) < 1e-12
    fast = []
    monkeypatch.setattr(screw, "theorem2_frame", lambda *a: fast.append(a) or None)
    torch.func.grad(loss)(qcs[0])
    assert not fast  # the wrapped input did not reach the plan's route
    compiled = torch.compile(loss, backend="aot_eager")
    monkeypatch.undo()
    x = qcs[0].clone().requires_grad_(True)
    v = compiled(x)
    v.backward()
    torch.testing.assert_close(v, loss(qcs[0]), rtol=1e-12, atol=0)
    torch.testing.assert_close(x.grad, loop[0], rtol=1e-12, atol=1e-14)


def test_bad_input_raises():
    chain = _chain(3, seed=1, prismatic=(), home=False)
    with pytest.raises(ValueError, match="must have shape"):
        chain.hyper_transform_coeffs(torch.zeros(3, dtype=F64))
    with pytest.raises(ValueError, match="must have shape"):
        chain.hyper_transform_coeffs(torch.zeros(2, 4, 2, dtype=F64))
    with pytest.raises(TypeError, match="floating"):
        chain.hyper_transform_coeffs(torch.zeros(2, 4, 3, dtype=torch.long))
