"""Rules of ``torch_hyper.rules.composite`` and ``.activations`` against independent references.

Every case runs the op on hyper inputs (random higher coefficients) and compares the primal
with torch's op on the primals and the derivatives with nested ``torch.func.jvp`` through
torch's own op on the polynomial curves whose Taylor coefficients are the hyper inputs, at
orders 1 and 4 (and 5 for a few), float64 and float32. Where torch's nested forward AD is wrong
at order >= 2 (``det``, ``layer_norm``, ``prod``/``cumprod`` at zeros, ``sinc`` at 0) the
reference is nested jvp through an explicit formula in elementary torch ops instead (products,
the Leibniz expansion, the layer-norm formula) or mpmath; each such case says so.
"""

from __future__ import annotations

import itertools
import math

import mpmath
import pytest
import torch
import torch.nn.functional as F

import torch_hyper as th
import torch_hyper.rules.activations
import torch_hyper.rules.composite  # noqa: F401  (the lead adds both to rules/__init__)
from torch_hyper._tensor import _TABLE
from torch_hyper.baselines import nested_jvp_derivatives

D = torch.float64


def _r(*shape: int, seed: int = 0, lo: float = -2.0, hi: float = 2.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed * 101 + sum(shape) + len(shape))
    return torch.rand(shape, generator=g, dtype=D) * (hi - lo) + lo


def _curve(c: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    order = c.shape[0] - 1
    acc = c[order] * t
    for j in range(order - 1, 0, -1):
        acc = (acc + c[j]) * t
    return acc + c[0]


def _compare(fn, xs, order=4, dtype=D, ref=None, hyper=None, seed=0, tol=None):
    """Run ``fn`` on hyper inputs (``hyper``: which of ``xs`` are series, default all)."""
    hyper = list(range(len(xs))) if hyper is None else hyper
    gen = torch.Generator().manual_seed(seed)
    xs = [x.to(dtype) for x in xs]
    cs = {}
    for i in hyper:
        c = torch.randn((order + 1,) + tuple(xs[i].shape), generator=gen, dtype=D).to(dtype)
        c[0] = xs[i]
        cs[i] = c
    args = [th.HyperTensor(cs[i].clone()) if i in cs else x for i, x in enumerate(xs)]
    got = fn(*args)
    want = fn(*xs)
    assert isinstance(got, th.HyperTensor)
    assert got.shape == want.shape and got.dtype == want.dtype
    torch.testing.assert_close(
        got.primal, want, rtol=4 * torch.finfo(dtype).eps, atol=1e-300, equal_nan=True
    )

    def g(t):
        cur = [_curve(cs[i].to(D), t) if i in cs else x.to(D) for i, x in enumerate(xs)]
        return (ref or fn)(*cur)

    r = torch.stack(nested_jvp_derivatives(g, torch.zeros((), dtype=D), order), 0)
    ours = got.derivatives().to(D)
    tol = tol or (1e-9 if dtype == D else 2e-4)
    scale = 1.0 + r.abs()
    assert torch.equal(torch.isnan(ours), torch.isnan(r)), (ours, r)
    err = ((ours - r).abs() / scale).nan_to_num(0.0)
    assert err.max() <= tol, (err.max(), ours, r)


ORDERS_DTYPES = [(1, D), (4, D), (4, torch.float32), (1, torch.float32)]

# kinks/ties: 0, +-1, threshold values are in the inputs on purpose
_X = torch.tensor([-3.0, -1.0, -0.5, 0.0, 0.3, 1.0, 1.5, 2.0, 6.0, 20.0, 25.0], dtype=D)
UNARY = {
    "erf": torch.erf,
    "erfc": torch.erfc,
    "special.erf": torch.special.erf,
    "silu": F.silu,
    "gelu": F.gelu,
    "gelu_tanh": lambda x: F.gelu(x, approximate="tanh"),
    "softplus": F.softplus,
    "softplus_b2_t3": lambda x: F.softplus(x, 2.0, 3.0),  # 1.5: beta x == threshold
    "softplus_b05_t1": lambda x: F.softplus(x, 0.5, 1.0),  # 2.0: beta x == threshold
    "elu": F.elu,
    "elu_a03": lambda x: F.elu(x, 0.3),
    "celu": lambda x: F.celu(x, 0.7),
    "selu": F.selu,
    "leaky_relu": lambda x: F.leaky_relu(x, 0.2),
    "hardtanh": F.hardtanh,
    "hardtanh_m05_2": lambda x: F.hardtanh(x, -0.5, 2.0),
    "relu6": F.relu6,
    "mish": F.mish,
    "softsign": F.softsign,
    "logsigmoid": F.logsigmoid,
}


@pytest.mark.parametrize(("order", "dtype"), ORDERS_DTYPES)
@pytest.mark.parametrize("name", sorted(UNARY))
def test_activation(name, order, dtype):
    # torch's celu derivative uses 1/alpha rounded to float32 (``1.0/alpha.toFloat()`` in
    # derivatives.yaml): 7e-9 relative off the exact value, which the rule computes
    tol = 1e-7 if name == "celu" and dtype == D else None
    _compare(UNARY[name], [_X], order, dtype, tol=tol)


def test_kink_conventions_are_torch_nested_jvp():
    """The tie conventions, spelled out at order 5 (x0 exactly at each kink)."""
    cases = [
        (F.elu, 0.0),
        (F.selu, 0.0),
        (lambda x: F.celu(x, 0.5), 0.0),
        (lambda x: F.leaky_relu(x, 0.1), 0.0),
        (F.hardtanh, -1.0),
        (F.hardtanh, 1.0),
        (F.relu6, 0.0),
        (F.relu6, 6.0),
        (lambda x: F.softplus(x, 2.0, 3.0), 1.5),
    ]
    for fn, x0 in cases:
        _compare(fn, [torch.tensor([x0], dtype=D)], 5)


def test_sinc_exact_at_and_near_zero_mpmath():
    """At 0 torch's sinc derivative is masked to 0 (nested jvp wrong from order 2): mpmath."""
    mpmath.mp.dps = 40
    for x0 in [0.0, 1e-9, 0.01, 0.32, 0.64, 1.0, 2.5, -7.3]:
        c = torch.tensor([x0, 1.0, 0.3, -0.2, 0.0, 0.1], dtype=D)
        got = torch.sinc(th.HyperTensor(c)).derivatives()

        def f(t, x0=x0):
            return mpmath.sinc(mpmath.pi * (x0 + t + 0.3 * t**2 - 0.2 * t**3 + 0.1 * t**5))

        for j in range(6):
            want = float(mpmath.diff(f, 0, j))
            assert abs(got[j].item() - want) <= 1e-13 * (1 + abs(want)), (x0, j)
    _compare(torch.sinc, [_X[_X != 0]], 4)
    _compare(torch.special.sinc, [_X[_X != 0]], 1, torch.float32)


BINARY = {
    "hypot": (torch.hypot, [_r(2, 5), _r(5, seed=1)]),
    "hypot_big": (torch.hypot, [_r(3) * 1e200, _r(3, seed=1) * 1e200]),
    "xlogy": (torch.xlogy, [_r(2, 5), _r(5, seed=1, lo=0.1)]),
    "logaddexp": (torch.logaddexp, [_r(2, 5) * 30, _r(5, seed=1) * 30]),
    "lerp_scalar": (lambda a, b: torch.lerp(a, b, 0.3), [_r(3), _r(2, 3, seed=1)]),
    "lerp_tensor": (torch.lerp, [_r(3), _r(3, seed=1), _r(2, 3, seed=2)]),
    "addcdiv": (
        lambda i, a, b: torch.addcdiv(i, a, b, value=0.7),
        [_r(3), _r(2, 3, seed=1), _r(3, seed=2, lo=1.0)],
    ),
    "addcmul": (torch.addcmul, [_r(3), _r(2, 3, seed=1), _r(3, seed=2)]),
    "addmm": (
        lambda i, a, b: torch.addmm(i, a, b, beta=0.5, alpha=2.0),
        [_r(2, 4), _r(2, 3, seed=1), _r(3, 4, seed=2)],
    ),
    "addmv": (torch.addmv, [_r(2), _r(2, 3, seed=1), _r(3, seed=2)]),
    "baddbmm": (
        lambda i, a, b: torch.baddbmm(i, a, b, alpha=0.3),
        [_r(5, 2, 4), _r(5, 2, 3, seed=1), _r(5, 3, 4, seed=2)],
    ),
    "Tensor.addmm": (lambda i, a, b: i.addmm(a, b), [_r(2, 4), _r(2, 3, seed=1), _r(3, 4)]),
    "linear": (F.linear, [_r(2, 3), _r(5, 3, seed=1), _r(5, seed=2)]),
    "linear_nobias": (F.linear, [_r(4, 2, 3), _r(5, 3, seed=1)]),
    "linear_1d": (F.linear, [_r(3), _r(5, 3, seed=1), _r(5, seed=2)]),
    "linear_1d_weight": (F.linear, [_r(2, 3), _r(3, seed=1)]),
    "vecdot": (torch.linalg.vecdot, [_r(3, 4), _r(4, seed=1)]),
    "kron": (torch.kron, [_r(2, 3), _r(3, 2, seed=1)]),
    "kron_3d": (torch.kron, [_r(2), _r(2, 3, 2, seed=1)]),
    "tensordot": (lambda a, b: torch.tensordot(a, b, ([1], [0])), [_r(2, 3), _r(3, 4, seed=1)]),
    "tensordot_2": (torch.tensordot, [_r(2, 3, 4), _r(3, 4, 5, seed=1)]),
    "tensordot_bc": (
        lambda a, b: torch.tensordot(a, b, ([0, 1], [2, 0])),
        [_r(1, 1, 1), _r(2, 1, 2, seed=1)],
    ),
    "cosine_similarity": (F.cosine_similarity, [_r(3, 4), _r(3, 4, seed=1)]),
    "cosine_similarity_bc": (lambda a, b: F.cosine_similarity(a, b, 0), [_r(3, 4), _r(3, 1)]),
}


@pytest.mark.parametrize(("order", "dtype"), ORDERS_DTYPES)
@pytest.mark.parametrize("name", sorted(BINARY))
def test_multi_operand(name, order, dtype):
    fn, xs = BINARY[name]
    if name.endswith("_big") and dtype != D:
        pytest.skip("1e200 is not a float32")
    _compare(fn, xs, order, dtype)
    # the first operand a series, the others plain; then the last one alone a series
    _compare(fn, xs, order, dtype, hyper=[0], seed=1)
    _compare(fn, xs, order, dtype, hyper=[len(xs) - 1], seed=2)


def test_addmm_beta_zero_ignores_input():
    nan = torch.full((2, 4), math.nan, dtype=D)
    _compare(lambda a, b: torch.addmm(nan, a, b, beta=0), [_r(2, 3), _r(3, 4, seed=1)])


def _z() -> torch.Tensor:
    z = _r(3, 4)
    z[0, 1] = 0.0
    z[1, 2] = 0.0
    z[1, 3] = 0.0
    return z


REDUCE = {
    "softmax": (lambda x: torch.softmax(x, 1), None),
    "F.softmax": (lambda x: F.softmax(x * 5, -1), None),
    "Tensor.softmax": (lambda x: x.softmax(0), None),
    "log_softmax": (lambda x: F.log_softmax(x, 1), None),
    "torch.log_softmax": (lambda x: torch.log_softmax(x, 0), None),
    "logsumexp": (lambda x: torch.logsumexp(x, (0, 1)), None),
    "logsumexp_kd": (lambda x: torch.logsumexp(x * 5, 1, keepdim=True), None),
    "cumsum": (lambda x: torch.cumsum(x, 1), None),
    "var": (torch.var, None),
    "var_dim": (lambda x: torch.var(x, 1, correction=0, keepdim=True), None),
    "var_unbiased_pos": (lambda x: x.var(0, False), None),
    "std": (lambda x: torch.std(x, (0, 1)), None),
    "std_dim": (lambda x: x.std(dim=1, unbiased=True), None),
    "normalize": (F.normalize, None),
    "normalize_p1": (lambda x: F.normalize(x, 1.0, 0), None),
    "vector_norm_2": (torch.linalg.vector_norm, None),
}
for _o in (1, 3, 0.5, 2.5, math.inf, -math.inf):
    REDUCE[f"vector_norm_{_o}"] = (lambda x, o=_o: torch.linalg.vector_norm(x, o), None)
    REDUCE[f"vector_norm_{_o}_dim"] = (
        lambda x, o=_o: torch.linalg.vector_norm(x, o, dim=1, keepdim=True),
        None,
    )


def _explicit_prod(x: torch.Tensor, dim: int) -> torch.Tensor:
    parts = x.unbind(dim)
    acc = parts[0]
    for p in parts[1:]:
        acc = acc * p
    return acc


def _explicit_cumprod(x: torch.Tensor, dim: int) -> torch.Tensor:
    parts = x.unbind(dim)
    outs = [parts[0]]
    for p in parts[1:]:
        outs.append(outs[-1] * p)
    return torch.stack(outs, dim)


def _ln(x: torch.Tensor, n: int, w=None, b=None, eps: float = 1e-5) -> torch.Tensor:
    d = tuple(range(-n, 0))
    dev = x - x.mean(d, keepdim=True)
    out = dev * torch.rsqrt((dev * dev).mean(d, keepdim=True) + eps)
    return out * (1 if w is None else w) + (0 if b is None else b)


# torch's nested forward AD is wrong from order 2 for prod/cumprod with zeros and for
# layer_norm: references by nested jvp through the explicit formulas
REDUCE["prod_zeros"] = (torch.prod, lambda x: _explicit_prod(x.reshape(-1), 0))
REDUCE["prod_dim_zeros"] = (lambda x: torch.prod(x, 1), lambda x: _explicit_prod(x, 1))
REDUCE["prod_dim_kd"] = (
    lambda x: torch.prod(x, 0, keepdim=True),
    lambda x: _explicit_prod(x, 0).unsqueeze(0),
)
REDUCE["cumprod_zeros"] = (lambda x: torch.cumprod(x, 1), lambda x: _explicit_cumprod(x, 1))
REDUCE["cumprod_0"] = (lambda x: x.cumprod(0), lambda x: _explicit_cumprod(x, 0))
REDUCE["layer_norm"] = (lambda x: F.layer_norm(x, (4,)), lambda x: _ln(x, 1))
REDUCE["layer_norm_2d"] = (lambda x: F.layer_norm(x, (3, 4)), lambda x: _ln(x, 2))


@pytest.mark.parametrize(("order", "dtype"), ORDERS_DTYPES)
@pytest.mark.parametrize("name", sorted(REDUCE))
def test_reduction(name, order, dtype):
    fn, ref = REDUCE[name]
    # |x|^p at a zero entry for a non-integer p (see test_vector_norm_p_zero_entries)
    x = _r(3, 4) if name.startswith(("vector_norm_0.5", "vector_norm_2.5")) else _z()
    _compare(fn, [x], order, dtype, ref=ref)


def test_vector_norm_p_zero_entries():
    """A zero entry adds nothing to any coefficient of ``sum |x|^p`` (torch's order-1 jvp
    masks it; for p < 1 also at every order)."""
    for o in (0.5, 2.5, 3):
        _compare(lambda v, o=o: torch.linalg.vector_norm(v, o, dim=1), [_z()], 1)
    _compare(lambda v: torch.linalg.vector_norm(v, 0.5, dim=1), [_z()], 4)


def test_var_of_empty_dim():
    """torch: a NaN value and zero derivatives (nested jvp) for a reduction over nothing."""
    _compare(lambda x: torch.var(x, 0), [torch.zeros(0, 3, dtype=D)], 1)
    _compare(lambda x: x.std(0), [torch.zeros(0, 3, dtype=D)], 1)


def test_vector_norm_inf_ties_and_zeros():
    """ties of |x| at the max (and a zero entry): the mean of the tied series, as nested jvp."""
    x = torch.tensor([[1.5, -1.5, 0.3], [0.0, 0.0, -0.2]], dtype=D)
    for o in (math.inf, -math.inf, 1):
        _compare(lambda v, o=o: torch.linalg.vector_norm(v, o, dim=1), [x], 4)


def test_layer_norm_affine():
    w, b = _r(4, seed=3), _r(4, seed=4)
    _compare(
        lambda x, w, b: F.layer_norm(x, (4,), w, b),
        [_r(3, 4), w, b],
        4,
        ref=lambda x, w, b: _ln(x, 1, w, b),
    )
    _compare(lambda x: F.layer_norm(x, (4,), w, b), [_r(3, 4)], 1)


def _leibniz(a: torch.Tensor) -> torch.Tensor:
    n = a.shape[-1]
    total = torch.zeros(a.shape[:-2], dtype=a.dtype)
    for perm in itertools.permutations(range(n)):
        sign = 1
        for i in range(n):
            for j in range(i + 1, n):
                if perm[i] > perm[j]:
                    sign = -sign
        term = a[..., 0, perm[0]]
        for i in range(1, n):
            term = term * a[..., i, perm[i]]
        total = total + sign * term
    return total


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5])
def test_det_against_leibniz(n):
    """torch's nested jvp of det is wrong from order 2 (``det(2 + t + t^2/2)``: 1.5, not 1):
    the reference is nested jvp through the Leibniz expansion."""
    a = _r(2, n, n) + 2 * torch.eye(n, dtype=D)
    for fn in (torch.linalg.det, torch.det, torch.Tensor.det):
        _compare(fn, [a], 4, ref=_leibniz)
    _compare(torch.linalg.det, [a], 1, torch.float32, ref=_leibniz)


def test_det_singular_primal_small_n():
    a = torch.tensor([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.5, -1.0, 2.0]], dtype=D)
    _compare(torch.linalg.det, [a], 4, ref=_leibniz)


def _huber_ref(x, y, delta, scale, reduction="mean", weight=None):
    # torch has no forward AD for huber_loss_backward (nested jvp fails from order 2) and
    # smooth_l1's is wrong there: the piecewise formula in elementary ops is the reference
    d = x - y
    ad = torch.abs(d)
    quad = 0.5 * d * d / (delta if scale and delta else 1.0)
    lin = (ad - 0.5 * delta) * (1.0 if scale else delta)
    loss = torch.where(ad < delta, quad, lin) * (1 if weight is None else weight)
    return {"none": loss, "sum": loss.sum(), "mean": loss.mean()}[reduction]


LOSSES = {
    "mse_loss": (F.mse_loss, None),
    "l1_loss": (F.l1_loss, None),
    "smooth_l1_loss": (
        lambda x, y, **k: F.smooth_l1_loss(x, y, beta=0.75, **k),
        lambda x, y, **k: _huber_ref(x, y, 0.75, True, **k),
    ),
    "smooth_l1_loss_b0": (
        lambda x, y, **k: F.smooth_l1_loss(x, y, beta=0.0, **k),
        lambda x, y, **k: _huber_ref(x, y, 0.0, True, **k),
    ),
    "huber_loss": (
        lambda x, y, **k: F.huber_loss(x, y, delta=0.75, **k),
        lambda x, y, **k: _huber_ref(x, y, 0.75, False, **k),
    ),
}


@pytest.mark.parametrize("reduction", ["none", "mean", "sum"])
@pytest.mark.parametrize("name", sorted(LOSSES))
def test_loss(name, reduction):
    fn, ref = LOSSES[name]
    x, y = _r(3, 4), _r(3, 4, seed=1)
    y[0, 0] = x[0, 0]  # d == 0
    x[0, 1], y[0, 1] = 1.25, 0.5  # |d| == beta exactly: the linear piece (|d| < beta strict)
    for order, dtype in ORDERS_DTYPES:
        for hyper in (None, [0]):
            _compare(
                lambda a, b: fn(a, b, reduction=reduction),
                [x, y],
                order,
                dtype,
                ref=None if ref is None else (lambda a, b: ref(a, b, reduction=reduction)),
                hyper=hyper,
            )


def test_weighted_losses():
    x, y, w = _r(3, 4), _r(3, 4, seed=1), _r(3, 4, seed=2, lo=0.1)
    # (torch 2.13's F.l1_loss drops ``weight`` on its __torch_function__ path: the rule reads
    # it from the caller's frame; without that it returned the unweighted loss)
    for fn, ref in (
        (F.mse_loss, None),
        (F.l1_loss, None),
        (F.huber_loss, lambda a, b, **k: _huber_ref(a, b, 1.0, False, **k)),
    ):
        for red in ("none", "mean", "sum"):
            _compare(
                lambda a, b, f=fn, r=red: f(a, b, reduction=r, weight=w),
                [x, y],
                4,
                ref=None
                if ref is None
                else (lambda a, b, f=ref, r=red: f(a, b, reduction=r, weight=w)),
            )


def test_weighted_l1_loss_hyper_weight_and_torchs_size_check():
    x, y = _r(3, 4), _r(3, 4, seed=1)
    w = th.variable(_r(3, 4, seed=2, lo=0.1), 2)  # a hyper weight: its series counts too
    h = th.variable(x, 2)
    got = F.l1_loss(h, y, weight=w, reduction="sum")
    ref = (torch.abs(h - y) * w).sum()
    torch.testing.assert_close(got.coeffs, ref.coeffs, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="same size"):
        F.l1_loss(h, y, weight=_r(4))


def test_errors_are_torchs():
    h = th.variable(_r(3), 2)
    with pytest.raises(RuntimeError):
        F.linear(h, _r(4, 2))
    with pytest.raises(RuntimeError):
        torch.linalg.det(th.variable(_r(2, 3), 2))
    with pytest.raises(NotImplementedError):
        F.silu(h, inplace=True)
    with pytest.raises(NotImplementedError):
        torch.linalg.vector_norm(h, 0)


def test_rules_are_registered_by_these_modules():
    ops = [F.linear, F.silu, F.gelu, F.softplus, torch.erf, torch.prod, torch.linalg.det]
    mods = {torch_hyper.rules.activations.__name__, torch_hyper.rules.composite.__name__}
    assert all(_TABLE[f].__module__ in mods for f in ops)


def _mlp() -> torch.nn.Module:
    torch.manual_seed(0)
    return torch.nn.Sequential(
        torch.nn.Linear(1, 64),
        torch.nn.SiLU(),
        torch.nn.Linear(64, 64),
        torch.nn.Tanh(),
        torch.nn.Linear(64, 7),
    ).double()


def test_mlp_at_hyper_time_and_snap_gradient():
    """``q = mlp(t + e)`` at order 4 against nested jvp of the plain MLP in t; the gradient of
    a snap loss w.r.t. the parameters against plain autograd of the nested-jvp loss."""
    mlp = _mlp()
    ts = torch.linspace(-1.0, 1.0, 5, dtype=D)
    q = mlp(th.variable(ts.unsqueeze(-1), 4))
    ref = nested_jvp_derivatives(lambda s: mlp(s.unsqueeze(-1)), ts, 4)
    for j in range(5):
        torch.testing.assert_close(q.derivative(j), ref[j], rtol=1e-10, atol=1e-12)
    params = list(mlp.parameters())
    # (the last layer's bias does not reach the snap: no gradient on either side)
    g_ours = torch.autograd.grad((q.derivative(4) ** 2).mean(), params, allow_unused=True)
    g_ref = torch.autograd.grad((ref[4] ** 2).mean(), params, allow_unused=True)
    assert g_ref[-1] is None and (g_ours[-1] is None or not g_ours[-1].any())
    for a, b in zip(g_ours[:-1], g_ref[:-1]):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-12)
