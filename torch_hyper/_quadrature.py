"""Quadrature over sampled time: the reductions every penalty shares (losses, dynamics).

* :func:`time_integral`, :func:`reduce_samples`: trapezoid / Simpson / mean over samples;
* :func:`sample_weights`: the same reductions as constant per-sample weights (they are linear);
* the fused penalties built on them (:func:`squared_derivative_sum`,
  :func:`squared_point_derivative_sum`, :func:`limit_hinge_sum`): derivative, square, hinge and
  reduction of a plain coefficient stack as one ``autograd.Function`` each, which
  :mod:`torch_hyper.losses` uses in eager mode.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import torch
import torch.autograd.forward_ad as fwAD
from torch import Tensor

from . import _series as S
from ._constants import building_constants
from ._tensor import HyperTensor

__all__ = [
    "REDUCTIONS",
    "time_integral",
    "reduce_samples",
    "sample_weights",
    "fusable",
    "squared_derivative_sum",
    "squared_point_derivative_sum",
    "limit_hinge_sum",
    "relative_hinge",
]

REDUCTIONS = ("mean", "trapezoid", "simpson")


def time_integral(
    values: Tensor,
    times: Tensor | None = None,
    *,
    dt: float | None = None,
    dim: int = 0,
    rule: str = "trapezoid",
) -> Tensor:
    """Integral of sampled values over time along one axis.

    Args:
        values: (..., N, ...) samples, time along ``dim``.
        times: (N,) sample times (increasing). Give ``times`` or ``dt``.
        dt: uniform spacing, instead of ``times``.
        dim: time axis of ``values``.
        rule: ``"trapezoid"`` (any grid) or ``"simpson"`` (composite Simpson, uniform grid,
            odd N >= 3).

    Returns:
        ``values`` with axis ``dim`` integrated out.

    Raises:
        ValueError: neither or both of ``times``/``dt``, a length mismatch, a non-uniform or
            even-length grid for Simpson, an unknown rule.
    """
    if isinstance(values, HyperTensor):
        raise TypeError("time_integral takes plain sampled values (e.g. x.derivative(j) ** 2)")
    if values.ndim == 0:
        raise ValueError("values must have a time axis")
    if not -values.ndim <= dim < values.ndim:
        raise IndexError(f"dim {dim} is out of range for values of {values.ndim} axes")
    n = values.shape[dim]
    times, h = _check_grid(n, times, dt, dim, rule, values.dtype, values.device)
    if rule == "trapezoid":
        if times is not None:
            return torch.trapezoid(values, times, dim=dim)
        return torch.trapezoid(values, dx=h, dim=dim)
    w = _simpson_weights(n, values.dtype, values.device)
    along = values if values.ndim == 1 else values.movedim(dim, -1)
    return torch.matmul(along, w) * (h / 3.0)


def _check_grid(
    n: int,
    times: Tensor | None,
    dt: float | None,
    dim: int,
    rule: str,
    dtype: torch.dtype,
    device: torch.device,
) -> tuple[Tensor | None, Any]:
    """Validate a grid of ``n`` samples for ``rule``: ``(times as a tensor or None, step)``.

    The step is ``dt``, or for Simpson on ``times`` their mean spacing (0.0 for trapezoid on
    ``times``, which uses the times themselves): a float, or a 0-d tensor where ``times``
    requires grad (the integral depends on the times through the step).
    """
    if (times is None) == (dt is None):
        raise ValueError("give exactly one of times (N,) or dt (uniform spacing)")
    # the stamps carry the rounding of the coarser of their own dtype and the values'
    given = times.dtype if isinstance(times, Tensor) and times.is_floating_point() else dtype
    eps = max(torch.finfo(given).eps, torch.finfo(dtype).eps)
    if times is not None:
        times = torch.as_tensor(times, dtype=dtype, device=device)
        if times.ndim != 1 or times.shape[0] != n:
            raise ValueError(f"times must have shape ({n},) to match values along dim {dim}")
        if n >= 2 and not bool((times[1:] > times[:-1]).all()):
            raise ValueError("times must be strictly increasing")
    elif not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    if rule == "trapezoid":
        if n < 2:
            raise ValueError("the trapezoid rule needs at least 2 samples")
        return times, 0.0 if times is not None else float(dt)  # type: ignore[arg-type]
    if rule == "simpson":
        if n < 3 or n % 2 == 0:
            raise ValueError(f"Simpson's rule needs an odd number >= 3 of samples, got {n}")
        if times is not None:
            steps = times[1:] - times[:-1]
            mean = steps.mean()
            h = float(mean.detach())
            _check_uniform(times, eps)
            return times, mean if times.requires_grad else h
        return None, float(dt)  # type: ignore[arg-type]
    raise ValueError(f"rule must be 'trapezoid' or 'simpson', got {rule!r}")


#: relative tolerance of a step of a Simpson grid against the mean step (besides the rounding
#: of the time stamps, :func:`_check_uniform`)
GRID_RTOL = 1e-9
#: how many ulps of the largest time stamp a step may be off: the rounding of two stamps, and
#: of ``torch.linspace``/``arange`` in their dtype (float32 grids are off by up to ~3 ulps)
GRID_ULPS = 8.0


def _check_uniform(times: Tensor, eps: float) -> None:
    """Refuse a grid whose steps are not uniform: every step within ``GRID_RTOL`` of the mean
    step, plus ``GRID_ULPS`` ulps (``eps``: of the stamps' precision) of the largest stamp
    ``max |t|``, so the test is relative to the grid (steps of 1e-9 s, or stamps near 1.7e9 s,
    are judged at their own scale, not against an absolute tolerance).

    Raises:
        ValueError: naming the worst step and the mean step.
    """
    t = times.detach()
    steps = t[1:] - t[:-1]
    mean = steps.mean()
    dev = (steps - mean).abs()
    worst = dev.max()
    tol = GRID_RTOL * mean.abs() + GRID_ULPS * eps * t.abs().max()
    if not bool(worst <= tol):  # one synchronisation; the message's values only on failure
        k = int(dev.argmax())
        raise ValueError(
            "Simpson's rule here needs a uniform grid; use 'trapezoid' (step "
            f"{k}: {float(steps[k])!r} against the mean step {float(mean)!r}, off by more than "
            f"{GRID_RTOL:g} relative plus {GRID_ULPS:g} ulps of max|t|)"
        )


def _simpson_ones(n: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    w = torch.ones(n, dtype=dtype, device=device)
    w[1:-1:2] = 4.0
    w[2:-1:2] = 2.0
    return w


@functools.lru_cache(maxsize=64)
def _cached_simpson_weights(n: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    with building_constants():  # kept: a plain tensor whatever this call's mode
        return _simpson_ones(n, dtype, device)


def _simpson_weights(n: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    """``[1, 4, 2, 4, ..., 2, 4, 1]`` (n,); cached (read-only use) outside compile/inference."""
    if torch.compiler.is_compiling() or torch.is_inference_mode_enabled():
        return _simpson_ones(n, dtype, device)
    return _cached_simpson_weights(n, dtype, device)


def _check_mean(times: Tensor | None, dt: float | None) -> None:
    if times is not None or dt is not None:
        given = "times" if times is not None else f"dt={dt!r}"
        raise ValueError(
            f"reduction='mean' averages over the samples and takes no time grid, got {given}: "
            "pass reduction='trapezoid' or 'simpson' to integrate over time, or drop it"
        )


def reduce_samples(
    per_sample: Tensor,
    reduction: str,
    times: Tensor | None,
    dt: float | None,
    time_dim: int,
) -> Tensor:
    """Per-sample values (...) -> scalar: mean, or time integral then mean.

    ``"mean"`` is the plain mean over every sample and batch axis (``per_sample.mean()``):
    no time grid, every sample weighs the same whatever its spacing, and the value is not an
    integral (it has the units of the per-sample values, not those times seconds). The
    integrating rules integrate along ``time_dim`` (:func:`time_integral` on ``times`` or
    ``dt``) and then average the other axes.

    Raises:
        ValueError: ``times`` or ``dt`` with ``"mean"`` (it would ignore them: a mean where an
            integral was meant, off by the duration); see :func:`time_integral` for the rest.
    """
    if reduction == "mean":
        _check_mean(times, dt)
        return per_sample.mean()
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    if per_sample.ndim == 0:
        raise ValueError(f"reduction {reduction!r} needs samples with a time axis")
    integral = time_integral(per_sample, times, dt=dt, dim=time_dim, rule=reduction)
    return integral if integral.ndim == 0 else integral.mean()


def sample_weights(
    shape: torch.Size,
    reduction: str,
    times: Tensor | None,
    dt: float | None,
    time_dim: int,
    dtype: torch.dtype,
    device: torch.device,
) -> Tensor:
    """Constant weights ``W`` with ``reduce_samples(x, ...) == (x * W).sum()`` for x of ``shape``.

    Every reduction is linear in the per-sample values: ``"mean"`` weighs each sample by
    ``1/numel``; the integrating rules weigh sample i along ``time_dim`` by the rule's weight
    (trapezoid: ``(t_(i+1) - t_(i-1)) / 2``, halved steps at the ends; Simpson:
    ``h/3 [1, 4, 2, ..., 4, 1]``), divided by the number of the other samples (their mean).
    Raises exactly where :func:`reduce_samples` does. For a fused penalty that applies the
    reduction inside its own backward; differentiated ``times`` need :func:`reduce_samples`.

    Args:
        shape: batch shape of the per-sample values.
        reduction, times, dt: as in :func:`reduce_samples`.
        time_dim: the time axis, in ``range(len(shape))`` (any value for ``"mean"``).
        dtype, device: of the weights.

    Returns:
        0-d (``"mean"``) or a tensor of ``len(shape)`` axes, the time axis of length N and
        the others 1; not differentiable (do not modify it: it may be cached).
    """
    cacheable = times is None and (dt is None or type(dt) in (int, float))
    if cacheable and not (torch.compiler.is_compiling() or torch.is_inference_mode_enabled()):
        return _cached_sample_weights(tuple(shape), reduction, None, dt, time_dim, dtype, device)
    return _sample_weights(tuple(shape), reduction, times, dt, time_dim, dtype, device)


def _sample_weights(
    shape: tuple[int, ...],
    reduction: str,
    times: Tensor | None,
    dt: float | None,
    time_dim: int,
    dtype: torch.dtype,
    device: torch.device,
) -> Tensor:
    if reduction == "mean":
        _check_mean(times, dt)
        return torch.full((), 1.0 / max(math.prod(shape), 1), dtype=dtype, device=device)
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    if len(shape) == 0:
        raise ValueError(f"reduction {reduction!r} needs samples with a time axis")
    n = shape[time_dim]
    grid, h = _check_grid(n, times, dt, time_dim, reduction, dtype, device)
    with torch.no_grad():
        if reduction == "trapezoid" and grid is not None:
            steps = grid[1:] - grid[:-1]
            w = torch.zeros(n, dtype=dtype, device=device)
            w[1:] += steps
            w[:-1] += steps
            w = w * 0.5
        elif reduction == "trapezoid":
            w = torch.full((n,), h, dtype=dtype, device=device)
            w[0] = w[-1] = 0.5 * h
        else:
            w = _simpson_weights(n, dtype, device) * (h / 3.0)
        others = math.prod(shape) // n if n else 1
        if others > 1:
            w = w / others
    view = [1] * len(shape)
    view[time_dim] = n
    return w.reshape(view)


@functools.lru_cache(maxsize=64)
def _cached_sample_weights(*args: Any) -> Tensor:
    """:func:`_sample_weights` for hashable arguments (``times`` None, ``dt`` a Python number),
    kept as a plain tensor whatever the mode of the call that made it."""
    with building_constants():
        return _sample_weights(*args)


# -- fused penalties: derivative, square, weights and reduction as one autograd node --------------
#
# A penalty ``reduce(sum_k w_k (x_k^(j))^2)`` built op by op records about ten autograd nodes
# (select, scale, square, weights, sum, the rule's product, ...), each a few microseconds forward
# and backward: at the sizes of an optimiser's time grid (~100 samples) that is more than the
# arithmetic. The reduction is linear (:func:`sample_weights`), so the whole penalty is
# ``sum_b W_b |d_b|^2`` and its gradient is ``2 W_b d_b`` times the derivative's own Jacobian:
# one ``autograd.Function`` each. Their backward uses differentiable ops on the saved inputs, so
# double backward (``create_graph=True``) is exact; ``torch.func`` transforms, forward-mode AD
# and ``torch.compile`` take the op-by-op route instead (:func:`fusable`).


def fusable(*ts: Tensor | None) -> bool:
    """Whether the fused penalties may run on these (plain, real) tensors.

    False under ``torch.compile`` tracing, for tensors wrapped by a ``torch.func`` transform,
    carrying a forward-mode tangent, or of a non-real dtype: those take the op-by-op route.
    """
    if torch.compiler.is_compiling():
        return False
    wrapped = torch._C._functorch.is_functorch_wrapped_tensor
    for t in ts:
        if t is None:
            continue
        if not t.is_floating_point() or wrapped(t) or fwAD.unpack_dual(t).tangent is not None:
            return False
    return True


class _SquaredDerivative(torch.autograd.Function):
    """``sum_b W_b sum_k w_k d_(b,k)^2`` with ``d = j! coeffs[j]`` (derivative j, eq. (32))."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, coeffs: Tensor, comp: Tensor | None, weights: Tensor, j: int
    ) -> Tensor:
        value, d = _derivative_terms(coeffs, comp, weights, j)
        ctx.save_for_backward(coeffs, comp, weights)
        ctx.j, ctx.d = j, d
        return value

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, None, None, None]:
        coeffs, comp, weights = ctx.saved_tensors
        j = ctx.j
        if not ctx.needs_input_grad[0]:
            return None, None, None, None
        f = S.factorial(j)
        d = coeffs[j] * f if torch.is_grad_enabled() else ctx.d  # create_graph: differentiable
        gd = d * (g * weights).unsqueeze(-1) * (2.0 * f)
        if comp is not None:
            gd = gd * comp
        gc = coeffs.new_zeros(coeffs.shape)
        gc[j] = gd
        return gc, None, None, None


def _derivative_terms(
    coeffs: Tensor, comp: Tensor | None, weights: Tensor, j: int
) -> tuple[Tensor, Tensor]:
    """``(value, d)`` of :func:`squared_derivative_sum`, ``d = j! coeffs[j]``."""
    d = coeffs[j] * S.factorial(j)
    sq = d * d if comp is None else d * d * comp
    return (sq.sum(-1) * weights).sum(), d


class _SquaredPointDerivative(torch.autograd.Function):
    """``sum_b W_b |d_b|^2`` with ``d = j! coeffs[j] [r; 1]``: derivative j of a body point.

    ``coeffs`` (K+1, *B, 3, 4) is a hyper-state's stack (``h [r; 1]``, eqs. (45)-(46)), ``src``
    the point ``r`` (*B, 3) or (``from_pose``) the pose (*B, 4, 4) whose translation is ``r``.
    The forward is three batched ops (:func:`_point_terms`); the backward writes the cotangent
    of coefficient j straight into its slice of a zero stack.
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, coeffs: Tensor, src: Tensor, weights: Tensor, j: int, from_pose: bool
    ) -> Tensor:
        value, wd, cj, r = _point_terms(coeffs, src, weights, j, from_pose)
        ctx.save_for_backward(coeffs, src, weights)
        ctx.j, ctx.from_pose, ctx.wd, ctx.cj, ctx.r = j, from_pose, wd, cj, r
        return value

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, Tensor | None, None, None, None]:
        coeffs, src, weights = ctx.saved_tensors
        j, from_pose = ctx.j, ctx.from_pose
        if torch.is_grad_enabled():  # create_graph: recompute from the inputs, differentiably
            _, wd, cj, r = _point_terms(coeffs, src, weights, j, from_pose)
        else:
            wd, cj, r = ctx.wd, ctx.cj, ctx.r
        f = S.factorial(j)
        gd = wd * (g * (2.0 * f * f))  # (Bf, 3, 1): cotangent of coeffs[j] [r; 1]
        g_coeffs = g_src = None
        if ctx.needs_input_grad[0]:
            g_coeffs = coeffs.new_zeros(coeffs.shape)
            if torch.is_grad_enabled():  # differentiable writes (double backward)
                g_coeffs[j] = torch.cat([gd * r.mT, gd], -1).view(coeffs.shape[1:])
            else:
                gj = g_coeffs[j].view(-1, 3, 4)
                torch.mul(gd, r.mT, out=gj[..., :3])
                gj[..., 3:] = gd
        if ctx.needs_input_grad[1]:
            g_r = torch.bmm(cj[..., :3].mT, gd)  # (Bf, 3, 1)
            if from_pose:
                g_src = src.new_zeros(src.shape)
                g_src[..., :3, 3] = g_r.view(src.shape[:-2] + (3,))
            else:
                g_src = g_r.view(src.shape)
        return g_coeffs, g_src, None, None, None


def _point_terms(
    coeffs: Tensor, src: Tensor, weights: Tensor, j: int, from_pose: bool
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``(value, W d0, c_j, r)`` of :func:`squared_point_derivative_sum`, batch flattened.

    ``d0 = c_j [r; 1] = C r + c`` (``c_j = [C | c]``, one ``baddbmm``) is the point's
    coefficient j; ``value = (j!)^2 sum_b W_b |d0_b|^2``, a dot product of ``W d0`` and ``d0``.
    ``c_j`` (Bf, 3, 4), ``r`` (Bf, 3, 1) and ``W d0`` (Bf, 3, 1) are views or fresh tensors.
    """
    cj = coeffs[j].reshape(-1, 3, 4)
    r = (src[..., :3, 3] if from_pose else src).reshape(-1, 3, 1)
    d0 = torch.baddbmm(cj[..., 3:], cj[..., :3], r)
    batch = coeffs.shape[1:-2]
    w = weights if weights.ndim == 0 else weights.expand(batch).reshape(-1, 1, 1)
    wd = d0 * w
    f = S.factorial(j)
    return torch.dot(wd.view(-1), d0.view(-1)) * float(f * f), wd, cj, r


def squared_derivative_sum(coeffs: Tensor, j: int, comp: Tensor | None, weights: Tensor) -> Tensor:
    """``sum_b W_b sum_k w_k (j! coeffs[j, b, k])^2`` as one autograd node.

    Args:
        coeffs: (K+1, *B, d) normalised Taylor coefficients (a HyperTensor's stack), K >= j.
        j: derivative order.
        comp: (d,) component weights ``w_k`` or None (constant).
        weights: per-sample weights broadcastable to ``B`` (:func:`sample_weights`; constant).

    Returns:
        0-d tensor, differentiable w.r.t. ``coeffs``.
    """
    if not (torch.is_grad_enabled() and coeffs.requires_grad):
        return _derivative_terms(coeffs, comp, weights, j)[0]  # nothing to record
    return _SquaredDerivative.apply(coeffs, comp, weights, j)


def squared_point_derivative_sum(
    coeffs: Tensor, src: Tensor, j: int, weights: Tensor, *, from_pose: bool
) -> Tensor:
    """``sum_b W_b |a_r^(j)|^2``, ``a_r^(j) = j! (h [r; 1])_j = a_j + Phi_j r`` (eq. (2)), fused.

    Args:
        coeffs: (K+1, *B, 3, 4) hyper-state coefficients (:attr:`HyperSE3.coeffs`), K >= j.
        src: (*B, 3) body point ``r`` or, with ``from_pose``, (*B, 4, 4) the pose ``g`` whose
            origin is the point (``r = g[..., :3, 3]``).
        j: derivative order.
        weights: per-sample weights broadcastable to ``B`` (:func:`sample_weights`; constant).
        from_pose: see ``src``.

    Returns:
        0-d tensor, differentiable w.r.t. ``coeffs`` and ``src``.
    """
    if not (torch.is_grad_enabled() and (coeffs.requires_grad or src.requires_grad)):
        return _point_terms(coeffs, src, weights, j, from_pose)[0]  # nothing to record
    return _SquaredPointDerivative.apply(coeffs, src, weights, j, from_pose)


class _LimitHinges(torch.autograd.Function):
    """``sum_b W_b [sum_k ((relu(q0 - u) + relu(l - q0)) / (u - l))^2
    + sum_j sum_k relu(|j! c_j| / L_j - 1)^2]``: the joint limit hinges of a coefficient stack."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        coeffs: Tensor,
        bounds: tuple[Tensor, Tensor] | None,
        limits: list[tuple[int, Tensor]],
        weights: Tensor,
    ) -> Tensor:
        sq, slopes = _hinge_terms(coeffs, bounds, limits, slopes=ctx.needs_input_grad[0])
        ctx.save_for_backward(coeffs, weights)
        ctx.bounds, ctx.limits, ctx.slopes = bounds, limits, slopes
        return _weighted_sum(sq, weights)

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, None, None, None]:
        coeffs, weights = ctx.saved_tensors
        if not ctx.needs_input_grad[0]:
            return None, None, None, None
        slopes = ctx.slopes
        graph = torch.is_grad_enabled()
        if graph:  # create_graph: recompute from coeffs, differentiably
            slopes = _hinge_terms(coeffs, ctx.bounds, ctx.limits, slopes=True)[1]
        gw = g * weights
        gw = gw.unsqueeze(-1) if gw.ndim else gw
        gc = coeffs.new_zeros(coeffs.shape)
        seen: set[int] = set()
        for j, slope in slopes:
            if graph:  # differentiable writes
                gc[j] = slope * gw if j not in seen else gc[j] + slope * gw
            elif j not in seen:
                torch.mul(slope, gw, out=gc[j])
            else:  # the same order limited twice: the terms add
                gc[j].addcmul_(slope, gw)
            seen.add(j)
        return gc, None, None, None


def _hinge_terms(
    coeffs: Tensor,
    bounds: tuple[Tensor, Tensor] | None,
    limits: list[tuple[int, Tensor]],
    *,
    slopes: bool,
) -> tuple[Tensor, list[tuple[int, Tensor]]]:
    """(*B, n) sum of the squared hinges per sample and joint, and (with ``slopes``) each
    term's derivative w.r.t. ``c_j``.

    The signed excess ``s = q - clamp(q, l, u)`` (zero inside) gives the position hinge
    ``(s / (u - l))^2`` with derivative ``2 s / (u - l)^2``; with ``d = j! c_j`` the
    derivative hinge ``x^2``, ``x = relu(|d| - L) / L``, has derivative
    ``2 j! x sign(d) / L`` (``copysign(x, d)``: x is zero where d is).
    """
    sq: Tensor | None = None
    out: list[tuple[int, Tensor]] = []
    if bounds is not None:
        lo, hi = bounds
        q0 = coeffs[0]
        span = hi - lo
        u = (q0 - torch.clamp(q0, lo, hi)) / span
        sq = u * u
        if slopes:
            out.append((0, u * (2.0 / span)))
    for j, lim in limits:
        f = S.factorial(j)
        d = coeffs[j] if f == 1 else coeffs[j] * f
        x = torch.relu(d.abs() - lim) / lim  # = relu(|d| / L - 1)
        sq = x * x if sq is None else sq.addcmul(x, x)
        if slopes:
            out.append((j, torch.copysign(x, d) * ((2.0 * f) / lim)))
    if sq is None:
        raise ValueError("internal: no limit term")
    return sq, out


def _weighted_sum(sq: Tensor, weights: Tensor) -> Tensor:
    """``sum_b W_b sum_k sq_(b,k)`` for per-sample weights (0-d, or one axis per batch axis)."""
    if weights.ndim == 0:
        return sq.sum() * weights
    return (sq * weights.unsqueeze(-1)).sum()


def relative_hinge(x: Tensor, limit: Tensor) -> Tensor:
    """Per-sample ``sum_k relu(|x_k| / L_k - 1)^2`` over the last axis: the squared hinge on the
    relative excess of a symmetric limit, zero (with zero gradient) inside it, C^1 across it.

    Dimensionless, so that limits of different quantities add up: the joint derivatives of
    ``losses.limit_penalty`` and the torques of ``dynamics.torque_limit_penalty`` share it.
    """
    return (torch.relu(x.abs() / limit - 1.0) ** 2).sum(-1)


def limit_hinge_sum(
    coeffs: Tensor,
    bounds: tuple[Tensor, Tensor] | None,
    limits: list[tuple[int, Tensor]],
    weights: Tensor,
) -> Tensor:
    """The squared joint-limit hinges, weighted per sample and summed, as one autograd node.

    ``sum_b W_b [sum_k (excess_k / (u_k - l_k))^2 + sum_j sum_k relu(|q_k^(j)| / L_(j,k) - 1)^2]``
    with ``excess = relu(q - u) + relu(l - q)`` (``losses.position_limit_penalty`` and
    ``losses.limit_penalty`` summed, as ``losses.joint_limit_penalty``).

    Args:
        coeffs: (K+1, *B, n) joint coefficient stack (K >= every j of ``limits``).
        bounds: ``(lower, upper)`` (n,) or scalars (constant), or None.
        limits: ``[(j, L_j)]`` derivative orders with their (n,) or scalar positive limits.
        weights: per-sample weights broadcastable to ``B`` (:func:`sample_weights`).

    Returns:
        0-d tensor, differentiable w.r.t. ``coeffs`` (twice: the backward is differentiable
        ops on ``coeffs``).
    """
    if not (torch.is_grad_enabled() and coeffs.requires_grad):  # nothing to record
        return _weighted_sum(_hinge_terms(coeffs, bounds, limits, slopes=False)[0], weights)
    return _LimitHinges.apply(coeffs, bounds, limits, weights)
