"""Activations and other elementwise composites: erf, GELU, SiLU, softplus, ELU family, ...

Smooth ones are series kernels (``compose_derivative``, the Riccati-type ``sigmoid``/``tanh``)
with torch's own op on the primal as coefficient 0. Piecewise ones choose the piece on the
primal; at a kink the series is what nested ``torch.func.jvp`` through torch's op gives (its
backward formulas decide, checked in ``tests/test_composite_rules.py``):

* ``leaky_relu``: ``x > 0`` is the identity piece, ``x <= 0`` (0 included) the sloped one;
* ``elu``/``celu``/``selu``: ``x < 0`` is the exponential piece, ``x > 0`` the linear one; at
  exactly 0 torch's first derivative is the exponential piece's (``x <= 0``) and its higher
  ones are 0 (``elu_double_backward`` masks ``x < 0``): the tangent line;
* ``hardtanh``/``relu6``: at ``x == min_val`` or ``x == max_val`` the series is the constant
  bound (derivative 0, torch's ``x <= min || x >= max`` mask); at a NaN input the tangent line
  (torch's first derivative is the input's, its higher ones are 0);
* ``softplus``: ``beta x > threshold`` is the identity, ``beta x < threshold`` the smooth
  piece; at exactly ``beta x == threshold`` (the smooth piece's value) torch's first
  derivative is ``sigmoid(beta x)`` and its higher ones are 0 (``softplus_double_backward``
  masks ``beta x < threshold``): the tangent line;
* ``sinc`` at exactly 0: the exact series (``sinc''(0) = -pi^2/3``); torch's derivative is
  masked to 0 at 0 at every order, so nested jvp is wrong there from order 2 on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from .. import _riccati as R
from .. import _series as S
from .._tensor import HyperTensor, implements
from ._common import is_hyper, ops, pair, plain, primal_of, wrap
from .derivative_defined import _inv_pow2_scale
from .elementary import one_plus

_SQRT1_2 = math.sqrt(0.5)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def _with(p0: Tensor, series: Tensor) -> HyperTensor:
    """``series`` with coefficient 0 replaced by torch's primal ``p0``."""
    return wrap(torch.cat([p0.to(series.dtype).unsqueeze(0), series[1:]], 0))


def _no_inplace(name: str, inplace: bool) -> None:
    if inplace:
        raise NotImplementedError(f"torch_hyper: {name}(inplace=True); use {name}(x)")


def _const(c: Tensor, v: Tensor) -> Tensor:
    return S.constant(v.expand(c.shape[1:]), c.shape[0] - 1)


def _safe(c: Tensor, ok: Tensor) -> Tensor:
    """``c`` where ``ok`` (primal mask), the constant 0 elsewhere: the input of a branch that
    is not taken there (double ``where``: no overflow, no NaN in its backward)."""
    return torch.where(ok, c, torch.zeros_like(c))


def _erf_prime(x: Tensor) -> Tensor:  # 2/sqrt(pi) exp(-x^2)
    return S.exp(-S.mul(x, x)) * (2.0 / math.sqrt(math.pi))


def _erf(c: Tensor) -> Tensor:
    return S.compose_derivative(c, torch.erf(c[0]), _erf_prime)


def _erfc(c: Tensor) -> Tensor:
    return S.compose_derivative(c, torch.erfc(c[0]), lambda x: -_erf_prime(x))


for _n, _k in (("erf", _erf), ("erfc", _erfc)):
    implements(*ops(_n), getattr(torch.special, _n))(lambda a, _k=_k: wrap(_k(a._coeffs)))


@implements(F.silu)
def silu(a: HyperTensor, inplace: bool = False) -> HyperTensor:
    _no_inplace("silu", inplace)
    # one read of every coefficient (see _series._UNBIND) and one stack: no splice of torch's
    # primal into a product series whose coefficient 0 is formed and thrown away
    xs = a._coeffs.unbind(0)
    return wrap(torch.stack([F.silu(xs[0]), *R.silu_higher(xs)], 0))


def _mul_terms(a: Sequence[Tensor], b: Sequence[Tensor], lo: int = 0) -> list[Tensor]:
    """Coefficients ``lo..K`` of the Cauchy product of two coefficient lists, summed in the
    order of :func:`torch_hyper._series.bilinear` (``p = 0..j``): the same values."""
    return [S._total(a[p] * b[j - p] for p in range(j + 1)) for j in range(lo, len(a))]


def _exp_terms(xs: Sequence[Tensor]) -> list[Tensor]:
    """:func:`torch_hyper._series.exp` on a coefficient list, the same operations."""
    out = [torch.exp(xs[0])]
    for j in range(1, len(xs)):
        out.append(S._total(p * xs[p] * out[j - p] for p in range(1, j + 1)) / j)
    return out


def _integral_terms(xs: Sequence[Tensor], fprime: Any) -> list[Tensor]:
    """Coefficients ``1..K`` of :func:`torch_hyper._series.compose_derivative` on lists (the
    same operations): ``fprime`` maps coefficients ``0..K-1`` of ``x`` to those of ``f'(x)``."""
    order = len(xs) - 1
    dx = [xs[m + 1] * (m + 1) for m in range(order)]
    g = _mul_terms(fprime(xs[:order]), dx)
    return [g[j - 1] / j for j in range(1, order + 1)]


def _normal_cdf_terms(xs: Sequence[Tensor]) -> list[Tensor]:
    def phi(x: Sequence[Tensor]) -> list[Tensor]:  # the standard normal density, as _phi
        return [e * _INV_SQRT_2PI for e in _exp_terms([-0.5 * q for q in _mul_terms(x, x)])]

    # 0.5 erfc(-x / sqrt 2): no cancellation for very negative x (1 + erf would give 0)
    return [0.5 * torch.erfc(-xs[0] * _SQRT1_2), *_integral_terms(xs, phi)]


def _softplus_terms(xs: Sequence[Tensor], beta: float) -> list[Tensor]:
    """Coefficients ``1..K`` of ``softplus(x)``'s smooth piece from ``x``'s."""
    # d softplus = sigmoid(beta x) dx: bounded, with no log1p(exp) overflow in the series
    return _integral_terms(xs, lambda x: R._sigmoid_terms([beta * t for t in x]))


def _stack(xs: Sequence[Tensor]) -> HyperTensor:
    return wrap(torch.stack(torch.broadcast_tensors(*xs), 0))


# The smooth composites below read their argument by one ``unbind`` and form one stack at the
# end (see ``_series._UNBIND``): a splice of torch's primal into a series (``_with``) and each
# read of one coefficient would write a zero-filled gradient of the whole stack
@implements(F.gelu)
def gelu(a: HyperTensor, approximate: str = "none") -> HyperTensor:
    xs = a._coeffs.unbind(0)
    p0 = F.gelu(xs[0], approximate=approximate)  # torch's check of ``approximate``
    if approximate == "tanh":
        # torch's formula: 0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3)))
        cube = _mul_terms(xs, _mul_terms(xs, xs))
        inner = [math.sqrt(2.0 / math.pi) * (x + 0.044715 * q) for x, q in zip(xs, cube)]
        t = R._tanh_terms(inner)
        t[0] = t[0] + 1  # one_plus
        return _stack([p0, *(0.5 * q for q in _mul_terms(xs, t, 1))])
    return _stack([p0, *_mul_terms(xs, _normal_cdf_terms(xs), 1)])


def _split(c: Tensor) -> tuple[Tensor, Tensor]:
    """``(c[0], c[1:])`` by one split: its backward is one concatenation (two reads would each
    write a zero-filled gradient of the whole stack)."""
    c0, hi = c.split([1, c.shape[0] - 1])
    return c0.squeeze(0), hi


@implements(F.softplus)
def softplus(a: HyperTensor, beta: float = 1.0, threshold: float = 20.0) -> HyperTensor:
    c = a._coeffs
    x0, hi = _split(c)
    p0 = F.softplus(x0, beta, threshold)
    z = x0 * beta
    big = z > threshold
    smooth = _softplus_terms(_safe(c, ~big).unbind(0), beta)  # a NaN input stays NaN
    # at beta x == threshold: the tangent line (torch's first derivative is the smooth
    # piece's, its higher ones are 0: softplus_double_backward masks beta x < threshold)
    line = torch.sigmoid(z) * hi
    out = torch.where(big, hi, torch.where(z == threshold, line, torch.stack(smooth, 0)))
    return wrap(torch.cat([p0.unsqueeze(0), out], 0))


def _elu(a: HyperTensor, real: Any, alpha: float, scale: float, celu: bool = False) -> HyperTensor:
    """The ELU family: ``scale x`` for ``x > 0``, ``alpha scale (exp(x / s) - 1)`` for ``x <= 0``
    (``s = alpha`` for ``celu``, else 1), coefficient 0 torch's ``real(x_0)``."""
    c = a._coeffs
    x0, hi = _split(c)
    p0 = real(x0)  # torch's checks first (celu's alpha == 0 error)
    input_scale = 1.0 / alpha if celu else 1.0
    neg = x0 <= 0  # torch's elu: x <= 0 takes the exponential piece, 0 included
    e = _exp_terms((input_scale * _safe(c, neg)).unbind(0))[1:]
    e_hi = torch.stack(torch.broadcast_tensors(*e), 0) * (alpha * scale)
    # at exactly 0 torch's 1st derivative is the exponential piece's, its higher ones are 0
    # (elu_double_backward masks x < 0): the tangent line
    line = (alpha * scale * input_scale) * hi
    out = torch.where(x0 == 0, line, torch.where(neg, e_hi, scale * hi))
    return wrap(torch.cat([p0.unsqueeze(0), out], 0))


@implements(F.elu)
def elu(a: HyperTensor, alpha: float = 1.0, inplace: bool = False) -> HyperTensor:
    _no_inplace("elu", inplace)
    return _elu(a, lambda x: F.elu(x, alpha), alpha, 1.0)


@implements(F.celu)
def celu(a: HyperTensor, alpha: float = 1.0, inplace: bool = False) -> HyperTensor:
    _no_inplace("celu", inplace)
    return _elu(a, lambda x: F.celu(x, alpha), alpha, 1.0, celu=True)


@implements(F.selu)
def selu(a: HyperTensor, inplace: bool = False) -> HyperTensor:
    _no_inplace("selu", inplace)
    alpha, scale = 1.6732632423543772848170429916717, 1.0507009873554804934193349852946
    return _elu(a, F.selu, alpha, scale)


@implements(F.leaky_relu)
def leaky_relu(a: HyperTensor, negative_slope: float = 0.01, inplace: bool = False) -> HyperTensor:
    _no_inplace("leaky_relu", inplace)
    c = a._coeffs
    return _with(F.leaky_relu(c[0], negative_slope), torch.where(c[0] > 0, c, negative_slope * c))


def _hardtanh(a: HyperTensor, lo: float, hi: float, p0: Tensor) -> HyperTensor:
    c = a._coeffs
    # strictly inside: the input's series; on or past a bound: the constant bound (torch's
    # derivative is 0 at x == min_val and x == max_val). At a NaN input torch's two masks part:
    # hardtanh_backward passes the tangent (it masks x <= min || x >= max), its own forward
    # rule zeroes the higher orders (it keeps min < x < max): the tangent line
    inside = (c[0] > lo) & (c[0] < hi)
    line = (inside | torch.isnan(c[0])).unsqueeze(0)
    rows = torch.cat([line, line, inside.unsqueeze(0).expand((c.shape[0] - 2,) + inside.shape)])
    return wrap(torch.where(rows[: c.shape[0]], c, _const(c, p0.to(c.dtype))))


@implements(F.hardtanh)
def hardtanh(
    a: HyperTensor, min_val: float = -1.0, max_val: float = 1.0, inplace: bool = False
) -> HyperTensor:
    _no_inplace("hardtanh", inplace)
    return _hardtanh(a, min_val, max_val, F.hardtanh(a.primal, min_val, max_val))


@implements(F.relu6)
def relu6(a: HyperTensor, inplace: bool = False) -> HyperTensor:
    _no_inplace("relu6", inplace)
    return _hardtanh(a, 0.0, 6.0, F.relu6(a.primal))


@implements(F.mish)
def mish(a: HyperTensor, inplace: bool = False) -> HyperTensor:
    _no_inplace("mish", inplace)
    xs = a._coeffs.unbind(0)
    p0 = F.mish(xs[0])
    t = R._tanh_terms([F.softplus(xs[0], 1.0), *_softplus_terms(xs, 1.0)])
    return _stack([p0, *_mul_terms(xs, t, 1)])


@implements(F.softsign)
def softsign(a: HyperTensor) -> HyperTensor:
    c = a._coeffs
    # x / (1 + |x|), |x| with torch's abs convention at 0 (every coefficient 0)
    return _with(F.softsign(c[0]), S.div(c, one_plus(c * torch.sign(c[0]))))


@implements(F.logsigmoid)
def logsigmoid(a: HyperTensor) -> HyperTensor:
    c = a._coeffs
    return wrap(S.compose_derivative(c, F.logsigmoid(c[0]), lambda x: R.sigmoid(-x)))


def _sinc_taylor(u: Tensor) -> Tensor:
    """sin(u)/u by its power series in ``u``, |u_0| <= 2: 16 terms (2^32/33! < 1e-27)."""
    mu2 = -S.mul(u, u)
    acc = mu2 / float(math.factorial(31))
    for k in range(14, 0, -1):
        acc = S.mul(_plus(acc, 1.0 / float(math.factorial(2 * k + 1))), mu2)
    return _plus(acc, 1.0)


def _plus(c: Tensor, v: float | Tensor) -> Tensor:
    """``c + v`` for a constant ``v``: coefficient 0 only."""
    return torch.cat([(c[0] + v).unsqueeze(0), c[1:]], 0)


@implements(*ops("sinc"), torch.special.sinc)
def sinc(a: HyperTensor) -> HyperTensor:
    c = a._coeffs
    u = math.pi * c
    # near 0 the quotient sin(u)/u cancels (and is 0/0 at 0): the entire power series there
    small = u[0].abs() <= 2.0
    us = _safe(u, small)
    one = torch.ones_like(u[0])
    ub = torch.where(small, _const(u, one), u)
    out = torch.where(small, _sinc_taylor(us), S.div(S.sin_cos(ub)[0], ub))
    return _with(torch.sinc(c[0]), out)


@implements(*ops("hypot"))
def hypot(a: Any, b: Any) -> HyperTensor:
    p0 = torch.hypot(primal_of(a), primal_of(b))  # torch's checks, dtype and value
    ca, cb, _ = pair(a, b)
    ca, cb = torch.broadcast_tensors(ca, cb)
    return wrap(_hypot_series(ca, cb, p0.to(ca.dtype)))


def _hypot_series(a: Tensor, b: Tensor, r0: Tensor) -> Tensor:
    """Series of ``r = hypot(a, b)`` from ``r^2 = a^2 + b^2``, ``r_0`` torch's hypot.

    In the frame of the primal's direction ``(u, v) = (a_0, b_0) / r_0`` the radial part of a
    coefficient is ``n_p = u a_p + v b_p`` and the tangential one ``t_p = v a_p - u b_p``
    (a rotation: ``a_p a_q + b_p b_q = n_p n_q + t_p t_q``). Coefficient j of ``r^2``, solved
    for ``r_j = n_j + s_j``: ``s_j = sum_(0<p<j) (t_p t_(j-p) - s_p (n_(j-p) + r_(j-p))) / (2 r_0)``
    (``s_1 = 0``). No primal is squared (``a_0^2`` overflows past 1e154 and underflows below
    1e-154 although every coefficient is representable), and the radial parts, which cancel
    in ``a_p a_q + b_p b_q - r_p r_q``, never enter ``s_j`` (at ``a = b = 1e-300 + e`` that
    cancellation leaves a rounding error times 1e300). ``(u, v)`` is formed on the primals
    divided by a power of two near their size (exact), so it is finite where ``r_0``
    overflows. At ``r_0 = 0`` (the cone point) and at an infinite primal every higher
    coefficient is NaN (``0 / 0``, ``inf / inf``), as torch's derivative ``a / hypot(a, b)``.
    """
    a_, b_ = a.unbind(0), b.unbind(0)  # see _series._UNBIND
    inv_m = _inv_pow2_scale(torch.maximum(a_[0].abs(), b_[0].abs()))
    am, bm = a_[0] * inv_m, b_[0] * inv_m
    rm = torch.hypot(am, bm)
    u, v = am / rm, bm / rm
    n = [u * a_[p] + v * b_[p] for p in range(a.shape[0])]
    t = [v * a_[p] - u * b_[p] for p in range(a.shape[0])]
    r0x2 = 2.0 * r0
    out, s = [r0, n[1]], [torch.zeros_like(r0), torch.zeros_like(r0)]
    for j in range(2, a.shape[0]):
        sj = S._total(t[p] * t[j - p] - s[p] * (n[j - p] + out[j - p]) for p in range(1, j))
        s.append(sj / r0x2)
        out.append(n[j] + s[j])
    return torch.stack(torch.broadcast_tensors(*out), 0)


@implements(*ops("xlogy"), torch.special.xlogy)
def xlogy(x: Any, y: Any) -> HyperTensor:
    """``x log y`` with torch's value and torch's derivative conventions.

    A plain ``y``: linear in ``x``, coefficient j is ``xlogy(x_j, y)``, 0 where ``x_0 == 0`` and
    ``y <= 0`` (torch). A hyper ``y``: coefficient j is ``sum_(p+q=j) x_p L_q`` (``L = log y``)
    with its ``q = 0`` term ``xlogy(x_j, y_0)`` (0 for an exact zero ``x_j``, as torch's rule
    also at ``y_0 = inf`` or ``y_0 < 0``) and its ``p = 0`` term ``x_0 L_j`` formed by the log
    recurrence with ``x_0`` folded into its driving term (:func:`_log_and_scaled`): at a tiny
    ``y_0`` the ``L_j`` overflow while ``x_0 L_j`` is representable (``xlogy(1e-300 + e,
    1e-300 + e)`` is ``1e300`` at order 2). Where ``x_0 == 0`` and ``y_0 <= 0`` torch's forward
    rule masks ``x' log y`` and its nested jvp gives the series of ``x y' / y`` alone: the
    weights ``q / j`` (``f' = x' L + x L'``, of which ``x L'`` weighs each term by ``q / j``).
    A plain ``x``: ``x (L - L_0)``, the series of torch's derivative ``x y' / y``, finite also for
    ``y_0 < 0``. (At ``y_0 < 0`` with ``x_0 != 0``, a NaN value, torch's nested jvp also drops
    the terms after an exact zero derivative of ``x``: ``x = 2 + e^2``; this keeps them.)
    """
    p0 = torch.xlogy(primal_of(x), primal_of(y))
    if not is_hyper(y):
        # linear in x: coefficient j is xlogy(x_j, y), 0 where x_0 == 0 and y <= 0 (torch)
        cx = x._coeffs.to(p0.dtype)
        yp = plain(y, cx).to(p0.dtype)
        hi = torch.xlogy(cx[1:], yp).masked_fill((cx[0] == 0) & (yp <= 0), 0.0)
        return wrap(torch.cat([p0.unsqueeze(0), hi], 0))
    cx, cy, order = pair(x, y)
    if not is_hyper(x):  # f' = x y' / y, x multiplied in before dividing by y
        dy = S.derivative_series(cy)
        return wrap(S.integrate(p0.to(cy.dtype), S.div(cx[:1] * dy, cy[:order])))
    return wrap(_xlogy_series(p0.to(cy.dtype), *torch.broadcast_tensors(cx, cy)))


def _xlogy_series(p0: Tensor, x: Tensor, y: Tensor) -> Tensor:
    """Series of ``xlogy(x, y)`` for two series (see :func:`xlogy`), coefficient 0 ``p0``.

    ``L_j`` (``j >= 1``) by the recurrence of :func:`torch_hyper._series.log` on the ratios
    ``u = y / y_0``; ``M_j = x_0 L_j`` by the same recurrence driven by ``(x_0 / y_0) y_j``.
    """
    x_, y_ = x.unbind(0), y.unbind(0)  # see _series._UNBIND
    order = len(x_) - 1
    masked = (x_[0] == 0) & (y_[0] <= 0)
    u = [y_[j] / y_[0] for j in range(order + 1)]
    r = x_[0] / y_[0]
    big_l: list[Tensor] = [y_[0]]  # entry 0 unused
    m: list[Tensor] = [y_[0]]
    out = [p0]
    for j in range(1, order + 1):
        mj, lj = y_[j] * r, u[j]
        if j > 1:
            mj = mj - S._total(((p / j) * m[p]) * u[j - p] for p in range(1, j))
            lj = lj - S._total(((p / j) * big_l[p]) * u[j - p] for p in range(1, j))
        m.append(mj)
        if j < order:
            big_l.append(lj)
        hi = mj + torch.where(masked, 0.0, torch.xlogy(x_[j], y_[0]))
        if j > 1:
            a = S._total(x_[p] * big_l[j - p] for p in range(1, j))
            b = S._total((p / j) * x_[p] * big_l[j - p] for p in range(1, j))
            hi = hi + torch.where(masked, a - b, a)
        out.append(hi)
    return torch.stack(torch.broadcast_tensors(*out), 0)


def _logaddexp_rule(real: Any, scale: float) -> Any:
    """``logaddexp`` (``scale = 1``) or ``logaddexp2`` (``scale = ln 2``) from its derivative.

    ``d f = w da + (1 - w) db`` with ``w = sigmoid(scale (a - b))`` (the share of ``exp(a)``),
    integrated once: the weight is bounded, so an infinite primal on one side gives that side's
    series (``logaddexp(inf + e, 1)``: ``inf, 1, 0, ...``; torch's first derivative is 1 too),
    and equal infinite primals give ``w = sigmoid(nan)``, NaN from order 1, as torch's
    ``1 / (1 + exp(b - a))``.
    """

    def rule(a: Any, b: Any) -> HyperTensor:
        p0 = real(primal_of(a), primal_of(b))  # torch's checks, dtype and value
        ca, cb, order = pair(a, b)
        ca, cb = torch.broadcast_tensors(ca, cb)
        d = ca[:order] - cb[:order]
        w = R.sigmoid(d if scale == 1.0 else d * scale)
        da, db = S.derivative_series(ca), S.derivative_series(cb)
        return wrap(S.integrate(p0.to(ca.dtype), db + S.mul(w, da - db)))

    rule.__name__ = rule.__qualname__ = real.__name__
    return rule


logaddexp = implements(*ops("logaddexp"))(_logaddexp_rule(torch.logaddexp, 1.0))
logaddexp2 = implements(*ops("logaddexp2"))(_logaddexp_rule(torch.logaddexp2, math.log(2.0)))
