"""Edge cases of HyperSE3 and ScrewChain found by probing the public API.

Every value is compared against an independent reference: a plain float64 product of
exponentials written here (closed-form Rodrigues factors) differentiated by nested torch
autograd (:func:`tests._refs.nested_derivatives`), or plain torch arithmetic.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

import torch_hyper as th
from tests._refs import nested_derivatives, skew, to_coeffs
from torch_hyper import table1

F64 = torch.float64
TYPES = ["revolute", "prismatic", "revolute"]


def _poe(axes, points, types, q, home=None):
    """Plain float64 pose prod_k exp(S_k q_k) home (Rodrigues; no torch_hyper code)."""
    g = torch.eye(4, dtype=F64)
    for k, kind in enumerate(types):
        u = axes[k] / axes[k].norm()
        if kind == "revolute":
            w = skew(u)
            r = torch.eye(3, dtype=F64) + torch.sin(q[k]) * w + (1 - torch.cos(q[k])) * (w @ w)
            t = (torch.eye(3, dtype=F64) - r) @ points[k]
        else:
            r, t = torch.eye(3, dtype=F64), u * q[k]
        top = torch.cat([r, t[:, None]], 1)
        g = g @ torch.cat([top, torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=F64)], 0)
    return g if home is None else g @ home


def _ref_h(axes, points, types, qc, home=None):
    """(K+1, 3, 4) top rows of h = g~ g^-1 for q(t) = sum_j qc_j t^j at t = 0."""
    order = qc.shape[0] - 1

    def g_of_t(t):
        q = sum(qc[j] * t**j for j in range(order + 1))
        return _poe(axes, points, types, q, home)

    g = to_coeffs(nested_derivatives(g_of_t, 0.0, order))
    return (g @ torch.linalg.inv(g[0]))[:, :3]


def _geometry(seed=0):
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(3, 3, dtype=F64, generator=gen), torch.randn(3, 3, dtype=F64, generator=gen)


# -- ScrewChain construction -------------------------------------------------------------------


def test_points_are_copied_not_aliased():
    """Editing the caller's points after construction used to move the chain's points (an
    alias) but not its cached constants: theorem2 and poe then disagreed silently."""
    axes, points = _geometry()
    user_points = points.clone()
    chain = th.ScrewChain(axes, user_points, TYPES)
    qc = torch.randn(3, 3, dtype=F64, generator=torch.Generator().manual_seed(1))
    chain.hyper_state_coeffs(qc)  # builds the float64 constants
    user_points.add_(1.0)
    ref = _ref_h(axes, points, TYPES, qc)
    fast = chain.hyper_state_coeffs(qc).coeffs
    poe = chain.hyper_state(th.HyperTensor.from_coeffs(qc), method="poe").coeffs
    assert torch.equal(chain.points, points)
    assert (fast - ref).abs().max() < 1e-12
    assert (poe - ref).abs().max() < 1e-12


def test_huge_axis_is_normalised_not_zeroed():
    """A 1e300-long axis overflowed the norm to inf and became the zero direction."""
    axes, points = _geometry()
    chain = th.ScrewChain(axes * 1e300, points, TYPES)
    unit = axes / torch.linalg.vector_norm(axes, dim=1, keepdim=True)
    assert (chain.axes - unit).abs().max() < 1e-15
    qc = torch.randn(3, 3, dtype=F64, generator=torch.Generator().manual_seed(2))
    ref = _ref_h(axes, points, TYPES, qc)
    assert (chain.hyper_state_coeffs(qc).coeffs - ref).abs().max() < 1e-12


def test_tiny_axis_still_refused():
    axes, points = _geometry()
    with pytest.raises(ValueError, match="axis 0 has zero length"):
        th.ScrewChain(axes * 1e-13, points)


@pytest.mark.parametrize("which", ["axes", "points", "home"])
def test_complex_geometry_refused(which):
    """Complex geometry used to lose its imaginary part with only a UserWarning."""
    axes, points = _geometry()
    kw = {"axes": axes, "points": points, "home": torch.eye(4, dtype=F64)}
    kw[which] = kw[which].to(torch.complex128) * (1 + 1j)
    with pytest.raises(TypeError, match=f"{which} must be real"):
        th.ScrewChain(kw["axes"], kw["points"], home=kw["home"])


@pytest.mark.parametrize("which", ["axes", "points", "home"])
def test_geometry_requiring_grad_refused(which):
    """Geometry requiring grad used to be detached silently (its gradient never arrived)."""
    axes, points = _geometry()
    kw = {"axes": axes, "points": points, "home": torch.eye(4, dtype=F64)}
    kw[which] = kw[which].clone().requires_grad_(True)
    with pytest.raises(ValueError, match=f"{which} requires grad"):
        th.ScrewChain(kw["axes"], kw["points"], home=kw["home"])
    th.ScrewChain(axes, points, home=kw["home"].detach())  # the suggested fix works


def test_non_rigid_home_refused():
    """A scaled home rotation was accepted; the poe route (rigid inverse) then gave h wrong
    by O(1) while theorem2 was right."""
    axes, points = _geometry()
    scaled = torch.diag(torch.tensor([2.0, 2.0, 2.0, 1.0], dtype=F64))
    with pytest.raises(ValueError, match="home must be a rigid transform"):
        th.ScrewChain(axes, points, TYPES, home=scaled)
    with pytest.raises(ValueError, match="home must be a rigid transform"):
        th.ScrewChain(axes, points, TYPES, home=torch.diag(torch.tensor([-1.0, 1, 1, 1])))
    # a rigid home (float32 rounding of a rotation included) is accepted, and both routes
    # agree with the reference
    c, s = math.cos(0.3), math.sin(0.3)
    home = torch.tensor([[c, -s, 0, 0.1], [s, c, 0, 0.2], [0, 0, 1, 0.3], [0, 0, 0, 1]], dtype=F64)
    chain = th.ScrewChain(axes, points, TYPES, home=home.float())
    qc = torch.randn(3, 3, dtype=F64, generator=torch.Generator().manual_seed(3))
    ref = _ref_h(axes, points, TYPES, qc, home.float().double())
    poe = chain.hyper_state(th.HyperTensor.from_coeffs(qc), method="poe").coeffs
    assert (chain.hyper_state_coeffs(qc).coeffs - ref).abs().max() < 1e-12
    assert (poe - ref).abs().max() < 1e-6


# -- ScrewChain inputs -------------------------------------------------------------------------


def test_hyper_state_of_0d_q_names_q():
    """A 0-d hyper q used to be reported as 'qc ... got (3,)' (its coefficient stack)."""
    chain = th.ScrewChain(*_geometry())
    q = th.variable(torch.tensor(0.5, dtype=F64), order=2)
    with pytest.raises(ValueError, match=r"q must have shape \(\.\.\., 3\), got \(\)"):
        chain.hyper_state(q)


@pytest.mark.parametrize("fn", ["hyper_state_coeffs", "hyper_transform_coeffs"])
def test_coeffs_wrong_joint_count_names_whole_shape(fn):
    chain = th.ScrewChain(*_geometry())
    with pytest.raises(ValueError, match=r"qc must have shape \(K\+1, \.\.\., 3\).*\(3, 5, 4\)"):
        getattr(chain, fn)(torch.zeros(3, 5, 4, dtype=F64))


@pytest.mark.parametrize("fn", ["hyper_state_coeffs", "hyper_transform_coeffs"])
def test_coeffs_of_hypertensor_refused(fn):
    """A HyperTensor passed as qc used to fail deep inside with 'copy_ has no rule'."""
    chain = th.ScrewChain(*_geometry())
    q = th.variable(torch.zeros(5, 3, dtype=F64), order=2)
    with pytest.raises(TypeError, match="not a HyperTensor: pass q.coeffs"):
        getattr(chain, fn)(q)
    # the suggested call is right: q(t) = q0 + t has the reference's coefficients
    qc = q.coeffs[:, :1]
    ref = _ref_h(chain.axes, chain.points, ["revolute"] * 3, qc[:, 0])
    assert (chain.hyper_state_coeffs(qc).coeffs[:, 0] - ref).abs().max() < 1e-12


@pytest.mark.parametrize("fn", ["hyper_state_coeffs", "hyper_transform_coeffs"])
def test_empty_coefficient_axis_refused(fn):
    """qc of shape (0, B, n) used to crash (IndexError / ambiguous reshape)."""
    chain = th.ScrewChain(*_geometry())
    with pytest.raises(ValueError, match="with K >= 0, got \\(0, 5, 3\\)"):
        getattr(chain, fn)(torch.zeros(0, 5, 3, dtype=F64))


# -- HyperSE3 ----------------------------------------------------------------------------------


def _state(dtype=F64, order=3, batch=(4,)):
    axes, points = _geometry()
    chain = th.ScrewChain(axes, points, TYPES)
    qc = torch.randn(
        (order + 1,) + batch + (3,), dtype=F64, generator=torch.Generator().manual_seed(7)
    )
    return chain.hyper_state_coeffs(qc.to(dtype)), qc, axes, points


def test_hyperse3_refuses_mismatched_or_integer_tensors():
    """A float32 pose with float64 coeffs used to fail later in .transform (torch's
    'expected scalar type'); integer coeffs were accepted and phi() came out as zeros."""
    st, *_ = _state()
    with pytest.raises(TypeError, match="pose .* must have the dtype and device of coeffs"):
        th.HyperSE3(st.coeffs, st.pose.float())
    with pytest.raises(TypeError, match="coeffs must be a real floating-point tensor"):
        th.HyperSE3(torch.zeros(3, 3, 4, dtype=torch.int64), torch.eye(4, dtype=torch.int64))
    with pytest.raises(TypeError, match="takes tensors, got list"):
        th.HyperSE3([[0.0]], torch.eye(4))
    with pytest.raises(ValueError, match="coeffs must have shape"):
        th.HyperSE3(torch.zeros(0, 4, 3, 4, dtype=F64), torch.zeros(4, 4, 4, dtype=F64))


@pytest.mark.parametrize("attr", ["h", "phi_hat", "a_hat", "transform"])
def test_order_zero_state_hyper_accessors_name_the_order(attr):
    st, *_ = _state(order=0)
    with pytest.raises(ValueError, match=f"HyperSE3.{attr} returns a HyperTensor.*order 0"):
        getattr(st, attr)
    with pytest.raises(ValueError, match="order 0"):
        st.point(torch.zeros(3, dtype=F64))


def test_point_promotes_like_torch():
    """A float64 body point on a float32 state was rounded to float32 silently; torch's
    promotion computes in float64 (as h_f32.double() @ [r; 1])."""
    st32, qc, axes, points = _state(dtype=torch.float32)
    r = torch.tensor([0.123456789012345, -0.3, 0.7], dtype=F64)
    got = st32.point(r)
    assert got.dtype == F64
    ref = (st32.coeffs.double() * torch.cat([r, r.new_ones(1)])).sum(-1)  # plain torch
    assert torch.equal(got.coeffs, ref)
    assert torch.equal(got.coeffs[0], r.expand(4, 3))  # the primal is r exactly
    assert torch.equal(st32.point_derivative(r, 2), ref[2] * 2)


def test_point_refuses_complex_r():
    st, *_ = _state()
    with pytest.raises(TypeError, match="r must be real"):
        st.point(torch.zeros(3, dtype=torch.complex128))


def test_order_index_accepts_numpy_integers():
    """np.int64(2) used to be refused as 'must be an int'; floats and bools still are."""
    st, qc, axes, points = _state(order=2, batch=())
    ref = _ref_h(axes, points, TYPES, qc)
    assert (st.phi(np.int64(2)) - 2 * ref[2][:, :3]).abs().max() < 1e-12
    assert (st.a(np.int32(1)) - ref[1][:, 3]).abs().max() < 1e-12
    for bad in (2.0, True):
        with pytest.raises(TypeError, match="order index j must be an int"):
            st.phi(bad)


# -- table1 ------------------------------------------------------------------------------------


def test_table1_values_refuses_non_scalar_t():
    """A vector t used to crash with an IndexError, a string with torch's 'new(): invalid
    data type'."""
    with pytest.raises(TypeError, match="t must be one real number, got a tensor of shape"):
        table1.table1_values(torch.tensor([1.0, 2.0]), 2)
    with pytest.raises(TypeError, match="t must be one real number, got str"):
        table1.table1_values("1", 2)  # type: ignore[arg-type]
    # a 0-d tensor is one number: the same values as the float
    a = table1.table1_values(torch.tensor(1.0, dtype=F64), 2)
    b = table1.table1_values(1.0, 2)
    assert a == b


def test_format_table1_refuses_missing_orders():
    values = table1.table1_values(1.0, 2)
    with pytest.raises(ValueError, match=r"no entries for orders \[3\]"):
        table1.format_table1(values, {}, 1.0, 3, "float64")


# -- HyperSE3.from_transform on poses it cannot normalise --------------------------------------


def _hyper_pose(dtype=F64, order=4, seed=3):
    """Coefficient stack (K+1, 5, 4, 4) of a rigid motion by nested autograd of plain POE."""
    axes, points = _geometry(seed)
    gen = torch.Generator().manual_seed(seed)
    qcs = torch.randn(5, order + 1, 3, dtype=F64, generator=gen) * 2.0

    def one(qc):
        g_of_t = lambda t: _poe(axes, points, TYPES, sum(qc[j] * t**j for j in range(order + 1)))  # noqa: E731
        return to_coeffs(nested_derivatives(g_of_t, 0.0, order))

    return torch.stack([one(qc) for qc in qcs], 1).to(dtype)


@pytest.mark.parametrize("dtype", [torch.float32, F64])
def test_from_transform_takes_rigid_motions_and_matches_the_general_inverse(dtype):
    """No false refusal, float32 included: h against g~ times the general inverse of g."""
    c = _hyper_pose(dtype)
    state = th.HyperSE3.from_transform(th.HyperTensor.from_coeffs(c))
    c64 = c.double()
    want = (c64 @ torch.linalg.inv(c64[0]))[:, :, :3]
    tol = 1e-9 if dtype == F64 else 2e-3
    torch.testing.assert_close(state.coeffs.double(), want, rtol=tol, atol=tol * want.abs().max())


@pytest.mark.parametrize("scale", [1.01, 2.0])
def test_from_transform_refuses_a_scaled_rotation(scale):
    """A primal rotation block scaled by 1.01 gave an h off the general-inverse value by 2 %:
    the closed-form inverse R^T is not R^-1 there."""
    c = _hyper_pose()
    c[:, 2, :3, :3] *= scale
    with pytest.raises(ValueError, match="not orthonormal"):
        th.HyperSE3.from_transform(th.HyperTensor.from_coeffs(c))


@pytest.mark.parametrize("coeff", [0, 2])
def test_from_transform_refuses_a_wrong_bottom_row(coeff):
    """The bottom rows were ignored (h reads the top rows only): a moving bottom row gave an h
    of another motion without a word."""
    c = _hyper_pose()
    c[coeff, 1, 3, 0] += 0.5
    with pytest.raises(ValueError, match="bottom rows"):
        th.HyperSE3.from_transform(th.HyperTensor.from_coeffs(c))


def test_from_transform_lets_nan_samples_propagate_and_skips_under_grad():
    c = _hyper_pose()
    c[:, 4] = float("nan")
    state = th.HyperSE3.from_transform(th.HyperTensor.from_coeffs(c))
    assert torch.isnan(state.coeffs[:, 4]).all() and torch.isfinite(state.coeffs[:, :4]).all()
    good = _hyper_pose()

    def loss(x):
        return th.HyperSE3.from_transform(th.HyperTensor.from_coeffs(x)).coeffs.square().sum()

    g = torch.func.grad(loss)(good)
    x = good.clone().requires_grad_()
    loss(x).backward()
    torch.testing.assert_close(g, x.grad)


def test_from_transform_check_false_skips_the_check():
    c = _hyper_pose()
    c[:, 2, :3, :3] *= 2.0
    th.HyperSE3.from_transform(th.HyperTensor.from_coeffs(c), check=False)


def test_from_transform_check_of_a_pose_that_requires_grad_does_not_warn():
    # the rigidity check reads values only: float() of a tensor that requires grad warned
    c = torch.zeros(3, 2, 4, 4, dtype=torch.float64)
    c[0] = torch.eye(4, dtype=torch.float64)
    c[1, :, :3, 3] = 1.0
    c.requires_grad_(True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        state = th.HyperSE3.from_transform(th.HyperTensor.from_coeffs(c))
    assert state.coeffs.requires_grad
