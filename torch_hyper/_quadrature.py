"""Quadrature over sampled time: the reductions every penalty shares (losses, dynamics)."""

from __future__ import annotations

import functools
import math

import torch
from torch import Tensor

from ._tensor import HyperTensor

__all__ = ["REDUCTIONS", "time_integral", "reduce_samples"]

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
    n = values.shape[dim]
    if (times is None) == (dt is None):
        raise ValueError("give exactly one of times (N,) or dt (uniform spacing)")
    if times is not None:
        times = torch.as_tensor(times, dtype=values.dtype, device=values.device)
        if times.ndim != 1 or times.shape[0] != n:
            raise ValueError(f"times must have shape ({n},) to match values along dim {dim}")
        if n >= 2 and not bool((times[1:] > times[:-1]).all()):
            raise ValueError("times must be strictly increasing")
    elif not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite positive number, got {dt!r}")
    if rule == "trapezoid":
        if n < 2:
            raise ValueError("the trapezoid rule needs at least 2 samples")
        if times is not None:
            return torch.trapezoid(values, times, dim=dim)
        return torch.trapezoid(values, dx=float(dt), dim=dim)  # type: ignore[arg-type]
    if rule == "simpson":
        if n < 3 or n % 2 == 0:
            raise ValueError(f"Simpson's rule needs an odd number >= 3 of samples, got {n}")
        if times is not None:
            steps = times[1:] - times[:-1]
            h = float(steps.mean())
            if not bool(torch.allclose(steps, steps.new_full(steps.shape, h), rtol=1e-9)):
                raise ValueError("Simpson's rule here needs a uniform grid; use 'trapezoid'")
        else:
            h = float(dt)  # type: ignore[arg-type]
        w = _simpson_weights(n, values.dtype, values.device)
        along = values if values.ndim == 1 else values.movedim(dim, -1)
        return torch.matmul(along, w) * (h / 3.0)
    raise ValueError(f"rule must be 'trapezoid' or 'simpson', got {rule!r}")


@functools.lru_cache(maxsize=64)
def _cached_simpson_weights(n: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    w = torch.ones(n, dtype=dtype, device=device)
    w[1:-1:2] = 4.0
    w[2:-1:2] = 2.0
    return w


def _simpson_weights(n: int, dtype: torch.dtype, device: torch.device) -> Tensor:
    """``[1, 4, 2, 4, ..., 2, 4, 1]`` (n,); cached (read-only use) outside compile/inference."""
    if torch.compiler.is_compiling() or torch.is_inference_mode_enabled():
        return _cached_simpson_weights.__wrapped__(n, dtype, device)
    return _cached_simpson_weights(n, dtype, device)


def reduce_samples(
    per_sample: Tensor,
    reduction: str,
    times: Tensor | None,
    dt: float | None,
    time_dim: int,
) -> Tensor:
    """Per-sample values (...) -> scalar: mean, or time integral then mean."""
    if reduction == "mean":
        return per_sample.mean()
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    if per_sample.ndim == 0:
        raise ValueError(f"reduction {reduction!r} needs samples with a time axis")
    integral = time_integral(per_sample, times, dt=dt, dim=time_dim, rule=reduction)
    return integral if integral.ndim == 0 else integral.mean()
