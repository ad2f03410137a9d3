"""ScrewChain: Theorem 2 (eq. (48)) vs the plain POE route vs nested jvp of an independent FK."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import torch_hyper as th
from tests._refs import nested_jvp_derivatives
from torch_hyper import _chain
from torch_hyper._chain import ScrewChain
from torch_hyper._se3 import HyperSE3
from torch_hyper.robots._paper import iiwa7_paper, paper_trajectory

torch.set_default_dtype(torch.float64)

BATCH_SHAPES = [(), (1,), (3, 1, 2)]


def _random_chain(n, seed, prismatic_prob=0.3):
    g = torch.Generator().manual_seed(seed)
    axes = torch.randn(n, 3, generator=g) * 2.0  # deliberately not unit length
    points = torch.randn(n, 3, generator=g)
    types = [
        "prismatic" if torch.rand((), generator=g) < prismatic_prob else "revolute"
        for _ in range(n)
    ]
    return ScrewChain(axes, points, types), axes, points, types


def _reference_fk(q, axes, points, types):
    """Plain POE with torch.linalg.matrix_exp of the 4x4 twists (independent of _chain).

    Args:
        q: (..., n). Returns (..., 4, 4).
    """
    g = torch.eye(4).expand(q.shape[:-1] + (4, 4))
    for k, kind in enumerate(types):
        u = axes[k] / axes[k].norm()
        x = torch.zeros(4, 4)
        if kind == "revolute":
            x[:3, :3] = torch.tensor([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
            x[:3, 3] = torch.linalg.cross(points[k], u, dim=0)  # u0 = p x u, eq. (50)
        else:
            x[:3, 3] = u
        g = g @ torch.linalg.matrix_exp(q[..., k, None, None] * x)
    return g


def _rel(a, b):
    return ((a - b).abs().max() / (1.0 + b.abs().max())).item()


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 8),
    order=st.integers(1, 6),
    shape=st.sampled_from(BATCH_SHAPES),
    seed=st.integers(0, 2**31 - 1),
)
def test_theorem2_agrees_with_plain_poe(n, order, shape, seed):
    """Both routes to h (eq. (48) vs eq. (52) then eq. (39)) agree to 1e-10 relative."""
    chain, *_ = _random_chain(n, seed)
    gen = torch.Generator().manual_seed(seed + 1)
    q = th.HyperTensor.from_coeffs(torch.randn((order + 1,) + shape + (n,), generator=gen))
    fast = chain.hyper_state(q)
    ref = chain.hyper_state(q, method="poe")
    assert isinstance(fast, HyperSE3) and fast.shape == shape and fast.order == order
    assert _rel(fast.pose, ref.pose) < 1e-12
    for j in range(1, order + 1):
        assert _rel(fast.phi(j), ref.phi(j)) < 1e-10
        assert _rel(fast.a(j), ref.a(j)) < 1e-10
    assert fast.h.shape == shape + (4, 4)
    assert torch.allclose(
        fast.h.coeffs, ref.h.coeffs, rtol=1e-10, atol=1e-10 * (1 + ref.h.coeffs.abs().max())
    )


@pytest.mark.parametrize("order", [1, 2, 3, 4])
@pytest.mark.parametrize("method", ["theorem2", "poe"])
def test_against_nested_jvp_of_plain_fk(order, method):
    """Phi_j, a_j along q(t) against nested torch.func.jvp of an independent matrix_exp FK."""
    chain, axes, points, types = _random_chain(6, seed=123, prismatic_prob=0.4)
    gen = torch.Generator().manual_seed(7)
    amp, freq, lin = (torch.randn(5, 6, generator=gen) for _ in range(3))
    t0 = torch.linspace(-1.0, 1.0, 5)

    def traj(t):
        return amp * torch.sin(freq * t[:, None]) + lin * t[:, None]

    q_d = nested_jvp_derivatives(traj, t0, order)
    g_d = nested_jvp_derivatives(lambda t: _reference_fk(traj(t), axes, points, types), t0, order)
    q = th.HyperTensor.from_derivatives(torch.stack(q_d))
    state = chain.hyper_state(q, method=method)
    rot, r = g_d[0][..., :3, :3], g_d[0][..., :3, 3]
    assert _rel(state.pose, g_d[0]) < 1e-13
    for j in range(1, order + 1):
        phi = g_d[j][..., :3, :3] @ rot.mT
        a = g_d[j][..., :3, 3] - (phi @ r.unsqueeze(-1)).squeeze(-1)
        assert _rel(state.phi(j), phi) < 1e-11
        assert _rel(state.a(j), a) < 1e-11


def test_chunked_kernel_matches_single_block():
    """Chunks with a short last one (stale lanes are reused) give the same numbers."""
    chain, axes, points, types = _random_chain(5, seed=9)
    gen = torch.Generator().manual_seed(1)
    qc = torch.randn(5, 23, 5, generator=gen)
    ref = chain.hyper_state(th.HyperTensor.from_coeffs(qc), method="poe")
    for chunk in (1, 4, 7, 23, 64):
        hc, top = _chain.theorem2_coeffs(
            qc,
            axes / axes.norm(dim=1, keepdim=True),
            points,
            [t == "revolute" for t in types],
            chunk=chunk,
        )
        assert _rel(hc, ref.coeffs) < 1e-12
        assert _rel(top, ref.pose[:, :3]) < 1e-13


def test_recursive_relations_by_autograd():
    """eq. (5): Phi_j = dPhi_(j-1)/dt + Phi_(j-1) Phi_1, a_j = da_(j-1)/dt + Phi_(j-1) a_1.

    The time derivative comes from reverse-mode autograd through the order j-1 hyper-state as a
    function of t (the differentiable twin of the fast kernel); the left side from order j.
    """
    chain = iiwa7_paper()
    t0 = torch.tensor(0.9)
    top = 4
    full = chain.hyper_state(paper_trajectory(t0, top))
    for j in range(2, top + 1):

        def lower(t, jm=j - 1):
            s = chain.hyper_state_coeffs(paper_trajectory(t, jm).coeffs)
            return torch.cat([s.phi(jm).flatten(), s.a(jm)])

        d = torch.autograd.functional.jacobian(lower, t0)
        dphi, da = d[:9].reshape(3, 3), d[9:]
        prev = chain.hyper_state(paper_trajectory(t0, j - 1))
        phi_rhs = dphi + prev.phi(j - 1) @ full.phi(1)
        a_rhs = da + prev.phi(j - 1) @ full.a(1)
        assert _rel(full.phi(j), phi_rhs) < 1e-12
        assert _rel(full.a(j), a_rhs) < 1e-12


def test_gradients_of_fast_path_match_plain_route():
    """Reverse mode through Theorem 2 equals reverse mode through the HyperTensor POE."""
    chain, *_ = _random_chain(4, seed=3)
    gen = torch.Generator().manual_seed(2)
    qc = torch.randn(4, 2, 4, generator=gen)
    w = torch.randn(4, 2, 3, 4, generator=gen)
    grads = []
    for method in ("theorem2", "poe"):
        x = qc.clone().requires_grad_()
        state = chain.hyper_state(th.HyperTensor.from_coeffs(x), method=method)
        (state.coeffs * w).sum().backward()
        grads.append(x.grad)
    assert _rel(grads[0], grads[1]) < 1e-11


def test_forward_ad_through_fast_path():
    chain = iiwa7_paper()
    t0 = torch.tensor(0.3)

    def phi1(t):
        return chain.hyper_state_coeffs(paper_trajectory(t, 1).coeffs).phi(1)

    _, tangent = torch.func.jvp(phi1, (t0,), (torch.ones_like(t0),))
    s = chain.hyper_state(paper_trajectory(t0, 2))
    assert _rel(tangent, s.phi(2) - s.phi(1) @ s.phi(1)) < 1e-12


def test_forward_kinematics_and_home_pose():
    chain, axes, points, types = _random_chain(7, seed=4)
    q = torch.randn(3, 7)
    assert _rel(chain.forward_kinematics(q), _reference_fk(q, axes, points, types)) < 1e-13
    home = torch.eye(4)
    home[:3, 3] = torch.tensor([0.1, -0.2, 0.3])
    homed = ScrewChain(axes, points, types, home=home)
    qh = th.HyperTensor.from_coeffs(torch.randn(4, 3, 7))
    a, b = chain.hyper_state(qh), homed.hyper_state(qh)
    assert _rel(b.pose, a.pose @ home) < 1e-13
    assert _rel(b.coeffs, a.coeffs) < 1e-13  # h does not depend on the home pose
    c = homed.hyper_state(qh, method="poe")
    assert _rel(b.coeffs, c.coeffs) < 1e-12 and _rel(b.pose, c.pose) < 1e-13


def test_float32_accuracy_on_paper_chain():
    """float32 vs float64, order 4, paper chain over a period of the trajectory.

    Error measure: max over 64 samples of max|X32 - X64| / max|X64| per order j (X = Phi_j or
    a_j). Measured (joint coefficients rounded once to float32, everything else in float32):
    at most 2.6e-7 for Phi_j and 3.6e-7 for a_j (j = 1..4), about 3 float32 ulps; at
    t = 0.7 pi at most 1.6e-7. Asserted below 2e-6 (about 17 ulps).
    """
    t = torch.linspace(0.0, math.pi, 64)
    chain = iiwa7_paper()
    s64 = chain.hyper_state(paper_trajectory(t, 4, torch.float64))
    s32 = chain.hyper_state(paper_trajectory(t, 4, torch.float32))
    assert s32.phi(4).dtype == torch.float32
    for j in range(1, 5):
        for x32, x64 in ((s32.phi(j), s64.phi(j)), (s32.a(j), s64.a(j))):
            err = (x32.double() - x64).abs().max() / x64.abs().max()
            assert err < 2e-6, (j, err.item())


def test_axes_are_normalised_and_screws():
    axes = torch.tensor([[0.0, 0.0, 2.0], [0.0, 3.0, 0.0]])
    points = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    chain = ScrewChain(axes, points, ["revolute", "prismatic"])
    assert torch.allclose(chain.axes.norm(dim=1), torch.ones(2))
    s = chain.screws()
    assert torch.allclose(s[0], torch.tensor([0.0, 0, 1, 0, -1, 0]))  # u0 = p x u
    assert torch.allclose(s[1], torch.tensor([0.0, 0, 0, 0, 1, 0]))
    assert chain.dof == 2 and chain.joint_types == ("revolute", "prismatic")


def test_validation():
    good = torch.eye(3)
    with pytest.raises(ValueError):
        ScrewChain(torch.zeros(3, 2), torch.zeros(3, 2))
    with pytest.raises(ValueError):
        ScrewChain(good, torch.zeros(2, 3))
    with pytest.raises(ValueError):
        ScrewChain(torch.zeros(0, 3), torch.zeros(0, 3))
    with pytest.raises(ValueError, match="zero length"):
        ScrewChain(torch.tensor([[0.0, 0, 1], [0, 0, 0]]), torch.zeros(2, 3))
    with pytest.raises(ValueError):
        ScrewChain(good, torch.full((3, 3), float("nan")))
    with pytest.raises(ValueError, match="unknown joint type"):
        ScrewChain(good, good, ["revolute", "helical", "revolute"])
    with pytest.raises(ValueError):
        ScrewChain(good, good, ["revolute"])
    with pytest.raises(TypeError):
        ScrewChain(good, good, "revolute")
    with pytest.raises(ValueError):
        ScrewChain(good, good, home=torch.zeros(4, 4))
    chain = ScrewChain(good, good)
    with pytest.raises(TypeError):
        chain.hyper_state(torch.zeros(3))  # plain tensor: no derivatives to propagate
    with pytest.raises(ValueError):
        chain.hyper_state(th.variable(torch.zeros(4), 2))
    with pytest.raises(ValueError, match="unknown method"):
        chain.hyper_state(th.variable(torch.zeros(3), 2), method="magic")
    with pytest.raises(TypeError):
        chain.forward_kinematics(th.variable(torch.zeros(3), 2))


def test_public_exports():
    import torch_hyper.robots

    assert th.ScrewChain is ScrewChain
    assert th.HyperSE3 is HyperSE3
    assert torch_hyper.robots.iiwa7_paper is iiwa7_paper


def test_from_pk_matches_pytorch_kinematics_fk():
    """ScrewChain.from_pk: its plain POE equals pytorch-kinematics' own FK of the same chain."""
    from torch_hyper.robots import iiwa7

    robot = iiwa7()
    chain = ScrewChain.from_pk(robot.chain)
    assert chain.dof == 7
    q = torch.randn(4, 7, generator=torch.Generator().manual_seed(0))
    pk_pose = robot.chain.forward_kinematics(q).get_matrix()
    assert _rel(chain.forward_kinematics(q), pk_pose) < 1e-12
