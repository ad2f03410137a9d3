"""Every elementary function at orders 1, 4 and 7 against nested autograd of the same function.

Each function is applied to a non-trivial inner curve ``x(t) = x0 + 0.3 t - 0.2 t^2 + 0.05 t^3``
so the composition rule (Theorem 1, eq. (36)) is exercised, not only the derivatives at a seed.
"""

from __future__ import annotations

import pytest
import torch

import torch_hyper as th
from tests._refs import nested_derivatives

ORDERS = [1, 4, 7]


def inner(t, x0):
    return x0 + 0.3 * t - 0.2 * t**2 + 0.05 * t**3


UNARY = {
    "exp": (torch.exp, [-1.0, 0.2, 1.5]),
    "expm1": (torch.expm1, [-0.5, 1e-3, 0.9]),
    "log": (torch.log, [0.3, 1.0, 4.0]),
    "log1p": (torch.log1p, [-0.4, 0.1, 3.0]),
    "log2": (torch.log2, [0.5, 3.0]),
    "log10": (torch.log10, [0.5, 3.0]),
    "sqrt": (torch.sqrt, [0.2, 1.0, 9.0]),
    "rsqrt": (torch.rsqrt, [0.5, 2.0]),
    "reciprocal": (torch.reciprocal, [-2.0, 0.4, 3.0]),
    "square": (torch.square, [-1.3, 0.7]),
    "sin": (torch.sin, [-2.0, 0.0, 1.1]),
    "cos": (torch.cos, [-2.0, 0.0, 1.1]),
    "tan": (torch.tan, [-1.0, 0.3, 1.2]),
    "sinh": (torch.sinh, [-1.0, 0.5]),
    "cosh": (torch.cosh, [-1.0, 0.5]),
    "tanh": (torch.tanh, [-1.5, 0.1, 2.0]),
    "atan": (torch.atan, [-3.0, 0.0, 0.8]),
    "asin": (torch.asin, [-0.6, 0.0, 0.5]),
    "acos": (torch.acos, [-0.6, 0.0, 0.5]),
    "asinh": (torch.asinh, [-2.0, 0.3]),
    "atanh": (torch.atanh, [-0.5, 0.2]),
    "sigmoid": (torch.sigmoid, [-2.0, 0.0, 3.0]),
    "abs": (torch.abs, [-1.5, 0.7]),
    "neg": (torch.neg, [0.4]),
    "pow_int3": (lambda x: x**3, [-1.2, 0.0, 0.8]),
    "pow_int_neg2": (lambda x: x**-2, [-1.2, 0.8]),
    "pow_real": (lambda x: torch.pow(x, 2.5), [0.3, 2.0]),
    "pow_real_neg": (lambda x: x ** (-0.7), [0.3, 2.0]),
    "rpow": (lambda x: 2.0**x, [-1.0, 0.5]),
}


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("name", sorted(UNARY))
def test_unary_against_nested_autograd(name, order):
    fn, points = UNARY[name]
    for x0 in points:
        t0 = torch.tensor(0.0, dtype=torch.float64)
        got = fn(inner(th.variable(t0, order), x0)).derivatives()
        want = nested_derivatives(lambda t, x0=x0: fn(inner(t, x0)), t0, order)
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10, msg=f"{name} at {x0}")


def other(t):
    return 1.4 - 0.5 * t + 0.3 * torch.sin(t)


BINARY = {
    "add": lambda a, b: a + b,
    "sub": lambda a, b: a - b,
    "mul": lambda a, b: a * b,
    "div": lambda a, b: a / b,
    "pow": lambda a, b: torch.pow(torch.abs(a) + 0.5, b),
    "atan2": torch.atan2,
    "maximum": torch.maximum,
    "minimum": torch.minimum,
}


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("name", sorted(BINARY))
def test_binary_hyper_hyper(name, order):
    fn = BINARY[name]
    for x0 in [-0.8, 0.6, 2.0]:
        t0 = torch.tensor(0.2, dtype=torch.float64)
        v = th.variable(t0, order)
        got = fn(inner(v, x0), other(v)).derivatives()
        want = nested_derivatives(lambda t, x0=x0: fn(inner(t, x0), other(t)), t0, order)
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("order", [1, 4])
@pytest.mark.parametrize("name", ["add", "sub", "mul", "div", "pow", "atan2"])
def test_binary_with_plain_operand_both_sides(name, order):
    fn = BINARY[name]
    c = torch.tensor([0.7, -1.3], dtype=torch.float64)
    t0 = torch.tensor(0.1, dtype=torch.float64)
    v = th.variable(t0, order)
    for swap in (False, True):
        if swap:
            got = fn(c, inner(v, 0.9)).derivatives()
            want = nested_derivatives(lambda t: fn(c, inner(t, 0.9)), t0, order)
        else:
            got = fn(inner(v, 0.9), c).derivatives()
            want = nested_derivatives(lambda t: fn(inner(t, 0.9), c), t0, order)
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10)


def test_python_scalars_on_both_sides():
    t0 = torch.tensor(0.3, dtype=torch.float64)
    v = th.variable(t0, 4)
    got = (2.0 - v * 3.0 + 1.5 / (v + 2.0)).derivatives()
    want = nested_derivatives(lambda t: 2.0 - t * 3.0 + 1.5 / (t + 2.0), t0, 4)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)


def test_division_by_zero_primal_follows_torch():
    """1/x at x0 = 0: the primal is torch's inf and the higher coefficients are inf/nan."""
    y = 1.0 / th.variable(torch.tensor(0.0, dtype=torch.float64), 2)
    assert torch.isinf(y.primal)
    assert not torch.isfinite(y.coeffs[1:]).any()
