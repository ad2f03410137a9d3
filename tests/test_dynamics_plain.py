"""The dedicated plain kernel (``dynamics/_plain.py``) behind ``inverse_dynamics(q, qd, qdd)``.

References: Pinocchio's ``rnea`` and the hyper (series) kernel ``_rnea.rnea_coeffs``, a
different formulation (6x6-free series RNEA in the URDF's own frames), at order 2 and as the
zeroth coefficient at order 3; torch's ``gradcheck`` (finite differences) for the gradient.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import torch_hyper as th
from torch_hyper import dynamics as D
from torch_hyper.dynamics import _plain, _rnea

from .test_dynamics import IIWA, PinModel, random_tree, tree_urdf


def _model(which: str, dtype=torch.float64, **kw):
    if which == "iiwa7":
        return D.from_urdf(IIWA, dtype=dtype, **kw), IIWA, True
    desc = random_tree(11)
    if which == "prismatic_root":  # the branch code path with a prismatic joint on the base
        desc["joints"][0]["type"] = "prismatic"
    text = tree_urdf(desc)
    return D.from_urdf(text, dtype=dtype, **kw), text, False


def _states(model, b, dtype, seed):
    gen = torch.Generator().manual_seed(seed)
    return [torch.randn(b, model.dof, generator=gen, dtype=torch.float64).to(dtype) for _ in "qva"]


@pytest.mark.parametrize("which", ["iiwa7", "random_tree", "prismatic_root"])
def test_plain_matches_pinocchio(which):
    model, urdf, from_file = _model(which)
    ref = PinModel(urdf, model.joint_names, from_file=from_file)
    q, v, a = _states(model, 8, torch.float64, 1)
    tau = model.inverse_dynamics(q, v, a)
    assert tau.shape == (8, model.dof) and tau.dtype == torch.float64
    for b in range(8):
        tau_ref = ref.rnea(q[b].numpy(), v[b].numpy(), a[b].numpy())
        scale = 1.0 + np.abs(tau_ref).max()
        np.testing.assert_allclose(tau[b].numpy(), tau_ref, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("which", ["iiwa7", "random_tree", "prismatic_root"])
def test_plain_matches_series_kernel(which, dtype):
    model, _, _ = _model(which, dtype=dtype)
    q, v, a = _states(model, 16, dtype, 2)
    tau = model.inverse_dynamics(q, v, a)
    assert tau.dtype == dtype
    cst = model._consts(torch.device("cpu"))
    tol = 1e-12 if dtype == torch.float64 else 2e-5
    for gravity in (True, False):
        # order 2: the series kernel itself (inverse_dynamics_coeffs routes order 2 to _plain)
        series = _rnea.rnea_coeffs(torch.stack([q, v, 0.5 * a]), cst, gravity=gravity)[0]
        plain = model.inverse_dynamics_coeffs(torch.stack([q, v, 0.5 * a]), gravity=gravity)[0]
        scale = 1.0 + series.abs().max().item()
        np.testing.assert_allclose(plain.numpy(), series.numpy(), rtol=0, atol=tol * scale)
    # order 3 (a hyper q): the zeroth torque coefficient is the plain torque
    j = torch.randn(q.shape, dtype=torch.float64).to(dtype)
    hyper = model.inverse_dynamics(th.HyperTensor.from_derivatives(torch.stack([q, v, a, j])))
    scale = 1.0 + tau.abs().max().item()
    np.testing.assert_allclose(tau.numpy(), hyper.derivative(0).numpy(), rtol=0, atol=tol * scale)


def test_plain_chunks_batch_shapes_damping_armature(monkeypatch):
    text = tree_urdf(random_tree(11)).replace("<limit", '<dynamics damping="0.7"/><limit')
    model = D.from_urdf(text, damping=True, armature=[0.1, 0.2, 0.3, 0.4, 0.5])
    assert bool((model.damping == 0.7).all())
    q, v, a = (x.reshape(3, 3, model.dof) for x in _states(model, 9, torch.float64, 3))
    whole = model.inverse_dynamics(q, v, a)
    # damping and armature terms: the series kernel adds them itself
    cst = model._consts(torch.device("cpu"))
    qc = torch.stack([q, v, 0.5 * a]).reshape(3, 9, model.dof)
    ref = _rnea.rnea_coeffs(qc, cst)[0].reshape(3, 3, model.dof)
    np.testing.assert_allclose(whole.numpy(), ref.numpy(), rtol=0, atol=1e-11)
    monkeypatch.setattr(_plain, "CHUNK", 4)  # several chunks, the last one partial
    chunked = model.inverse_dynamics(q, v, a)
    assert chunked.shape == (3, 3, model.dof)
    np.testing.assert_allclose(chunked.numpy(), whole.numpy(), rtol=0, atol=1e-12)
    # broadcasting: one q for many velocity / acceleration samples
    out = model.inverse_dynamics(q[0, 0], v, a)
    ref = model.inverse_dynamics(q[0, 0].expand_as(v), v, a)
    np.testing.assert_allclose(out.numpy(), ref.numpy(), rtol=0, atol=1e-12)
    empty = model.inverse_dynamics(q[:0, 0], v[:0, 0], a[:0, 0])
    assert empty.shape == (0, model.dof)


@pytest.mark.parametrize("which", ["random_tree", "prismatic_root"])
def test_plain_gradcheck(which):
    model, _, _ = _model(which)
    q, v, a = (x.requires_grad_() for x in _states(model, 3, torch.float64, 4))
    assert torch.autograd.gradcheck(
        lambda q, v, a: model.inverse_dynamics(q, v, a), (q, v, a), eps=1e-6, atol=1e-6
    )


def test_plain_rejects_bad_input():
    model, _, _ = _model("iiwa7")
    q = torch.zeros(2, 7, dtype=torch.float64)
    with pytest.raises(ValueError, match="joint values"):
        model.inverse_dynamics(q[:, :6], q[:, :6], q[:, :6])
    with pytest.raises(TypeError, match="dtype"):
        model.inverse_dynamics(q.float(), q.float(), q.float())
