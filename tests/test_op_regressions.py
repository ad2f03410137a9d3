"""Regressions for the findings of issue 13 in the tensor layer: torch's value or a clear error.

Each test names the finding; expected values come from torch on plain tensors, nested
``torch.func.jvp`` or closed forms, never from torch_hyper itself.
"""

from __future__ import annotations

import copy
import io
import math

import pytest
import torch

import torch_hyper as th
from torch_hyper.baselines import nested_jvp_derivatives

f64 = torch.float64


def _curve_derivs(f, t0: torch.Tensor, order: int) -> torch.Tensor:
    return torch.stack(nested_jvp_derivatives(f, t0, order), 0)


# ----------------------------------------------------------------- expand adds leading dims
@pytest.mark.parametrize(
    "op",
    [
        lambda v: v.expand(5, 3),
        lambda v: torch.broadcast_to(v, (5, 3)),
        lambda v: v.expand_as(torch.zeros(5, 3, dtype=f64)),
        lambda v: v.expand(2, 5, -1),
    ],
    ids=["expand", "broadcast_to", "expand_as", "expand_minus_one"],
)
def test_expand_with_new_leading_dims_expands_the_logical_tensor(op):
    """Finding: x.expand(5, 3) of a (3,) series of order 4 expanded the coefficient stack."""
    t0 = torch.tensor([1.0, 2.0, 3.0], dtype=f64)
    got = op(th.variable(t0, 4))
    want_primal = op(t0)
    assert got.shape == want_primal.shape
    torch.testing.assert_close(got.primal, want_primal)
    row = got.primal.reshape(-1, 3)[1]  # the issue: [1, 1, 1] (the order axis expanded)
    torch.testing.assert_close(row, torch.tensor([1.0, 2.0, 3.0], dtype=f64))
    want = _curve_derivs(lambda t: op(t0 + t), torch.zeros((), dtype=f64), 4)
    torch.testing.assert_close(got.derivatives(), want)


# ------------------------------------------------------------------------------ norms
def test_matrix_two_norm_raises_instead_of_returning_frobenius():
    """Finding: linalg.norm(A, ord=2) returned the Frobenius norm 2.4495 (torch: 2.2882)."""
    a = th.constant(torch.tensor([[2.0, 1.0], [0.0, 1.0]], dtype=f64), 2)
    with pytest.raises(NotImplementedError, match=r"linalg.norm\(A, ord=2\) of a matrix"):
        torch.linalg.norm(a, ord=2)
    for ord_ in (-2, "nuc", 1, math.inf):
        with pytest.raises(NotImplementedError, match="of a matrix"):
            torch.linalg.norm(a, ord=ord_)
    fro = torch.linalg.norm(a, ord="fro")
    torch.testing.assert_close(fro.primal, torch.tensor(6.0, dtype=f64).sqrt())
    # a vector's 2-norm (ord=2 on a 1-D input) is supported and torch's value
    v = th.variable(torch.tensor([3.0, 4.0], dtype=f64), 2)
    torch.testing.assert_close(torch.linalg.norm(v, ord=2).primal, torch.tensor(5.0, dtype=f64))


def test_norm_honours_dtype():
    """Finding: norm(dtype=...) ignored dtype."""
    x = th.variable(torch.tensor([3.0, 4.0], dtype=torch.float32), 2)
    for call in (
        lambda v: torch.linalg.norm(v, dtype=f64),
        lambda v: torch.linalg.vector_norm(v, dtype=f64),
        lambda v: torch.norm(v, dtype=f64),
    ):
        got = call(x)
        assert got.dtype == f64 == call(x.primal).dtype


def test_norm_at_zero_follows_torch():
    """torch's derivative of a norm at the zero vector is 0 (subgradient): so is the series."""
    x = th.HyperTensor.from_coeffs(torch.tensor([[0.0, 0.0], [1.0, 2.0], [0.5, 0.1]], dtype=f64))
    got = torch.linalg.vector_norm(x)
    want = torch.func.jvp(
        torch.linalg.vector_norm,
        (torch.zeros(2, dtype=f64),),
        (torch.tensor([1.0, 2.0], dtype=f64),),
    )[1]
    torch.testing.assert_close(got.coeff(1), want)
    assert torch.isfinite(got.coeffs).all()


# --------------------------------------------------------------------- bilinear shape rules
def test_inner_of_matrices_has_torch_shape_and_values():
    """Finding: torch.inner of 2-D tensors returned shape (3,) instead of (3, 3)."""
    a0 = torch.randn(3, 4, dtype=f64)
    b0 = torch.randn(3, 4, dtype=f64)
    a = th.variable(a0, 2)
    got = torch.inner(a, b0)
    assert got.shape == (3, 3)
    torch.testing.assert_close(got.primal, torch.inner(a0, b0))
    want = _curve_derivs(lambda t: torch.inner(a0 + t, b0), torch.zeros((), dtype=f64), 2)
    torch.testing.assert_close(got.derivatives(), want)


@pytest.mark.parametrize(
    "op, shapes",
    [
        (torch.dot, ((2, 3), (2, 3))),
        (torch.vdot, ((2, 3), (2, 3))),
        (torch.outer, ((2, 3), (3,))),
        (torch.mv, ((2, 3), (3, 1))),
        (torch.mm, ((2, 3), (3,))),
        (torch.bmm, ((2, 3), (3, 2))),
        (torch.dot, ((3,), (4,))),
    ],
)
def test_products_torch_rejects_raise_like_torch(op, shapes):
    """Finding: dot/vdot/outer/mv on 2-D inputs (rejected by torch) returned something."""
    a0, b0 = (torch.ones(s, dtype=f64) for s in shapes)
    with pytest.raises(RuntimeError) as plain_err:
        op(a0, b0)
    with pytest.raises(RuntimeError) as hyper_err:
        op(th.variable(a0, 2), b0)
    assert str(hyper_err.value) == str(plain_err.value)


def test_rmatmul_is_right_multiplication():
    """Found by the sweep: Tensor.__rmatmul__(x, m) computed x @ m instead of m @ x."""
    x0 = torch.randn(3, 2, dtype=f64)
    m = torch.randn(4, 3, dtype=f64)
    got = torch.Tensor.__rmatmul__(th.variable(x0, 1), m)
    torch.testing.assert_close(got.primal, m @ x0)


# ------------------------------------------------------------------------------- powers
def test_integer_tensor_exponent_of_negative_base_is_torchs_value():
    """Finding: x ** p with a tensor exponent went through exp(p log x): NaN for x < 0."""
    x = th.variable(torch.tensor([-2.0, 0.0, 3.0], dtype=f64), 3)
    p = torch.tensor([2.0, 3.0, 2.0], dtype=f64)
    got = x**p
    torch.testing.assert_close(got.primal, torch.tensor([4.0, 0.0, 9.0], dtype=f64))
    x0 = x.primal
    want = _curve_derivs(lambda t: (x0 + t) ** p, torch.zeros((), dtype=f64), 3)
    torch.testing.assert_close(got.derivatives(), want)
    # the spelling: (-2) ** tensor([2.]) with a hyper exponent
    e = th.variable(torch.tensor([2.0], dtype=f64), 2)
    torch.testing.assert_close((-2) ** e.primal, torch.tensor([4.0], dtype=f64))
    torch.testing.assert_close(((-2) ** e).primal, torch.tensor([4.0], dtype=f64))


def test_non_integer_exponent_of_negative_base_is_nan_like_torch():
    x = th.variable(torch.tensor([-2.0], dtype=f64), 2)
    assert torch.isnan(torch.pow(x.primal, torch.tensor([0.5], dtype=f64))).all()
    assert torch.isnan((x ** torch.tensor([0.5], dtype=f64)).coeffs).all()
    assert torch.isnan((x**0.5).coeffs).all()


def test_float_power_computes_in_double():
    x = th.variable(torch.tensor([1.5, 2.0], dtype=torch.float32), 2)
    got = torch.float_power(x, 2)
    assert got.dtype == torch.float_power(x.primal, 2).dtype == f64


# --------------------------------------------------------------------------- NaN handling
def test_selections_propagate_nan_like_torch():
    """Finding: relu/clamp/maximum/minimum of NaN gave finite values; fmax(0, nan) gave NaN."""
    nan = torch.tensor([math.nan, 1.0, -1.0], dtype=f64)
    x = th.variable(nan, 2)
    zero = torch.zeros(3, dtype=f64)
    cases = {
        "relu": (torch.relu(x), torch.relu(nan)),
        "clamp": (torch.clamp(x, 0.0, 0.5), torch.clamp(nan, 0.0, 0.5)),
        "maximum": (torch.maximum(x, zero), torch.maximum(nan, zero)),
        "minimum": (torch.minimum(zero, x), torch.minimum(zero, nan)),
        "fmax": (torch.fmax(zero, x), torch.fmax(zero, nan)),
        "fmin": (torch.fmin(x, zero), torch.fmin(nan, zero)),
    }
    for name, (got, want) in cases.items():
        torch.testing.assert_close(got.primal, want, equal_nan=True, msg=name)
    torch.testing.assert_close(torch.fmax(zero, x).primal[0], torch.tensor(0.0, dtype=f64))


# ------------------------------------------------------------------------ stable kernels
@pytest.mark.parametrize("dtype, big", [(torch.float32, 100.0), (torch.float64, 800.0)])
def test_tanh_and_sigmoid_do_not_overflow(dtype, big):
    """Finding: tanh as sinh/cosh is NaN for |x| > ~89 (f32) / ~710 (f64); sigmoid NaN too."""
    t0 = torch.tensor([-big, -5.0, 0.3, big], dtype=dtype)
    x = th.variable(t0, 4)
    for f in (torch.tanh, torch.sigmoid):
        got = f(x)
        assert torch.isfinite(got.coeffs).all(), f
        torch.testing.assert_close(got.primal, f(t0))
        want = _curve_derivs(lambda t, f=f: f(t0 + t), torch.zeros((), dtype=dtype), 4)
        torch.testing.assert_close(got.derivatives(), want, rtol=1e-4, atol=1e-5)


def test_derivative_of_any_order():
    """Finding: derivative(j) raised OverflowError for j >= 21 (math.factorial(j) * tensor)."""
    x = th.variable(torch.tensor(0.5, dtype=f64), 25)
    y = x**25  # d^25/dt^25 t^25 = 25!
    torch.testing.assert_close(y.derivative(25), torch.tensor(float(math.factorial(25)), dtype=f64))
    torch.testing.assert_close(y.derivatives()[25], y.derivative(25))
    e = math.exp(0.5)  # every derivative of exp(t) at 0.5
    for dtype, order in [(f64, 64), (torch.float32, 30)]:
        z = th.variable(torch.tensor(0.5, dtype=dtype), order).exp()
        for j in (21, order):
            torch.testing.assert_close(
                z.derivative(j), torch.tensor(e, dtype=dtype), rtol=1e-5, atol=0
            )
        torch.testing.assert_close(
            z.derivatives(), torch.full((order + 1,), e, dtype=dtype), rtol=1e-5, atol=0
        )
    # float32: 36! overflows the dtype, the derivative 36! * 1e-30 = 3.7e11 does not
    c = torch.zeros(37, dtype=torch.float32)
    c[36] = 1e-30
    want32 = (c[36].double() * float(math.factorial(36))).float()
    x36 = th.HyperTensor.from_coeffs(c)
    torch.testing.assert_close(x36.derivative(36), want32)
    torch.testing.assert_close(x36.derivatives()[36], want32)


# ------------------------------------------------------------------------- construction
@pytest.mark.parametrize("make", [th.variable, th.constant])
def test_complex_input_raises(make):
    """Finding: variable/constant dropped the imaginary part of complex input."""
    with pytest.raises(TypeError, match="complex"):
        make(torch.tensor([1 + 2j]), 2)
    with pytest.raises(TypeError, match="complex"):
        make(1 + 2j, 2)


def test_integer_tensor_input_raises_naming_the_fix():
    with pytest.raises(TypeError, match=r"floating tensor, got torch.int64.*x.double\(\)"):
        th.variable(torch.tensor([1, 2]), 2)


def test_variable_of_a_tensor_made_under_lift():
    """Finding: th.variable(...) on a tensor made inside `with lift(K)` failed."""
    with th.lift(3):
        t0 = torch.zeros(2, dtype=f64) + 0.5
        x = th.variable(t0, 3)
    torch.testing.assert_close(x.coeffs[:2], torch.tensor([[0.5, 0.5], [1.0, 1.0]], dtype=f64))
    with pytest.raises(TypeError, match="already a HyperTensor with nonzero higher"):
        th.variable(x, 3)


# ----------------------------------------------------------------------------------- out=
def test_cat_out_writes_a_hyper_buffer_or_raises():
    """Finding: torch.cat(..., out=buf) left buf unwritten."""
    a = th.variable(torch.tensor([1.0, 2.0], dtype=f64), 2)
    buf = th.constant(torch.zeros(4, dtype=f64), 2)
    res = torch.cat([a, a], out=buf)
    assert res is buf
    torch.testing.assert_close(buf.primal, torch.tensor([1.0, 2.0, 1.0, 2.0], dtype=f64))
    torch.testing.assert_close(buf.coeff(1), torch.ones(4, dtype=f64))
    with pytest.raises(NotImplementedError, match="out=buf"):
        torch.cat([a, a], out=torch.zeros(4, dtype=f64))


def test_out_argument_of_other_ops_raises():
    a = th.variable(torch.tensor([1.0, 2.0], dtype=f64), 2)
    with pytest.raises(NotImplementedError, match="out="):
        torch.stack([a, a], out=th.constant(torch.zeros(2, 2, dtype=f64), 2))
    with pytest.raises(NotImplementedError, match="out="):
        torch.sum(a, 0, out=th.constant(torch.zeros((), dtype=f64), 2))


# ------------------------------------------------------------------ spellings that failed
@pytest.mark.parametrize(
    "name, op",
    [
        ("flip(dims=)", lambda v: torch.flip(v, dims=[0])),
        ("permute(dims=)", lambda v: v.permute(dims=(1, 0))),
        ("sum(dim=())", lambda v: v.sum(dim=())),
        ("repeat adds dims", lambda v: v.repeat(2, 1, 1)),
        ("transpose(dim0=, dim1=)", lambda v: v.transpose(dim0=0, dim1=1)),
        ("narrow(dim=)", lambda v: v.narrow(dim=1, start=0, length=2)),
        ("squeeze(dim=tuple)", lambda v: v.unsqueeze(0).squeeze((0,))),
        ("movedim", lambda v: torch.movedim(v, 0, -1)),
    ],
)
def test_valid_spellings_work(name, op):
    """Finding: unclear errors for torch.flip(x, dims=[0]), x.permute(dims=...), sum(dim=()),
    x.repeat(2, 1) adding dims (pk's pos_rot_to_matrix under lift)."""
    t0 = torch.randn(2, 3, dtype=f64)
    got = op(th.variable(t0, 2))
    torch.testing.assert_close(got.primal, op(t0), msg=name)
    want = _curve_derivs(lambda t: op(t0 + t * t0), torch.zeros((), dtype=f64), 2)
    x = th.HyperTensor.from_coeffs(torch.stack([t0, t0, torch.zeros_like(t0)]))
    torch.testing.assert_close(op(x).derivatives(), want, msg=name)


def test_pk_pos_rot_to_matrix_and_transform_points_eps_under_lift():
    """Finding: pk's pos_rot_to_matrix (repeat adding dims) and transform_points(..., eps=)
    (AttributeError: _coeffs) failed under lift."""
    pk = pytest.importorskip("pytorch_kinematics")

    def f(q):
        pos = torch.stack([q, q * q, q * 0 + 1], -1)
        rot = torch.stack([torch.cos(q), q * 0, q * 0, torch.sin(q)], -1)
        m = pk.transforms.pos_rot_to_matrix(pos, rot)
        tf = pk.Transform3d(matrix=m, dtype=f64)
        return tf.transform_points(torch.ones(4, 3, dtype=f64) * 0.5, eps=1e-9)

    t0 = torch.tensor([0.3, -0.2], dtype=f64)
    with th.lift(3):
        got = f(th.variable(t0, 3))
    want = _curve_derivs(f, t0, 3)
    torch.testing.assert_close(got.derivatives(), want)


# --------------------------------------------------------------- Python protocol support
def test_torch_load_with_default_weights_only():
    """Finding: torch.load with the default weights_only=True needed add_safe_globals."""
    x = th.variable(torch.tensor([0.1, 0.2], dtype=f64), 3)
    buf = io.BytesIO()
    torch.save({"x": x}, buf)
    buf.seek(0)
    y = torch.load(buf)["x"]
    assert isinstance(y, th.HyperTensor)
    torch.testing.assert_close(y.coeffs, x.coeffs)


def test_deepcopy_and_format():
    """Finding: copy.deepcopy and f"{x}" raised."""
    x = th.variable(torch.tensor([0.1, 0.2], dtype=f64), 2)
    y = copy.deepcopy(x)
    assert isinstance(y, th.HyperTensor) and y.coeffs.data_ptr() != x.coeffs.data_ptr()
    torch.testing.assert_close(y.coeffs, x.coeffs)
    assert f"{x}" == repr(x) and "order=2" in f"{x}"
    with pytest.raises(TypeError, match="format x.primal"):
        f"{x:.3f}"


def test_unsupported_op_names_the_op():
    x = th.variable(torch.tensor([0.1, 0.2], dtype=f64), 2)
    with pytest.raises(NotImplementedError, match=r"torch\.Tensor\.cuda.*no hypercomplex rule"):
        x.cuda()
