"""The tensor type: construction, access, structural ops, autograd, errors, jet and lift."""

from __future__ import annotations

import math

import pytest
import torch

import torch_hyper as th
from tests._refs import nested_derivatives

f64 = torch.float64


def test_is_a_tensor_with_logical_metadata():
    x = th.HyperTensor.from_coeffs(torch.randn(5, 3, 2, dtype=f64))
    assert isinstance(x, torch.Tensor)
    assert x.shape == (3, 2) and x.ndim == 2 and x.dtype == f64 and x.device.type == "cpu"
    assert x.coeffs.shape == (5, 3, 2) and x.order == 4 and len(x) == 3
    assert x.size(0) == 3 and x.dim() == 2 and x.numel() == 6


def test_variable_coeff_and_derivative_conventions():
    t = th.variable(torch.tensor(0.5, dtype=f64), 4)
    y = t**3  # y = t^3: derivatives t^3, 3t^2, 6t, 6, 0
    torch.testing.assert_close(
        y.derivatives(), torch.tensor([0.125, 0.75, 3.0, 6.0, 0.0], dtype=f64)
    )
    # coefficient of e^j is derivative / j!
    for j in range(5):
        torch.testing.assert_close(y.coeff(j), y.derivative(j) / math.factorial(j))
    d = torch.randn(4, 2, dtype=f64)
    torch.testing.assert_close(th.HyperTensor.from_derivatives(d).derivatives(), d)
    assert y.truncate(2).order == 2
    torch.testing.assert_close(y.truncate(2).coeffs, y.coeffs[:3])
    with pytest.raises(ValueError):
        y.truncate(5)
    with pytest.raises(IndexError):
        y.coeff(5)
    with pytest.raises(ValueError, match="order must be an int >= 1"):
        th.variable(0.0, 0)


def test_structural_ops_act_on_every_coefficient():
    c = torch.randn(4, 2, 3, 4, dtype=f64)
    x = th.HyperTensor.from_coeffs(c)
    cases = {
        "reshape": (lambda v: v.reshape(6, 4), lambda k: k.reshape(4, 6, 4)),
        "view": (lambda v: v.view(-1), lambda k: k.reshape(4, -1)),
        "permute": (lambda v: v.permute(2, 0, 1), lambda k: k.permute(0, 3, 1, 2)),
        "transpose": (lambda v: v.transpose(-1, 0), lambda k: k.transpose(-1, 1)),
        "mT": (lambda v: v.mT, lambda k: k.transpose(-1, -2)),
        "unsqueeze": (lambda v: v.unsqueeze(-1), lambda k: k.unsqueeze(-1)),
        "squeeze": (lambda v: v[:1].squeeze(0), lambda k: k[:, :1].squeeze(1)),
        "expand": (lambda v: v[:, :1].expand(2, 5, 4), lambda k: k[:, :, :1].expand(4, 2, 5, 4)),
        "flatten": (lambda v: v.flatten(1), lambda k: k.flatten(2)),
        "index": (lambda v: v[1, ..., 2], lambda k: k[:, 1, ..., 2]),
        "mask": (lambda v: v[v.primal > 0], lambda k: k[:, k[0] > 0]),
        "sum": (lambda v: v.sum(dim=(0, -1)), lambda k: k.sum(dim=(1, 3))),
        "mean": (lambda v: torch.mean(v, 1, keepdim=True), lambda k: k.mean(2, keepdim=True)),
        "stack": (lambda v: torch.stack([v, v], -1), lambda k: torch.stack([k, k], -1)),
        "cat": (lambda v: torch.cat([v, v], 1), lambda k: torch.cat([k, k], 2)),
        "flip": (lambda v: v.flip(0), lambda k: k.flip(1)),
        "clone": (lambda v: v.clone(), lambda k: k),
        "diagonal": (
            lambda v: v[:, :3, :3].diagonal(dim1=-2, dim2=-1),
            lambda k: k[:, :, :3, :3].diagonal(dim1=-2, dim2=-1),
        ),
    }
    for name, (op, ref) in cases.items():
        got = op(x)
        assert isinstance(got, th.HyperTensor), name
        torch.testing.assert_close(got.coeffs, ref(c), msg=name)
    torch.testing.assert_close(x.to(torch.float32).coeffs, c.float())
    assert x.double().dtype == f64
    a, b = x.unbind(0)
    torch.testing.assert_close(b.coeffs, c[:, 1])


def test_setitem_and_where():
    x = th.HyperTensor.from_coeffs(torch.zeros(3, 4, dtype=f64))
    v = th.variable(torch.tensor([1.0, 2.0], dtype=f64), 2)
    x[1:3] = v
    x[0] = 5.0
    torch.testing.assert_close(
        x.coeffs, torch.tensor([[5.0, 1, 2, 0], [0, 1, 1, 0], [0, 0, 0, 0]], dtype=f64)
    )
    y = torch.where(x > 1.5, x, -x)  # condition on primals
    torch.testing.assert_close(y.primal, torch.tensor([5.0, -1, 2, 0], dtype=f64))
    torch.testing.assert_close(y.coeffs[1], torch.tensor([0.0, -1, 1, 0], dtype=f64))
    assert (x > 1.5).dtype == torch.bool and not isinstance(x > 1.5, th.HyperTensor)


def test_cross_dot_norm_einsum_against_nested_autograd():
    a0 = torch.tensor([0.3, -1.2, 0.8], dtype=f64)
    b0 = torch.tensor([1.1, 0.4, -0.5], dtype=f64)

    def curves(t):
        a = a0 * torch.cos(t) + b0 * t
        b = b0 * torch.exp(0.3 * t) - a0 * t**2
        return a, b

    fns = {
        "cross": lambda a, b: torch.linalg.cross(a, b),
        "cross_dim": lambda a, b: torch.cross(a, b, dim=0),
        "dot": lambda a, b: torch.dot(a, b).reshape(1),
        "norm": lambda a, b: torch.linalg.norm(a - b).reshape(1),
        "vnorm": lambda a, b: torch.linalg.vector_norm(a, dim=-1).reshape(1),
        "outer": lambda a, b: torch.outer(a, b),
        "einsum": lambda a, b: torch.einsum("i,j,j->i", a, b, b),
        "plain_cross": lambda a, b: torch.linalg.cross(a, b0),
    }
    t0 = torch.tensor(0.4, dtype=f64)
    for name, fn in fns.items():
        got = fn(*curves(th.variable(t0, 4))).derivatives()
        want = nested_derivatives(lambda t, fn=fn: fn(*curves(t)), t0, 4)
        torch.testing.assert_close(got, want, rtol=1e-10, atol=1e-10, msg=name)


def test_reverse_over_taylor_matches_nested_autograd():
    """The gradient of the order-K coefficient w.r.t. parameters equals nested autograd's."""
    k = 4
    theta = torch.tensor([0.7, -1.3, 0.4], dtype=f64, requires_grad=True)
    w = torch.tensor(2.0, dtype=f64, requires_grad=True)  # a plain tensor mixed in

    def f(t, th_):
        return w * torch.sin(th_[0] * t + th_[1]) * torch.exp(th_[2] * t)

    t0 = torch.tensor(0.3, dtype=f64)
    snap = f(th.variable(t0, k), theta).derivative(k)
    g_theta, g_w = torch.autograd.grad(snap, (theta, w))

    t = t0.clone().requires_grad_(True)
    d = f(t, theta)
    for _ in range(k):
        (d,) = torch.autograd.grad(d, t, create_graph=True)
    r_theta, r_w = torch.autograd.grad(d, (theta, w))
    torch.testing.assert_close(g_theta, r_theta, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(g_w, r_w, rtol=1e-10, atol=1e-12)


def test_torch_func_grad_and_jacrev_over_plain_parameters():
    def jerk(params):
        t = th.variable(torch.tensor(0.2, dtype=f64), 3)
        return (params[0] * torch.sin(params[1] * t)).derivative(3)

    p = torch.tensor([1.5, 0.7], dtype=f64)
    g = torch.func.grad(jerk)(p)
    # closed form: d3/dt3 a sin(b t) = -a b^3 cos(b t)
    a, b, t = p[0], p[1], 0.2
    want = torch.stack(
        [
            -(b**3) * torch.cos(b * t),
            -a * (3 * b**2 * torch.cos(b * t) - b**3 * t * torch.sin(b * t)),
        ]
    )
    torch.testing.assert_close(g, want)
    j = torch.func.jacrev(lambda q: torch.stack([jerk(q), 2 * jerk(q)]))(p)
    torch.testing.assert_close(j[1], 2 * want)


def test_unsupported_op_raises_naming_it():
    x = th.variable(torch.tensor([0.1, 0.2], dtype=f64), 2)
    with pytest.raises(NotImplementedError, match=r"torch\.lgamma.*no hypercomplex rule"):
        torch.lgamma(x)
    with pytest.raises(NotImplementedError, match="i0"):
        x.i0()
    with pytest.raises(NotImplementedError, match="drop its derivatives"):
        float(x[0])


def test_mixed_orders_raise_value_error_naming_both():
    a = th.variable(torch.tensor(0.1, dtype=f64), 2)
    b = th.variable(torch.tensor(0.1, dtype=f64), 4)
    with pytest.raises(ValueError, match="order 2 and order 4"):
        a * b
    with pytest.raises(ValueError, match="order 2 and order 4"):
        torch.stack([a, b])
    buf = th.constant(torch.zeros(3, dtype=f64), 4)
    with pytest.raises(ValueError, match="order 4 and order 2"):
        buf[0] = a


def test_writing_hyper_into_plain_raises_outside_lift():
    plain = torch.zeros(3, dtype=f64)
    with pytest.raises(TypeError, match="cannot write a HyperTensor into a plain tensor"):
        plain[0] = th.variable(torch.tensor(0.3, dtype=f64), 2)


def test_lift_mode_makes_third_party_buffers_hyper():
    def third_party_rotation(theta):
        # written like library code that knows nothing about HyperTensors
        m = torch.eye(3, dtype=theta.dtype).repeat(*theta.shape, 1, 1)
        c, s = torch.cos(theta), torch.sin(theta)
        m[..., 0, 0] = c
        m[..., 0, 1] = -s
        m[..., 1, 0] = s
        m[..., 1, 1] = c
        idx = torch.zeros(2, dtype=torch.long)  # integer buffers stay plain
        return m, idx

    t0 = torch.tensor(0.4, dtype=f64)
    with th.lift(4):
        m, idx = third_party_rotation(torch.sin(2 * th.variable(t0, 4)))
    assert isinstance(m, th.HyperTensor) and not isinstance(idx, th.HyperTensor)
    want = nested_derivatives(lambda t: third_party_rotation(torch.sin(2 * t))[0], t0, 4)
    torch.testing.assert_close(m.derivatives(), want, rtol=1e-10, atol=1e-10)
    # R R^T = I as a hyper identity
    torch.testing.assert_close(
        (m @ m.mT).coeffs[1:], torch.zeros(4, 3, 3, dtype=f64), atol=1e-12, rtol=0
    )


def test_jet_matches_jax_convention_against_nested_autograd():
    """jet(f, primals, series): series are derivatives along the curve, as in jax jet."""

    def f(x, y):
        return torch.sin(x) * torch.exp(y) + x**2 / (1 + y**2)

    t0 = torch.tensor(0.3, dtype=f64)

    def x_of(t):
        return 0.5 + 1.2 * t - 0.4 * t**3

    def y_of(t):
        return torch.cos(t)

    xd = nested_derivatives(x_of, t0, 4)
    yd = nested_derivatives(y_of, t0, 4)
    out, terms = th.jet(f, (xd[0], yd[0]), (list(xd[1:]), list(yd[1:])))
    want = nested_derivatives(lambda t: f(x_of(t), y_of(t)), t0, 4)
    torch.testing.assert_close(out, want[0])
    torch.testing.assert_close(torch.stack(terms), want[1:], rtol=1e-10, atol=1e-10)
    # jax: jet(sin, (x,), ((1., 0.),)) -> (sin x, [cos x, -sin x]) (derivatives, not /2!)
    out, (d1, d2) = th.jet(torch.sin, (torch.tensor(0.7, dtype=f64),), ([1.0, 0.0],))
    torch.testing.assert_close(d2, -torch.sin(torch.tensor(0.7, dtype=f64)))
    with pytest.raises(ValueError, match="same number of terms"):
        th.jet(f, (xd[0], yd[0]), ([xd[1]], [yd[1], yd[2]]))
