"""Ring kernels: truncated Taylor arithmetic on plain coefficient stacks.

Every function here takes and returns plain ``torch.Tensor`` stacks of shape ``(K+1, *shape)``
whose entry ``j`` is the *normalised* Taylor coefficient of e^j (paper eq. (32): f^(j)/j!).
``K`` is the truncation order (e^(K+1) = 0). Nothing here knows about :class:`HyperTensor`;
the tensor type is a thin container that routes torch ops to these kernels.

The kernels are written with out-of-place ops and ``torch.stack`` so that ordinary autograd,
``torch.func`` transforms and ``torch.compile`` see a plain differentiable graph.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable

import torch
from torch import Tensor

from ._constants import building_constants

__all__ = [
    "check_order",
    "factorial",
    "factorials",
    "scale_to_derivatives",
    "scale_to_coeffs",
    "constant",
    "mul",
    "bilinear",
    "matmul",
    "div",
    "reciprocal",
    "exp",
    "log",
    "sin_cos",
    "sinh_cosh",
    "pow_scalar",
    "pow_int",
    "integrate",
    "derivative_series",
    "compose_derivative",
    "pow_tensor",
    "inv",
    "solve",
    "sin_1mcos_nilpotent",
]


#: The recurrences read coefficient stacks through one ``unbind`` (or ``split``) each: autograd
#: writes the backward of every ``x[p]`` (or ``x[p:p+1]``) as a zero-filled gradient of the
#: whole stack, once per read, while an ``unbind``'s backward is one ``stack``. An MLP at hyper
#: time (1-64-64-7, SiLU and tanh, order 4, 1e4 samples) spent 70 % of its backward filling zeros.
_UNBIND = True


def _total(terms: Iterable[Tensor]) -> Tensor:
    """Sum of a non-empty sequence of tensors (typed, unlike ``sum``)."""
    it = iter(terms)
    acc = next(it)
    for t in it:
        acc = acc + t
    return acc


def check_order(order: object) -> None:
    """Raise ValueError unless ``order`` is an int >= 1 (a truncation order K)."""
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        raise ValueError(f"order must be an int >= 1, got {order!r}")


def factorial(j: int) -> float:
    """``j!`` as a float (``inf`` past 170, where float64 overflows), never an ``OverflowError``.

    Python's ``math.factorial(j) * tensor`` converts the exact integer to a double and raises for
    j >= 171; multiplying by this float instead follows IEEE (inf), as torch does elsewhere.
    """
    if j < 0:
        raise ValueError(f"factorial of a negative order {j}")
    return math.inf if j > 170 else float(math.factorial(j))


def factorials(order: int, like: Tensor) -> Tensor:
    """``[0!, 1!, ..., order!]`` as a 1-D tensor with ``like``'s dtype and device.

    Computed as a cumulative product in float64, then cast (float32 gives inf past 34!).
    """
    f = torch.arange(order + 1, dtype=torch.float64, device=like.device).clamp_min(1.0).cumprod(0)
    return f.to(like.dtype)


def _overflows(j: int, dtype: torch.dtype) -> bool:
    """Whether ``j!`` is past the largest finite number of ``dtype`` (float32: j >= 35)."""
    info = torch.finfo(dtype)
    return factorial(j) > info.max and dtype != torch.float64


def scale_to_derivatives(c: Tensor, dim: int = 0) -> Tensor:
    """Normalised coefficients -> derivatives: slot ``j`` along ``dim`` times ``j!`` (eq. (32)).

    Where ``j!`` overflows a lower-precision dtype the product is formed in float64 (the
    derivative itself is often representable although ``j!`` is not).
    """
    order = c.shape[dim] - 1
    if _overflows(order, c.dtype):
        return scale_to_derivatives(c.to(torch.float64), dim).to(c.dtype)
    f = factorials(order, c)
    return c * f.reshape((-1,) + (1,) * (c.ndim - 1 - dim % c.ndim))


def scale_to_coeffs(d: Tensor, dim: int = 0) -> Tensor:
    """Derivatives -> normalised coefficients: slot ``j`` along ``dim`` divided by ``j!``.

    Where ``j!`` overflows a lower-precision dtype the quotient is formed in float64 (``d / inf``
    would be 0 although ``d / j!`` is often representable).
    """
    order = d.shape[dim] - 1
    if _overflows(order, d.dtype):
        return scale_to_coeffs(d.to(torch.float64), dim).to(d.dtype)
    f = factorials(order, d)
    return d / f.reshape((-1,) + (1,) * (d.ndim - 1 - dim % d.ndim))


def constant(x: Tensor, order: int) -> Tensor:
    """Coefficient stack of a constant: ``x`` in slot 0, zeros above.

    Args:
        x: (*shape) value.
        order: truncation order K.

    Returns:
        (K+1, *shape) coefficients.
    """
    return torch.cat([x.unsqueeze(0), x.new_zeros((order,) + x.shape)], 0)


@functools.lru_cache(maxsize=64)
def _pair_index(order: int, device: torch.device) -> tuple[Tensor, Tensor, Tensor]:
    """Index pairs (p, q) with p + q <= K, and their sum: the terms of a Cauchy product."""
    p, q = zip(*[(p, q) for p in range(order + 1) for q in range(order + 1 - p)])
    with building_constants():  # kept: plain tensors whatever this call's mode
        pi = torch.tensor(p, device=device)
        qi = torch.tensor(q, device=device)
        return pi, qi, pi + qi


# Above this many elements per coefficient, a Python loop over the (K+1)(K+2)/2 coefficient
# pairs beats the single gathered call: the gather copies every operand (K+2)/2 times and the
# index_add is memory-bound, while the loop's kernels each stream the data once. Measured on a
# 2-core x86 CPU (benchmarks/bench_ops.py): at 1e5 elements the loop is ~20x faster for mul and
# ~1.5x for batched 4x4 matmul; at 1 element the gathered call is ~5x faster.
_LOOP_THRESHOLD = 4096


def bilinear(f: Callable[[Tensor, Tensor], Tensor], a: Tensor, b: Tensor) -> Tensor:
    """Cauchy product of a bilinear map: ``c_j = sum_{p+q=j} f(a_p, b_q)`` (eq. (14)).

    For small operands all (K+1)(K+2)/2 coefficient pairs go through ``f`` in one batched call
    (the pair index is a leading batch axis that ``f`` must broadcast over) and are summed into
    their orders with one ``index_add``; for large operands a loop over the pairs is faster.

    Args:
        f: bilinear function of two tensors that broadcasts over leading dimensions
            (``torch.mul``, ``torch.matmul``, a cross product over the last axis, ...).
        a: (K+1, *sa) coefficients.
        b: (K+1, *sb) coefficients, same K.

    Returns:
        (K+1, *f(sa, sb)) coefficients.
    """
    order = a.shape[0] - 1
    if max(a[0].numel(), b[0].numel()) > _LOOP_THRESHOLD:
        # slices keep a length-1 leading axis: ``f`` may index it (an einsum's order letter);
        # one split per operand, whose backward is one concatenation (a slice's backward
        # writes a zero-filled gradient of the whole stack, once per slice)
        sa, sb = a.split(1), b.split(1)
        out = []
        for j in range(order + 1):
            acc = f(sa[0], sb[j])
            for p in range(1, j + 1):
                acc = acc + f(sa[p], sb[j - p])
            out.append(acc)
        return torch.cat(out, 0)
    pi, qi, si = _pair_index(order, a.device)
    terms = f(a[pi], b[qi])
    # -0.0 is the exact identity of addition (0.0 + -0.0 would turn a product's -0.0 into 0.0)
    out_t = terms.new_full((order + 1,) + terms.shape[1:], -0.0)
    return out_t.index_add(0, si, terms)


def mul(a: Tensor, b: Tensor) -> Tensor:
    """Elementwise product of two series (broadcasting), eq. (14)."""
    return bilinear(torch.mul, a, b)


def matmul(a: Tensor, b: Tensor) -> Tensor:
    """Matrix product of two matrix series: ``C_j = sum_p A_p @ B_(j-p)``."""
    return bilinear(torch.matmul, a, b)


def _zmul(a: Tensor, b: Tensor) -> Tensor:  # an exact zero factor is an absent term: 0 * inf = 0
    return torch.where((a == 0) | (b == 0), 0.0, a * b)


def div(a: Tensor, b: Tensor) -> Tensor:
    """Quotient series ``a / b`` by the recurrence ``b_0 c_j = a_j - sum_{p<j} c_p b_(j-p)``.

    A zero primal in ``b`` follows torch's convention for ``x / 0`` (inf or nan), in every
    coefficient that depends on it.
    """
    order = a.shape[0] - 1
    a_, b_ = a.unbind(0), b.unbind(0)  # see _UNBIND
    b0 = b_[0]
    out: list[Tensor] = []
    for j in range(order + 1):
        acc = a_[j]
        for p in range(j):
            acc = acc - out[p] * b_[j - p]
        out.append(acc / b0)
    return torch.stack(torch.broadcast_tensors(*out), 0)


def reciprocal(b: Tensor) -> Tensor:
    """``1 / b`` (series)."""
    one = constant(torch.ones_like(b[0]), b.shape[0] - 1)
    return div(one, b)


def exp(x: Tensor) -> Tensor:
    """``exp(x)`` from ``y' = y x'``: ``j y_j = sum_{p=1..j} p x_p y_(j-p)``."""
    order = x.shape[0] - 1
    xs = x.unbind(0)  # see _UNBIND
    out = [torch.exp(xs[0])]
    for j in range(1, order + 1):
        acc = _total(p * xs[p] * out[j - p] for p in range(1, j + 1))
        out.append(acc / j)
    return torch.stack(out, 0)


def log(x: Tensor) -> Tensor:
    """``log(x)`` on the ratios ``u = x / x_0``: ``y_j = u_j - (1/j) sum_{p<j} p y_p u_(j-p)``.

    The ratios keep ``log(1e300 + 1e305 e)`` finite (``y_p x_(j-p)`` overflows although every
    coefficient, ``(-1)^(j+1) 1e5^j / j``, is representable).
    """
    x0 = x[0]
    out = [torch.log(x0)]
    u = (x[1:] / x0).unbind(0)  # see _UNBIND
    for j in range(1, x.shape[0]):
        acc = u[j - 1]
        for p in range(1, j):
            acc = acc - ((p / j) * out[p]) * u[j - p - 1]
        out.append(acc)
    return torch.stack(torch.broadcast_tensors(*out), 0)


def _trig_pair(x: Tensor, hyperbolic: bool) -> tuple[Tensor, Tensor]:
    # s' = c x', c' = -/+ s x': the pair is propagated together, as in jet's sin/cos rule.
    order = x.shape[0] - 1
    xs = x.unbind(0)  # see _UNBIND
    if hyperbolic:
        s, c = [torch.sinh(xs[0])], [torch.cosh(xs[0])]
    else:
        s, c = [torch.sin(xs[0])], [torch.cos(xs[0])]
    sign = 1.0 if hyperbolic else -1.0
    px = [p * xs[p] for p in range(order + 1)]
    for j in range(1, order + 1):
        sj = _total(px[p] * c[j - p] for p in range(1, j + 1)) / j
        cj = sign * _total(px[p] * s[j - p] for p in range(1, j + 1)) / j
        s.append(sj)
        c.append(cj)
    return torch.stack(s, 0), torch.stack(c, 0)


def sin_cos(x: Tensor) -> tuple[Tensor, Tensor]:
    """``(sin x, cos x)`` as series."""
    return _trig_pair(x, hyperbolic=False)


def sinh_cosh(x: Tensor) -> tuple[Tensor, Tensor]:
    """``(sinh x, cosh x)`` as series."""
    return _trig_pair(x, hyperbolic=True)


def _pow_at_zero(x1: Tensor, r: float | Tensor, order: int) -> list[Tensor]:
    """Coefficients ``1..K`` of ``x ** r`` at a zero primal (``x = x1 e + ...``, real ``r``).

    ``x ** r = O(e^r)``: coefficients ``j < r`` are 0, those ``j > r`` ``binom(r, j) sign(x1)^j
    inf`` (NaN where ``x1 == 0``; ``j == r`` is an integer exponent, for :func:`pow_int`).
    Detached: an infinite value has no gradient, an untaken ``where`` branch must make no NaN.
    """
    rt = torch.as_tensor(r, dtype=x1.dtype, device=x1.device)
    s1 = torch.sign(x1.detach())
    falling = torch.ones_like(rt)
    out = []
    for j in range(1, order + 1):
        falling = falling * (rt - (j - 1))
        big = torch.sign(falling) * s1**j * math.inf
        out.append(torch.where(j < rt, torch.zeros_like(big), big))
    return out


def _concrete(t: Tensor) -> bool:
    """Whether ``t``'s values may decide a Python branch: eager, not inside a ``torch.func``
    transform or a trace (``torch.compile``, fake tensors)."""
    if torch.compiler.is_compiling() or torch._subclasses.fake_tensor.is_fake(t):
        return False
    wrapped = getattr(torch._C._functorch, "is_functorch_wrapped_tensor", None)
    return wrapped is None or not wrapped(t)


def _pow_faa(x: Tensor, x0: Tensor, r: float | Tensor) -> list[Tensor]:
    """Coefficients ``1..K`` of ``x ** r``: ``sum_k binom(r, k) x0^(r-k) [(x - x0)^k]_j``.

    Faa di Bruno, no ratio ``x_p / x_0``: the rare path of a subnormal or non-finite primal
    (``sqrt(1e-310 + e)``: coefficient 1 is 5e154, the ratio overflows; ``sqrt(inf + e)``: 0,
    not ``0 * inf``). Exact zero coefficients are absent terms (as nested jvp skips a zero
    tangent); a constant keeps ``0 * f'(x_0)``.
    """
    order, rt = x.shape[0] - 1, torch.as_tensor(r, dtype=x.dtype, device=x.device)
    xt = torch.cat([torch.zeros_like(x[:1]), x[1:]], 0)
    binom, pk, out = torch.ones_like(rt), xt, [torch.zeros_like(x[0])] * order
    zk: list[Tensor] = []
    const = (x[1:] == 0).all(0)  # a constant: sum_(k<=j) 0 * f^(k)(x0), as jvp of a zero tangent
    neg = (x0 < 0) & (rt != torch.round(rt))  # -inf: nan, as torch's sqrt'(-inf) (not pow's 0)
    for k in range(1, order + 1):
        pk, binom = pk if k == 1 else mul(pk, xt), binom * (rt - (k - 1)) / k
        ak = torch.where(neg, math.nan, binom * torch.pow(x0, rt - k))
        zk.append(ak * 0 if k == 1 else zk[-1] + ak * 0)
        for j in range(k, order + 1):
            out[j - 1] = out[j - 1] + _zmul(ak, pk[j])
    return [torch.where(const, z, o) for z, o in zip(zk, out)]


def _pow_normal(lo: float, top: float, rs: list, fi: torch.finfo) -> bool:
    """Whether ``|x| ** r`` is normal for all ``lo <= |x| <= top`` and ``r`` between the
    ``rs`` (``r log2 |x|`` is extreme at a corner; NaN fails the comparisons)."""
    ends = [float(v) * math.log2(b) for v in rs for b in (lo, top)]
    return all(math.log2(fi.tiny) <= e < math.log2(fi.max) for e in ends)


def _pow_series(x: Tensor, r: float | Tensor, odd_at_neg_zero: bool = False) -> Tensor:
    """``x ** r`` by the recurrence ``j y_j = sum_{p=1..j} (r p - (j - p)) (x_p / x_0) y_(j-p)``.

    The ratios ``x_p / x_0`` come first: ``x_p y_(j-p)`` overflows for a base near 1e300
    although every coefficient is representable, while ``x_p / x_0`` is ~1 in sensible inputs.

    Rare paths (one check of the primal): a zero primal takes :func:`_pow_at_zero` (negated
    at -0.0 if ``odd_at_neg_zero``), a subnormal or non-finite one, or one whose power
    ``|x_0| ** r`` is not a normal number (``(1e-300 + e) ** 1.5``: the recurrence's ``y_0``
    underflows to 0, coefficient 1 is 1.5e-150), :func:`_pow_faa`; the recurrence runs on a
    base whose special primals are 1 (double ``where``: no 0/0 anywhere).
    """
    order, x0, fi = x.shape[0] - 1, x[0], torch.finfo(x.dtype)
    a0 = torch.abs(x0.detach())
    rd, guarded, one = r.detach() if isinstance(r, Tensor) else None, True, x0.new_ones(())
    if _concrete(x0) and (rd is None or _concrete(rd)):  # one read of the extremes (NaN too)
        ext = [*torch.aminmax(a0)] if a0.numel() else [one, one]
        if rd is not None:
            ext += [*torch.aminmax(rd.to(a0.dtype))] if rd.numel() else [one, one]
        lims = torch.stack(ext).tolist()
        lo, top = lims[:2]
        guarded = not (
            fi.tiny <= lo and top <= fi.max and _pow_normal(lo, top, lims[2:] or [r], fi)
        )
    normal = None
    if guarded:  # the base and its power are normal numbers (docstring)
        y0 = torch.pow(a0, rd if rd is not None else r)
        normal = (a0 >= fi.tiny) & (a0 <= fi.max) & (y0 >= fi.tiny) & (y0 <= fi.max)
    safe = torch.where(normal, x0, torch.ones_like(x0)) if normal is not None else x0
    u = (x / safe).unbind(0)  # see _UNBIND
    out = [torch.pow(safe, r)]
    for j in range(1, order + 1):
        acc = _total((r * p - (j - p)) * u[p] * out[j - p] for p in range(1, j + 1))
        out.append(acc / j)
    if not guarded or not order:  # (order 0: compose_derivative's f')
        return torch.stack(torch.broadcast_tensors(torch.pow(x0, r), *out[1:]), 0)
    zero, special = x0 == 0, safe != x0  # (NaN != 1 too)
    at0 = _pow_at_zero(x[1], r, order)
    if odd_at_neg_zero:  # torch: sqrt'(-0.0) = 1 / (2 * -0.0) = -inf, rsqrt'(-0.0) = +inf
        at0 = [torch.where(torch.signbit(x0), -a, a) for a in at0]
    faa = _pow_faa(x, torch.where(zero, torch.ones_like(x0), x0), r)
    ys = [torch.where(zero, z, torch.where(special, f, y)) for z, f, y in zip(at0, faa, out[1:])]
    return torch.stack(torch.broadcast_tensors(torch.pow(x0, r), *ys), 0)


def pow_scalar(x: Tensor, r: float, odd_at_neg_zero: bool = False) -> Tensor:
    """``x ** r`` for a real exponent, from ``x y' = r x' y`` (see :func:`_pow_series`).

    At a zero primal the coefficients ``j < r`` are 0 and those past ``r`` are infinite (as
    torch's derivatives of ``x ** r`` at 0); integer exponents belong to :func:`pow_int`, which
    is exact there. ``odd_at_neg_zero``: those change sign at -0.0 (torch's ``sqrt``/``rsqrt``).
    """
    return _pow_series(x, r, odd_at_neg_zero)


def pow_int(x: Tensor, n: int) -> Tensor:
    """``x ** n`` for an integer ``n`` by repeated squaring (exact also at a zero primal)."""
    if n < 0:
        # not 1 / x ** -n: (inf + e) ** 2 is inf + inf e, whose reciprocal is NaN from e on
        return pow_int(reciprocal(x), -n)
    result: Tensor | None = None
    base = x
    while n:
        if n & 1:
            result = base if result is None else mul(result, base)
        n >>= 1
        if n:
            base = mul(base, base)
    if result is None:
        return constant(torch.ones_like(x[0]), x.shape[0] - 1)
    return result


def derivative_series(x: Tensor) -> Tensor:
    """Series of ``dx/dt`` truncated to order K-1: entry m is ``(m+1) x_(m+1)``."""
    order = x.shape[0] - 1
    scale = torch.arange(1, order + 1, dtype=x.dtype, device=x.device)
    return x[1:] * scale.reshape((order,) + (1,) * (x.ndim - 1))


def integrate(f0: Tensor, g: Tensor) -> Tensor:
    """Series ``y`` with ``y_0 = f0`` and ``dy/dt = g``: ``y_j = g_(j-1) / j``.

    Args:
        f0: (*shape) primal of the result.
        g: (K, *shape) series of the derivative, order K-1.
    """
    order = g.shape[0]
    scale = torch.arange(1, order + 1, dtype=g.dtype, device=g.device)
    g = g / scale.reshape((order,) + (1,) * (g.ndim - 1))
    f0, g0 = torch.broadcast_tensors(f0, g[0])
    return torch.cat([f0.unsqueeze(0), torch.broadcast_to(g, (order,) + g0.shape)], 0)


def compose_derivative(x: Tensor, f0: Tensor, fprime: Callable[[Tensor], Tensor]) -> Tensor:
    """``f(x)`` for an ``f`` known by its derivative: ``d f(x)/dt = f'(x) x'`` (eq. (16)).

    ``fprime`` maps a series of order K-1 to the series of ``f'`` at it; only orders up to K-1
    of ``f'(x)`` are needed because ``x'`` starts at order 0 and the product is integrated once.

    Args:
        x: (K+1, *shape) argument series.
        f0: (*shape) ``f(x_0)``.
        fprime: kernel for ``f'`` on coefficient stacks.
    """
    order = x.shape[0] - 1
    if order == 0:
        return f0.unsqueeze(0)
    dx = derivative_series(x)
    g = mul(fprime(x[:order]), dx)
    return integrate(f0, g)


def pow_tensor(x: Tensor, r: Tensor) -> Tensor:
    """``x ** r`` for a plain exponent tensor ``r`` (broadcasting against ``x``'s shape).

    The primal is ``torch.pow`` (so a negative base with an integer exponent is exact and with a
    non-integer one NaN, as in torch). Higher coefficients come from ``x y' = r x' y`` (valid
    for any nonzero base; at a zero base see :func:`_pow_at_zero`); where ``r`` is an integer in
    [0, max(64, K)] they come from repeated squaring instead, which is also exact at a zero base.

    Args:
        x: (K+1, *shape) base series.
        r: (*shape_r) real exponents.
    """
    y = _pow_series(x, r)
    small = (r == torch.round(r)) & (r >= 0) & (r <= max(64, x.shape[0] - 1))
    for n in torch.unique(r[small]).tolist():
        y = torch.where(r == n, pow_int(x, int(n)), y)
    return torch.cat([torch.pow(x[0], r).expand(y.shape[1:]).unsqueeze(0), y[1:]], 0)


def inv(a: Tensor) -> Tensor:
    """Inverse of a matrix series with invertible primal.

    ``X_0 = A_0^-1``, ``X_j = -X_0 sum_{p=1..j} A_p X_(j-p)``: the nilpotent part makes the
    Neumann series finite.

    Args:
        a: (K+1, ..., m, m) coefficients.
    """
    order = a.shape[0] - 1
    a_ = a.unbind(0)  # see _UNBIND
    x0 = torch.linalg.inv(a_[0])
    out = [x0]
    for j in range(1, order + 1):
        acc = _total(a_[p] @ out[j - p] for p in range(1, j + 1))
        out.append(-(x0 @ acc))
    return torch.stack(out, 0)


def solve(a: Tensor, b: Tensor) -> Tensor:
    """Solve ``A X = B`` for matrix series with invertible primal ``A_0``.

    ``A_0 X_j = B_j - sum_{p=1..j} A_p X_(j-p)``, one LU factorisation of ``A_0`` reused for all
    orders.

    Args:
        a: (K+1, ..., m, m) coefficients.
        b: (K+1, ..., m, k) coefficients.
    """
    order = a.shape[0] - 1
    a_, b_ = a.unbind(0), b.unbind(0)  # see _UNBIND
    lu, piv = torch.linalg.lu_factor(a_[0])
    out: list[Tensor] = []
    for j in range(order + 1):
        acc = b_[j]
        for p in range(1, j + 1):
            acc = acc - a_[p] @ out[j - p]
        out.append(torch.linalg.lu_solve(lu, piv, acc))
    return torch.stack(torch.broadcast_tensors(*out), 0)


def sin_1mcos_nilpotent(x: Tensor) -> tuple[Tensor, Tensor]:
    """Series of ``sin x`` and ``1 - cos x`` for a nilpotent ``x`` (no e^0 term), eq. (31).

    The chains' increment series (Theorem 2, ``exp(J dq) - I = sin(dq) J + (1 - cos dq) J^2``).
    With ``x_0 = 0``, ``s' = (1 - d) x'`` and ``s^2 + (1 - d)^2 = 1`` give the recurrence::

        s_m = x_m - sum_(i=1..m-2) (i/m) x_i d_(m-i),    d_m = (1/2) sum_(i+j=m) (s_i s_j + d_i d_j)

    (``s_1 = x_1``, ``s_2 = x_2``, ``d_1 = 0``). The buffered Theorem-2 plan of
    :mod:`torch_hyper.chain` runs exactly this recurrence as a list of in-place ops.

    Unlike the other kernels this one takes and returns the coefficients 1..K only: slot 0 of a
    nilpotent number is zero by definition and is not stored.

    Args:
        x: (K, ...) coefficients 1..K of the argument.

    Returns:
        ``(s, d)``: (K, ...) coefficients 1..K of ``sin x`` and of ``1 - cos x``.
    """
    order = x.shape[0]
    xs = x.unbind(0)  # see _UNBIND
    s: list[Tensor] = []
    d: list[Tensor] = []
    for m in range(1, order + 1):
        sm = xs[m - 1]
        for i in range(1, m - 1):
            sm = sm - (i / m) * xs[i - 1] * d[m - i - 1]
        s.append(sm)
        if m == 1:
            d.append(torch.zeros_like(xs[0]))
            continue
        dm = _total(s[i - 1] * s[m - i - 1] for i in range(1, m))
        if m >= 4:
            dm = dm + _total(d[i - 1] * d[m - i - 1] for i in range(2, m - 1))
        d.append(0.5 * dm)
    return torch.stack(s, 0), torch.stack(d, 0)
