"""Op semantics against torch: dims, views, dtype promotion, primals, complex, out=, crashes.

Each test names a tester's finding. Primals, dtypes, shapes and errors are compared with torch's
own op on plain tensors; higher coefficients with nested ``torch.func.jvp`` of the plain function
along the series (``_ref``) or a closed form, never with torch_hyper's own output.
"""

from __future__ import annotations

import math

import pytest
import torch

import torch_hyper as th
from torch_hyper import HyperTensor as H
from torch_hyper.baselines import nested_jvp_derivatives

f32, f64 = torch.float32, torch.float64


def _ref(f, stacks: list[torch.Tensor], order: int) -> torch.Tensor:
    """Taylor coefficients at s = 0 of ``f(x(s))``, ``x(s) = sum_j c_j s^j`` for each stack."""

    def g(s):
        return f(*[c[0] + sum(c[j] * s**j for j in range(1, order + 1)) for c in stacks])

    d = nested_jvp_derivatives(g, torch.zeros((), dtype=f64), order)
    return torch.stack([d[j] / math.factorial(j) for j in range(order + 1)])


def _raises_like(f, plain_args, hyper_args):
    """``f`` raises the same exception type on the hyper operands as torch on the plain ones."""
    with pytest.raises(Exception) as want:
        f(*plain_args)
    with pytest.raises(want.type):
        f(*hyper_args)


# ------------------------------------------------------------------------- 1. dims in range
_DIM_OPS = {
    "cat": lambda x, d: torch.cat([x, x], dim=d),
    "stack": lambda x, d: torch.stack([x, x], dim=d),
    "transpose": lambda x, d: x.transpose(0, d),
    "swapaxes": lambda x, d: x.swapaxes(d, 0),
    "unsqueeze": lambda x, d: x.unsqueeze(d),
    "squeeze": lambda x, d: x.squeeze(d),
    "split": lambda x, d: x.split(1, d),
    "chunk": lambda x, d: x.chunk(1, d),
    "flip": lambda x, d: x.flip(d),
    "movedim": lambda x, d: x.movedim(0, d),
    "permute": lambda x, d: x.permute(*([d] + list(range(1, x.ndim)))),
    "sum": lambda x, d: x.sum(d),
    "mean": lambda x, d: x.mean([d]),
    "norm": lambda x, d: torch.linalg.vector_norm(x, dim=d),
    "narrow": lambda x, d: x.narrow(d, 0, 1),
    "select": lambda x, d: x.select(d, 0),
    "unbind": lambda x, d: x.unbind(d),
    "roll": lambda x, d: x.roll(1, d),
}


def _outcome(f, x, d):
    try:
        r = f(x, d)
    except Exception as e:  # noqa: BLE001 -- the exception type is what is compared
        return type(e).__name__
    rs = r if isinstance(r, (tuple, list)) else (r,)
    return tuple(tuple(t.shape) for t in rs)


@pytest.mark.parametrize("name", sorted(_DIM_OPS))
@pytest.mark.parametrize("shape", [(), (3,), (2, 3)], ids=str)
def test_dims_out_of_range_raise_like_torch(name, shape):
    """Finding: torch.cat(dim=2) of (2,3) series gave (4,3); 0-d cat, sum(dim=1) of a 0-d
    series, 0-d transpose/movedim/permute did not follow torch either."""
    f = _DIM_OPS[name]
    p = torch.ones(shape, dtype=f64)
    h = th.variable(p, 2)
    for d in range(-len(shape) - 2, len(shape) + 2):
        assert _outcome(f, h, d) == _outcome(f, p, d), (name, shape, d)


def test_cat_errors_are_torchs():
    a = th.variable(torch.zeros(2, 3, dtype=f64), 2)
    with pytest.raises(IndexError, match="Dimension out of range"):
        torch.cat([a, a], dim=2)
    s = th.variable(torch.tensor(1.0, dtype=f64), 2)
    with pytest.raises(RuntimeError, match="zero-dimensional tensor"):
        torch.cat([s, s])
    torch.testing.assert_close(torch.cat([a, a], dim=-1).primal, torch.zeros(2, 6, dtype=f64))


# ---------------------------------------------------------------------------------- 2. view
def test_view_as_dtype_raises():
    """Finding: x.view(torch.int64) silently ignored the dtype."""
    x = th.variable(torch.tensor([1.0, 2.0], dtype=f64), 2)
    with pytest.raises(NotImplementedError, match=r"view\(torch.int64\)"):
        x.view(torch.int64)
    with pytest.raises(NotImplementedError, match="view"):
        x.view(dtype=torch.int32)


def test_view_of_non_contiguous_raises_like_torch():
    """Finding: a.t().view(-1) copied where torch raises, so a later in-place write was lost."""
    p = torch.arange(6.0, dtype=f64).reshape(2, 3)
    a = th.variable(p, 2)
    _raises_like(lambda x: x.t().view(-1), (p,), (a,))
    _raises_like(lambda x: x.t().view_as(torch.zeros(6)), (p,), (a,))
    w = a.view(-1)  # contiguous: a view, writes reach the original
    w.mul_(0)
    assert a.primal.count_nonzero() == 0 and a.coeffs.count_nonzero() == 0
    assert a.view(3, 2).shape == p.view(3, 2).shape


# -------------------------------------------------------------------- 3. integer operands
U8 = torch.tensor([1, 2], dtype=torch.uint8)
I8 = torch.tensor([100, -100], dtype=torch.int8)


@pytest.mark.parametrize(
    "op",
    [
        lambda x, u: x - u,
        lambda x, u: u - x,
        lambda x, u: torch.rsub(u, x),
        lambda x, u: torch.rsub(x, u, alpha=3),
        lambda x, u: torch.add(x, u, alpha=200),
        lambda x, u: torch.sub(x, u, alpha=200),
        lambda x, u: torch.add(u, x, alpha=200),
        lambda x, u: torch.sub(u, x, alpha=3),
    ],
    ids=[
        "sub",
        "rsub_dunder",
        "rsub",
        "rsub_alpha",
        "add_alpha",
        "sub_alpha",
        "add_alpha_plain_first",
        "sub_alpha_plain_first",
    ],
)
@pytest.mark.parametrize("u", [U8, I8], ids=["uint8", "int8"])
def test_integer_operands_promote_before_negation_and_alpha(op, u):
    """Finding: (x - uint8).primal was [265, 274] (torch [9, 18]); add(alpha=200) wrapped."""
    c = torch.tensor([[10.0, 20.0], [1.0, -2.0], [0.5, 0.25]], dtype=f64)
    got = op(H.from_coeffs(c), u)
    want = op(c[0], u)
    assert got.dtype == want.dtype
    torch.testing.assert_close(got.primal, want, rtol=0, atol=0)
    torch.testing.assert_close(got.coeffs, _ref(lambda x: op(x, u), [c], 2))


def test_inplace_sub_with_uint8():
    for upd in (lambda x: x.sub_(U8), lambda x: x.__isub__(U8)):
        x = th.variable(torch.tensor([10.0, 20.0], dtype=f64), 2)
        upd(x)
        torch.testing.assert_close(x.primal, torch.tensor([9.0, 18.0], dtype=f64))
        torch.testing.assert_close(x.coeff(1), torch.ones(2, dtype=f64))


# -------------------------------------------------------------------- 4. result dtypes
S0 = torch.tensor(0.5, dtype=f32)  # 0-d float32 primal
P0 = torch.tensor(2.0, dtype=f64)  # 0-d float64 plain
V1 = torch.tensor([0.5, 1.5], dtype=f32)  # 1-d float32 primal
Q0 = torch.tensor(0.7, dtype=f64)  # 0-d float64 plain

_PROMOTE = {
    "mul": (S0, P0, lambda a, b: a * b),
    "rmul": (S0, P0, lambda a, b: b * a),
    "div": (S0, P0, lambda a, b: a / b),
    "rdiv": (S0, P0, lambda a, b: b / a),
    "add": (S0, P0, lambda a, b: a + b),
    "sub": (S0, P0, lambda a, b: a - b),
    "pow": (S0, P0, lambda a, b: a**b),
    "rpow": (S0, P0, lambda a, b: b**a),
    "maximum": (V1, Q0, torch.maximum),
    "minimum": (V1, Q0, torch.minimum),
    "fmax": (V1, Q0, torch.fmax),
    "clamp": (V1, Q0, lambda a, b: torch.clamp(a, b)),
    "where": (V1, Q0, lambda a, b: torch.where(torch.tensor([True, False]), a, b)),
    "atan2": (V1, Q0, torch.atan2),
    "ratan2": (V1, Q0, lambda a, b: torch.atan2(b, a)),
    "mul_1d": (V1, Q0, lambda a, b: a * b),
    "div_1d": (V1, Q0, lambda a, b: a / b),
    "add_1d": (V1, Q0, lambda a, b: a + b),
}


@pytest.mark.parametrize("name", sorted(_PROMOTE))
def test_result_dtype_follows_torch_promotion(name):
    """Finding: 0-d float32 series * 0-d float64 tensor gave float32 (torch float64); maximum
    of a 1-d float32 series and a 0-d float64 tensor gave float64 (torch float32)."""
    x0, p, f = _PROMOTE[name]
    x = th.variable(x0, 2)
    got, want = f(x, p), f(x0, p)
    assert got.dtype == want.dtype and got.shape == want.shape
    torch.testing.assert_close(got.primal, want)


# --------------------------------------------------------------- 5. plain base, hyper power
def test_integer_base_power_logs_in_the_exponents_precision():
    """Finding: tensor([3, 7]) ** float64 series took the log in float32 (rel. error 2e-7)."""
    c = torch.tensor([[0.3, 1.7], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]], dtype=f64)
    base = torch.tensor([3, 7])
    got = base ** H.from_coeffs(c)
    want = _ref(lambda e: base.to(f64) ** e, [c], 3)
    assert got.dtype == (base ** c[0]).dtype
    torch.testing.assert_close(got.coeffs, want, rtol=1e-14, atol=0)


def test_zero_base_power_is_identically_zero():
    """Finding: 0.0 ** variable(0.3, 3) gave [0, nan, nan, nan] (exact: all 0, as torch's jvp)."""
    c = torch.tensor(
        [[0.3, 2.0], [1.0, 1.0], [0.0, 0.5], [0.0, 0.0]], dtype=f64, requires_grad=True
    )
    got = 0.0 ** H.from_coeffs(c)
    torch.testing.assert_close(got.coeffs, _ref(lambda e: 0.0**e, [c.detach()], 3))
    torch.testing.assert_close(got.coeffs, torch.zeros(4, 2, dtype=f64))
    got.coeffs.sum().backward()
    assert torch.isfinite(c.grad).all()


# ------------------------------------------------------------------ 6. plain / hyper primal
def test_plain_over_hyper_primal_is_torchs_quotient():
    """Finding: plain / series was a * (1/b): 1e-310 / 1e-310 gave inf, 3 / 10 gave
    0.30000000000000004 (torch: 1.0, 0.3)."""
    a = torch.tensor([1e-310, 3.0], dtype=f64)
    c = torch.tensor([[1e-310, 10.0], [1.0, 2.0], [0.0, 1.0]], dtype=f64)
    got = a / H.from_coeffs(c)
    torch.testing.assert_close(got.primal, a / c[0], rtol=0, atol=0)
    torch.testing.assert_close(got.coeffs[:, 1], _ref(lambda b: a[1] / b, [c[:, 1]], 2))


# ------------------------------------------------------------ 7. primals bit-identical
@pytest.mark.parametrize(
    "fn, x0",
    [
        (torch.log10, [1000.0, 1e-3, 1e5]),
        (torch.log2, [8.0, 0.125, 1024.0]),
        (torch.tan, torch.linspace(0.1, 30, 50).tolist()),
        (torch.abs, [-0.0, 0.0, -2.5]),
        (torch.sqrt, [-0.0, 2.0, 3.0]),
        (torch.rsqrt, [2.0, 3.0, 7.0]),
    ],
    ids=["log10", "log2", "tan", "abs", "sqrt", "rsqrt"],
)
def test_primal_is_bit_identical_to_torch(fn, x0):
    """Finding: log10(1000) was 2.9999999999999996, tan was sin/cos, abs(-0.0) was -0.0."""
    t = torch.tensor(x0, dtype=f64)
    got = fn(th.variable(t, 2))
    want = fn(t)
    assert torch.equal(got.primal, want) and torch.equal(got.primal.signbit(), want.signbit())
    ok = t > 0  # the higher coefficients where the function is smooth
    ref = _ref(fn, [th.variable(t[ok], 2).coeffs], 2)
    torch.testing.assert_close(got.coeffs[:, ok], ref)


# ----------------------------------------------------------------------------- 8. complex
def test_complex_hyper_tensors_are_refused():
    """Finding: vdot conjugated only the primal; vector_norm was complex; x.mul_(1j) dropped
    the imaginary part."""
    z = torch.randn(3, 3, dtype=torch.complex128)
    with pytest.raises(TypeError, match="complex HyperTensors are not supported"):
        H.from_coeffs(z)
    with pytest.raises(TypeError, match="complex"):
        H.from_derivatives(z)
    x = th.variable(torch.tensor([1.0, 2.0], dtype=f64), 2)
    with pytest.raises(TypeError, match="complex HyperTensors are not supported"):
        x.to(torch.complex128)
    for op in (
        lambda: x * torch.tensor([1j, 2j]),
        lambda: torch.tensor([1j, 2j]) + x,
        lambda: x / 1j,
        lambda: x.mul_(torch.tensor([1j, 2j])),
        lambda: torch.where(torch.tensor([True, False]), x, torch.tensor(1j)),
    ):
        with pytest.raises(NotImplementedError, match="complex HyperTensors are not supported"):
            op()
    torch.testing.assert_close(x.primal, torch.tensor([1.0, 2.0], dtype=f64))  # untouched


# --------------------------------------------------------------------- 9. from_derivatives
@pytest.mark.parametrize("dtype, j", [(torch.float16, 9), (torch.float32, 36)])
def test_from_derivatives_in_low_precision(dtype, j):
    """Finding: from_derivatives(ones(10, float16)).coeffs[9] was 0 (1/9! = 2.76e-6)."""
    c = H.from_derivatives(torch.ones(j + 1, dtype=dtype)).coeffs
    want = torch.tensor(1.0 / math.factorial(j), dtype=f64).to(dtype)
    assert c.dtype == dtype and c[j] == want and c[j] != 0


# ------------------------------------------------------------------------------ 10. crashes
def test_einsum_of_two_large_hyper_operands():
    """Finding: einsum of two hyper operands of > 4096 elements failed (loop path lost the
    order axis)."""
    g = torch.Generator().manual_seed(0)
    a = torch.randn(3, 70, 70, generator=g, dtype=f64)
    b = torch.randn(3, 70, 70, generator=g, dtype=f64)
    got = torch.einsum("ij,jk->ik", H.from_coeffs(a), H.from_coeffs(b))
    want = _ref(lambda x, y: torch.einsum("ij,jk->ik", x, y), [a, b], 2)
    torch.testing.assert_close(got.coeffs, want)
    torch.testing.assert_close(got.primal, a[0] @ b[0])


def test_setitem_drops_leading_singleton_dims_of_the_value():
    """Finding: x2[0] = v with x2 (2,4), v (1,4) series failed (torch allows it)."""
    x = th.variable(torch.zeros(2, 4, dtype=f64), 2)
    v = H.from_coeffs(torch.arange(12.0, dtype=f64).reshape(3, 1, 4))
    x[0] = v
    plain = torch.zeros(2, 4, dtype=f64)
    plain[0] = v.primal
    torch.testing.assert_close(x.primal, plain)
    torch.testing.assert_close(x.coeffs[1:, 0], v.coeffs[1:, 0])
    torch.testing.assert_close(x.coeffs[1:, 1], torch.tensor([[1.0] * 4, [0.0] * 4], dtype=f64))


def test_overlapping_setitem_raises_like_torch():
    """Finding: x[1:] = x[:-1] silently smeared x[0] (torch raises)."""
    p = torch.arange(5.0, dtype=f64)
    x = th.variable(p.clone(), 2)
    before = x.coeffs.clone()

    def f(t):
        t[1:] = t[:-1]

    _raises_like(f, (p.clone(),), (x,))
    assert torch.equal(x.coeffs, before)  # nothing written


@pytest.mark.parametrize(
    "cond",
    [torch.tensor([1.0, 0.0]), th.variable(torch.tensor([1.0, 0.0]), 2)],
    ids=["float", "hyper"],
)
def test_where_refuses_a_non_bool_condition(cond):
    """Finding: torch.where with a float or hyper condition was accepted."""
    v = th.variable(torch.tensor([0.5, 1.5], dtype=f64), 2)
    with pytest.raises(RuntimeError, match="boolean"):
        torch.where(cond, v, 0.0)
    with pytest.raises(RuntimeError, match="boolean"):
        torch.where(torch.tensor([1.0, 0.0]), v.primal, 0.0)  # torch agrees


@pytest.mark.parametrize(
    "call",
    [
        lambda x, o: torch.add(x, x, out=o),
        lambda x, o: torch.sub(x, 1.0, out=o),
        lambda x, o: torch.mul(x, x, out=o),
        lambda x, o: torch.div(x, 2.0, out=o),
        lambda x, o: torch.pow(x, 2.0, out=o),
        lambda x, o: torch.matmul(x, x, out=o),
        lambda x, o: torch.exp(x, out=o),
        lambda x, o: torch.sin(x, out=o),
        lambda x, o: torch.atan(x, out=o),
    ],
    ids=["add", "sub", "mul", "div", "pow", "matmul", "exp", "sin", "atan"],
)
def test_out_keyword_raises_one_clear_error(call):
    """Finding: out= gave "unexpected keyword argument 'out'" naming an internal lambda."""
    x = th.variable(torch.ones(2, 2, dtype=f64), 2)
    for out in (torch.zeros(2, 2, dtype=f64), th.constant(torch.zeros(2, 2, dtype=f64), 2)):
        with pytest.raises(NotImplementedError, match=r"\(\.\.\., out=\) is not supported"):
            call(x, out)
    torch.testing.assert_close(call(x, None).primal, call(x.primal, None))  # out=None is fine


# ------------------------------------------------------------ 11. powers at a zero primal
@pytest.mark.parametrize(
    "fn",
    [
        lambda x: x**64.0,
        lambda x: x**3.5,
        lambda x: x**70,
        lambda x: x ** torch.tensor(3.5, dtype=f64, requires_grad=True),
        lambda x: x ** torch.tensor([70.0, 3.5, 2.0], dtype=f64),
        torch.sqrt,
        torch.rsqrt,
        lambda x: x**2.5,
        lambda x: x**-1.5,
    ],
    ids=["x64.0", "x3.5", "x70", "xtensor3.5", "xtensor_mixed", "sqrt", "rsqrt", "x2.5", "x-1.5"],
)
def test_power_at_a_zero_primal_follows_torchs_derivatives(fn):
    """Finding: z**64.0 and z**3.5 at z0 = 0 gave [0, nan, nan, nan] (exact: zeros); sqrt(z)
    gave NaN where torch's jvp gives [0, inf, -inf, inf]."""
    c = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0] * 3, [0.0] * 3], dtype=f64)
    got = fn(H.from_coeffs(c))
    # the seed x0 + s itself (x1 = 1): any factor with a zero tangent (0 * s^j, or s * x1)
    # puts 0 * inf = nan into torch's nested jvp of the infinite derivatives
    d = nested_jvp_derivatives(lambda s: fn(c[0] + s), torch.zeros((), dtype=f64), 3)
    want = torch.stack([d[j] / math.factorial(j) for j in range(4)])
    assert not got.coeffs.isnan().any()
    torch.testing.assert_close(got.coeffs, want)


def test_integer_power_primal_is_torchs():
    """x ** n by repeated squaring rounds differently from torch.pow for n >= 4."""
    t = torch.randn(1000, generator=torch.Generator().manual_seed(1), dtype=f64) * 3
    for n in (4, 5, 13, -3, 5.0):
        got = th.variable(t, 2) ** n
        assert torch.equal(got.primal, t**n), n
        torch.testing.assert_close(
            got.coeffs, _ref(lambda x, n=n: x**n, [th.variable(t, 2).coeffs], 2)
        )


def test_norm_at_zero_has_torchs_zero_gradient():
    """Finding: the gradient of norm(x).primal at x0 = 0 was NaN (torch's norm grad at 0 is 0)."""
    c = torch.zeros(3, 3, dtype=f64)
    c[1] = torch.tensor([1.0, 2.0, 2.0])
    c.requires_grad_()
    H.from_coeffs(c).norm().coeffs.sum().backward()
    p = torch.zeros(3, dtype=f64, requires_grad=True)
    p.norm().backward()
    torch.testing.assert_close(c.grad[0], p.grad)
    assert torch.isfinite(c.grad).all()


def test_square_by_exponent_tensor_has_finite_gradient_at_zero():
    """Finding: x ** tensor([2., 2.]) at x0 = 0 had NaN gradients (x ** 2 had none)."""
    c = torch.tensor([[0.0, 1.0], [1.0, 1.0], [0.5, 0.0]], dtype=f64, requires_grad=True)
    (H.from_coeffs(c) ** torch.tensor([2.0, 2.0], dtype=f64)).coeffs.sum().backward()
    d = c.detach().clone().requires_grad_()
    x0, x1, x2 = d  # closed form of x^2: [x0^2, 2 x0 x1, x1^2 + 2 x0 x2]
    (x0**2 + 2 * x0 * x1 + x1**2 + 2 * x0 * x2).sum().backward()
    torch.testing.assert_close(c.grad, d.grad)


# ----------------------------------------------- primals of reductions and products (7.)
def test_norm_einsum_and_product_primals_are_torchs():
    """sqrt(sum x^2), a left-to-right einsum fold and 0 + a*b round differently from torch."""
    g = torch.Generator().manual_seed(2)
    c = torch.randn(3, 7, 5, generator=g, dtype=f64)
    x = H.from_coeffs(c)
    for got, want in [
        (x.norm(dim=1), c[0].norm(dim=1)),
        (torch.linalg.vector_norm(x), torch.linalg.vector_norm(c[0])),
        (torch.linalg.norm(x, dim=(0, 1)), torch.linalg.norm(c[0], dim=(0, 1))),
    ]:
        assert torch.equal(got.primal, want)
    torch.testing.assert_close(x.norm(dim=1).coeffs, _ref(lambda t: t.norm(dim=1), [c], 2))
    m = [torch.randn(3, 9, 9, generator=g, dtype=f64) for _ in range(3)]
    e = torch.einsum("ij,jk,kl->il", *[H.from_coeffs(t) for t in m])
    assert torch.equal(e.primal, torch.einsum("ij,jk,kl->il", *[t[0] for t in m]))
    ref = _ref(lambda a, b, d: torch.einsum("ij,jk,kl->il", a, b, d), m, 2)
    torch.testing.assert_close(e.coeffs, ref)
    z = th.variable(torch.tensor([-0.0, 2.0], dtype=f64), 2)
    w = th.variable(torch.tensor([3.0, -0.0], dtype=f64), 2)
    assert torch.equal((z * w).primal.signbit(), (z.primal * w.primal).signbit())
