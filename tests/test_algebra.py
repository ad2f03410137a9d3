"""Algebra laws, identities and matrix ops of the hypercomplex ring (hypothesis-based).

Laws are checked on random coefficient stacks over orders 1..6 and batch shapes (), (1,), (3,1,2).
Products are compared with an explicit double loop over coefficient pairs (the definition,
eq. (14)), Leibniz with the binomial formula (Proposition 1).
"""

from __future__ import annotations

import math

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import torch_hyper as th

SHAPES = [(), (1,), (3, 1, 2)]


@st.composite
def hyper(draw, order=None, shape=None, positive=False):
    order = draw(st.integers(1, 6)) if order is None else order
    shape = draw(st.sampled_from(SHAPES)) if shape is None else shape
    seed = draw(st.integers(0, 2**31 - 1))
    g = torch.Generator().manual_seed(seed)
    c = torch.randn((order + 1,) + shape, generator=g, dtype=torch.float64)
    if positive:
        c[0] = c[0].abs() + 0.5
    return th.HyperTensor.from_coeffs(c)


@st.composite
def triple(draw, positive=False):
    order = draw(st.integers(1, 6))
    shape = draw(st.sampled_from(SHAPES))
    return tuple(draw(hyper(order, shape, positive)) for _ in range(3))


def close(a, b, tol=1e-10):
    ca = a.coeffs if isinstance(a, th.HyperTensor) else a
    cb = b.coeffs if isinstance(b, th.HyperTensor) else b
    torch.testing.assert_close(ca, cb, rtol=tol, atol=tol)


def cauchy_loop(a, b):
    k = a.order
    out = torch.zeros_like(a.coeffs)
    for j in range(k + 1):
        for p in range(j + 1):
            out[j] += a.coeffs[p] * b.coeffs[j - p]
    return out


@settings(max_examples=40, deadline=None)
@given(triple())
def test_ring_laws(xyz):
    x, y, z = xyz
    one = th.constant(torch.ones(x.shape, dtype=torch.float64), x.order)
    close(x * y, y * x)
    close(x + y, y + x)
    close((x * y) * z, x * (y * z))
    close((x + y) + z, x + (y + z))
    close(x * (y + z), x * y + x * z)
    close(x * one, x)
    close(x + (-x), torch.zeros_like(x.coeffs))
    close((x * y).coeffs, cauchy_loop(x, y))


@settings(max_examples=30, deadline=None)
@given(triple())
def test_leibniz_proposition_1(xyz):
    """Derivatives of a product obey Leibniz: (fg)^(j) = sum_p C(j,p) f^(p) g^(j-p)."""
    f, g, _ = xyz
    df, dg = f.derivatives(), g.derivatives()
    got = (f * g).derivatives()
    for j in range(f.order + 1):
        want = sum(math.comb(j, p) * df[p] * dg[j - p] for p in range(j + 1))
        torch.testing.assert_close(got[j], want, rtol=1e-10, atol=1e-10)


@settings(max_examples=30, deadline=None)
@given(triple(positive=True))
def test_identities(xyz):
    x, y, _ = xyz
    one = torch.ones(x.shape, dtype=torch.float64)
    close(torch.sin(y) ** 2 + torch.cos(y) ** 2, th.constant(one, y.order))
    close(torch.cosh(y) ** 2 - torch.sinh(y) ** 2, th.constant(one, y.order), 1e-8)
    close(torch.exp(torch.log(x)), x)
    close(torch.log(torch.exp(y)), y)
    close(x * torch.reciprocal(x), th.constant(one, x.order))
    close(torch.sqrt(x) * torch.sqrt(x), x)
    close(torch.exp(x + y), torch.exp(x) * torch.exp(y), 1e-8)
    close(torch.sin(2 * y), 2 * torch.sin(y) * torch.cos(y))
    close(torch.tan(torch.atan(y)), y, 1e-8)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 6), st.sampled_from(SHAPES), st.integers(0, 2**31 - 1))
def test_theorem_1_transform(order, shape, seed):
    """Eqs. (33)-(36): the transform of sums, products, scalings and compositions.

    f(t) = a sin(t) + b, g(t) = exp(c t): their transforms are built from closed-form
    derivatives, so the identities compare the algebra with calculus, not with itself.
    """
    g_ = torch.Generator().manual_seed(seed)
    t = torch.rand(shape, generator=g_, dtype=torch.float64)
    a, b, c = (torch.randn(shape, generator=g_, dtype=torch.float64) for _ in range(3))
    js = range(order + 1)
    fd = torch.stack([a * torch.sin(t + j * math.pi / 2) + (b if j == 0 else 0) for j in js])
    gd = torch.stack([c**j * torch.exp(c * t) for j in js])
    f_t, g_t = th.HyperTensor.from_derivatives(fd), th.HyperTensor.from_derivatives(gd)
    # (f g)^(j) by Leibniz on the closed forms
    fg = torch.stack([sum(math.comb(j, p) * fd[p] * gd[j - p] for p in range(j + 1)) for j in js])
    close(f_t + g_t, th.HyperTensor.from_derivatives(fd + gd))  # (33)
    close(f_t * g_t, th.HyperTensor.from_derivatives(fg))  # (34)
    close(2.5 * f_t, th.HyperTensor.from_derivatives(2.5 * fd))  # (35)
    # (36): exp(alpha(t)) with alpha = c t: derivatives c^j exp(c t)
    alpha = th.HyperTensor.from_derivatives(
        torch.stack([c * t, c] + [torch.zeros_like(t)] * (order - 1))
    )
    close(torch.exp(alpha), g_t)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 6), st.sampled_from(SHAPES), st.integers(0, 2**31 - 1))
def test_inverse_and_solve(order, shape, seed):
    g = torch.Generator().manual_seed(seed)
    c = torch.randn((order + 1,) + shape + (3, 3), generator=g, dtype=torch.float64)
    c[0] = c[0] + 4 * torch.eye(3, dtype=torch.float64)
    a = th.HyperTensor.from_coeffs(c)
    eye = th.constant(torch.eye(3, dtype=torch.float64).expand(shape + (3, 3)), order)
    inv = torch.linalg.inv(a)

    def tol(y: th.HyperTensor) -> float:
        # roundoff of the products' sums: eps times the size of their terms (the inverse's
        # coefficients grow like |A_0^-1 A_1|^k: 5e5 at order 3 for some seeds)
        return max(1e-10, 1e-14 * float(c.abs().max() * y.coeffs.abs().max()))

    close(inv @ a, eye, tol(inv))
    close(a @ inv, eye, tol(inv))
    b = th.HyperTensor.from_coeffs(
        torch.randn((order + 1,) + shape + (3,), generator=g, dtype=torch.float64)
    )
    x = torch.linalg.solve(a, b)
    close(torch.einsum("...ij,...j->...i", a.coeffs[0], x.coeffs[0]), b.coeffs[0])
    close((a @ x.unsqueeze(-1)).squeeze(-1), b, tol(x))


def test_matmul_matches_pairwise_definition():
    g = torch.Generator().manual_seed(0)
    a = th.HyperTensor.from_coeffs(torch.randn(5, 2, 3, 4, generator=g, dtype=torch.float64))
    b = th.HyperTensor.from_coeffs(torch.randn(5, 4, 2, generator=g, dtype=torch.float64))
    want = torch.zeros(5, 2, 3, 2, dtype=torch.float64)
    for j in range(5):
        for p in range(j + 1):
            want[j] += a.coeffs[p] @ b.coeffs[j - p]
    close(a @ b, want)
    close(torch.matmul(a, b), want)
    close(torch.einsum("bij,jk->bik", a, b), want)
    plain = torch.randn(4, 2, generator=g, dtype=torch.float64)
    close(a @ plain, a.coeffs @ plain)
    vec = torch.randn(4, generator=g, dtype=torch.float64)
    close(a @ vec, a.coeffs @ vec)
    row = torch.randn(3, generator=g, dtype=torch.float64)
    close(row @ a[0], torch.einsum("i,kij->kj", row, a.coeffs[:, 0]))
    bv = th.HyperTensor.from_coeffs(torch.randn(5, 4, generator=g, dtype=torch.float64))
    want_v = torch.zeros(5, 2, 3, dtype=torch.float64)
    for j in range(5):
        for p in range(j + 1):
            want_v[j] += a.coeffs[p] @ bv.coeffs[j - p]
    close(a @ bv, want_v)
