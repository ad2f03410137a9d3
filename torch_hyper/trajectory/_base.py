"""The trajectory base class: hyper or plain time, the outside-[0, T] policy, two routes.

Routes (``traj(t, method=...)``):

* ``"hyper"``: the family's formula evaluated in hyper arithmetic (the reference: every Taylor
  coefficient is that of the true function, no truncation other than the order K of ``t``);
* ``"basis"``: ``q(t) = B(t) @ P``, the family's basis at ``t`` (its ``"hyper"`` evaluation for
  unit parameters, cached per structure and time values, :mod:`._basis`) contracted with the
  parameter matrix: one matrix product, and one more in the backward pass. Equal to the
  ``"hyper"`` route up to rounding (the same linear map applied in another order). Needs a time
  that is not differentiated (the basis is a non-linear function of ``t``);
* ``"auto"`` (default): ``"basis"`` where it applies and the basis is small enough to cache,
  else ``"hyper"``; a family may override this (:class:`~._bspline.BSpline` contracts its
  banded basis, :mod:`._banded`, where it applies and pays).

Input dtype: parameters given as Python numbers or integer tensors become float64 (the
precision of a Python float), whatever torch's default dtype; floating tensors keep theirs.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from typing import Any

import torch
from torch import Tensor

from .._tensor import HyperTensor, variable
from ._basis import BASIS_CACHE, cache_blocker, differentiated_reason, plain_value

__all__ = ["Trajectory"]

OUTSIDE = ("raise", "extrapolate", "hold")
METHODS = ("auto", "basis", "hyper")


def as_param(x: Any, name: str, ndim: int | None = None) -> Tensor:
    """A float tensor as given (no copy: autograd reaches the caller's tensor).

    Raises:
        TypeError: a HyperTensor.
        ValueError: wrong number of dimensions, non-finite values.
    """
    if isinstance(x, HyperTensor):
        raise TypeError(f"{name} must be a plain tensor, not a HyperTensor")
    t = x if isinstance(x, Tensor) else torch.as_tensor(x, dtype=torch.float64)
    if not t.is_floating_point():
        t = t.to(torch.float64)
    if ndim is not None and t.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-d, got shape {tuple(t.shape)}")
    # under torch.func.vmap the values are not inspectable; a NaN then propagates visibly
    if not _vmapped(t) and not bool(torch.isfinite(t.detach()).all()):
        raise ValueError(f"{name} must be finite")
    return t


def _vmapped(t: Tensor) -> bool:
    """True for a tensor batched by ``torch.func.vmap`` at any level of functorch wrapping."""
    f = torch._C._functorch
    while f.is_functorch_wrapped_tensor(t):
        if f.is_batchedtensor(t):
            return True
        t = f.get_unwrapped(t)
    return False


def check_not_differentiated(value: Any, what: str) -> None:
    """Refuse a tensor ``value`` that requires grad where a family keeps it as a number.

    Raises:
        TypeError: naming ``what``: the gradient through it would be silently missing.
    """
    if isinstance(value, torch.Tensor) and value.requires_grad:
        raise TypeError(
            f"{what} must be a number or a tensor that does not require grad: gradients "
            f"through the {what} are not supported (they would be silently missing); "
            "optimise a time scale outside the trajectory instead"
        )


def check_duration(duration: Any, what: str = "duration") -> float:
    """A positive finite duration (or period, reference time) as a Python float.

    Raises:
        TypeError: not a real number, or a tensor that requires grad: the family keeps its
            times as numbers, so a gradient through them would be silently missing.
        ValueError: not finite, or not > 0.
    """
    check_not_differentiated(duration, what)
    try:
        d = float(duration)
    except (TypeError, ValueError):
        raise TypeError(f"{what} must be a real number, got {duration!r}") from None
    if not math.isfinite(d) or d <= 0.0:
        raise ValueError(f"{what} must be finite and > 0, got {duration!r}")
    return d


def check_outside(outside: str) -> str:
    if outside not in OUTSIDE:
        raise ValueError(f"outside must be one of {OUTSIDE}, got {outside!r}")
    return outside


def horner(coeffs: Tensor, u: Tensor) -> Tensor:
    """``sum_r coeffs[r] u^r`` by Horner's rule (hyper or plain ``u``).

    Args:
        coeffs: (d+1, *s) power-basis coefficients (plain), row r multiplies ``u^r``.
        u: the variable, HyperTensor or plain, broadcastable against ``coeffs[r]``.

    Returns:
        ``broadcast(u, coeffs[r])``, hyper if ``u`` is.
    """
    acc: Tensor = coeffs[-1]
    for r in range(coeffs.shape[0] - 2, -1, -1):
        acc = acc * u + coeffs[r]
    if isinstance(u, HyperTensor) and not isinstance(acc, HyperTensor):
        acc = u * 0.0 + acc  # degree 0: a constant, still returned as a (zero-derivative) series
    return acc


_HAS_BASIS: dict[type, bool] = {}


def _has_basis(cls: type) -> bool:
    """Whether ``cls`` evaluates exactly as the family that defines its ``_unit``.

    A subclass that overrides the evaluation of a linear family is no longer known to be linear
    (nor to match the unit family's basis): it takes the hyper-arithmetic route.
    """
    known = _HAS_BASIS.get(cls)
    if known is not None:
        return known
    owner = next((k for k in cls.__mro__ if "_unit" in k.__dict__), Trajectory)
    names = ("_evaluate", "_endpoints", "parameter_matrix", "_structure", "_hyper", "__call__")
    ok = owner is not Trajectory and all(
        getattr(cls, n) is getattr(owner if n not in ("_hyper", "__call__") else Trajectory, n)
        for n in names
    )
    _HAS_BASIS[cls] = ok
    return ok


class Trajectory:
    """Base class: ``traj(t)`` for hyper or plain time, :meth:`sample` on a time grid.

    Subclasses implement :meth:`_evaluate` (for a time already checked against the duration)
    and set ``dof``, ``dtype``, ``device`` and, if time-limited, ``duration``. A family linear in
    its parameters also implements :meth:`parameter_matrix`, :meth:`_unit` and
    :meth:`_structure`, which enables the basis route.
    """

    dof: int
    dtype: torch.dtype
    device: torch.device
    duration: float | None = None
    outside: str = "raise"

    def __call__(self, t: Tensor | float, *, method: str = "auto") -> Tensor:
        """Joint values at time ``t``.

        Args:
            t: (...) HyperTensor (hyper time, any order K >= 1) or plain tensor / number.
            method: ``"auto"``, ``"basis"`` or ``"hyper"`` (see the module docstring).

        Returns:
            (..., n) joint values: a HyperTensor of order K for hyper ``t``, else plain.

        Raises:
            ValueError: ``t`` outside ``[0, duration]`` with ``outside="raise"``; ``"basis"``
                for a differentiated time.
            NotImplementedError: ``"basis"`` for a family that is not linear in parameters.
        """
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        t = self._as_time(t)
        if method != "hyper":
            q = self._via_basis(t, required=method == "basis")
            if q is not None:
                return q
        return self._hyper(t)

    def sample(self, times: Tensor, order: int) -> HyperTensor:
        """Hyper joint values on a time grid: ``self(variable(times.to(self.dtype), order))``.

        Unlike ``self(t)``, which keeps times of a higher precision than the parameters (and
        returns their dtype), the times are first converted to the trajectory's dtype.

        Args:
            times: (...) plain times.
            order: truncation order K (4 for snap).

        Returns:
            HyperTensor (..., n) of order K.
        """
        if not isinstance(times, Tensor):
            times = torch.as_tensor(times, dtype=self.dtype, device=self.device)
        out = self(variable(times.to(self.dtype), order))
        if not isinstance(out, HyperTensor):
            raise TypeError("internal: trajectory returned a plain tensor for hyper time")
        return out

    # -- the basis route ----------------------------------------------------------------------

    def parameter_matrix(self) -> Tensor:
        """(p, n) the parameters the family is linear in: ``q(t) = basis(t) @ P``.

        Raises:
            NotImplementedError: a family that is not linear in parameters.
        """
        raise NotImplementedError(f"{type(self).__name__} has no parameter matrix")

    def basis(self, t: Tensor | float) -> Tensor:
        """The family's basis at ``t``: ``q(t) = basis(t) @ parameter_matrix()``.

        Its column i is the trajectory for unit parameter i (for a B-spline: basis function i
        and its Taylor coefficients). Depends only on the family's structure and ``t``, not on
        the parameter values.

        Args:
            t: (...) HyperTensor of order K (not differentiated) or plain times.

        Returns:
            (K+1, ..., p) normalised Taylor coefficients for hyper ``t``, (..., p) for plain ``t``
            (a copy: modifying it does not touch the cache).

        Raises:
            NotImplementedError: a family that is not linear in parameters.
            ValueError: a differentiated time; ``t`` outside ``[0, duration]`` (``"raise"``).
        """
        t = self._as_time(t)
        b = self._basis_at(t, width=0, required=True)
        if b is None:
            raise TypeError("internal: no basis")
        return b.clone()

    def _unit(self) -> Trajectory | None:
        """The same family with ``parameter_matrix() = I`` (None: not linear)."""
        return None

    def _structure(self) -> tuple[Hashable, ...]:
        """Everything besides the parameter values that the basis depends on."""
        return ()

    def _build_basis(self, t: Tensor) -> Tensor:
        unit = self._unit()
        if unit is None:
            raise NotImplementedError(f"{type(self).__name__} is not linear in parameters")
        b = unit._hyper(t)
        return b.coeffs if isinstance(b, HyperTensor) else b

    def _basis_at(self, t: Tensor, *, width: int, required: bool) -> Tensor | None:
        """The basis at ``t`` (cached where possible); None where ``"auto"`` should not use it.

        Args:
            t: hyper or plain time.
            width: p, the number of parameters (to bound the size; 0: no bound).
            required: raise instead of returning None.
        """
        tc = self._constant_time(t, required)
        if tc is None:
            return None
        hyper = isinstance(t, HyperTensor)

        def build() -> Tensor:
            return self._build_basis(HyperTensor.from_coeffs(tc) if hyper else tc)

        if cache_blocker() is not None:
            return build() if required else None
        if width and tc.numel() * width > BASIS_CACHE.max_entry_elements:
            return build() if required else None
        return BASIS_CACHE.get(self._basis_key(hyper), tc, build)

    def _constant_time(self, t: Tensor, required: bool) -> Tensor | None:
        """The plain time coefficients where a basis applies, else None (``required``: raise).

        A basis needs a family known to be linear and a time that is not differentiated; the
        time is returned as its plain value, so that neither a stored time nor a basis built
        from it holds a ``torch.func`` wrapper past the transform.
        """
        tc = t.coeffs if isinstance(t, HyperTensor) else t
        if not _has_basis(type(self)):
            if required:
                raise NotImplementedError(
                    f"{type(self).__name__} defines no basis (no _unit, or an evaluation of its "
                    "own: not known to be linear in its parameters); use method='hyper'"
                )
            return None
        why = differentiated_reason(tc)
        if why is not None:
            if required:
                raise ValueError(f"the basis route needs a constant time: {why}")
            return None  # the hyper route also differentiates with respect to t
        return plain_value(tc)

    def _basis_key(self, hyper: bool, *extra: Hashable) -> tuple[Any, ...]:
        """The cache key of this family's basis (the time is compared by the cache)."""
        return (type(self), hyper, self.dtype, self.device, self.outside, self._structure(), *extra)

    def _via_basis(self, t: Tensor, required: bool) -> Tensor | None:
        if not _has_basis(type(self)):
            if required:
                self._basis_at(t, width=0, required=True)  # raises, naming the family
            return None
        p = self.parameter_matrix()
        b = self._basis_at(t, width=p.shape[0], required=required)
        if b is None:
            return None
        q = torch.matmul(b, p.to(b.dtype))
        return HyperTensor.from_coeffs(q) if isinstance(t, HyperTensor) else q

    # -- the hyper-arithmetic route -----------------------------------------------------------

    def _as_time(self, t: Tensor | float) -> Tensor:
        # times of a lower precision than the parameters are promoted first: the family's
        # arithmetic on them (t / h - piece, powers) would otherwise run in their dtype and
        # return a result of the parameters' dtype with the time's accuracy
        if not isinstance(t, Tensor):
            return torch.as_tensor(t, dtype=self.dtype, device=self.device)
        if not t.is_floating_point() or torch.promote_types(t.dtype, self.dtype) != t.dtype:
            return t.to(self.dtype)
        return t

    def _hyper(self, t: Tensor) -> Tensor:
        """The family's formula in hyper arithmetic, with the outside policy."""
        t0 = t.primal if isinstance(t, HyperTensor) else t
        out_mask = self._outside_mask(t0)
        if out_mask is None:
            return self._evaluate(t)
        # hold: evaluate at the clamped primal, then replace the outside samples by the end
        # values with zero derivatives (a constant series)
        q = self._evaluate(torch.where(out_mask, torch.zeros_like(t0), t))
        q_start, q_end = self._endpoints()
        end = torch.where((t0 > self._span).unsqueeze(-1), q_end, q_start)
        return torch.where(out_mask.unsqueeze(-1), end, q)

    def _outside_mask(self, t0: Tensor) -> Tensor | None:
        """Where the primal times ``t0`` are outside ``[0, duration]`` under ``"hold"``.

        Returns:
            The (...) mask, or None where the family's formula applies everywhere (no duration,
            ``"extrapolate"``, or every time inside).

        Raises:
            ValueError: a time outside under ``"raise"``.
        """
        if self.duration is None or self.outside == "extrapolate":
            return None
        out_mask = (t0 < 0.0) | (t0 > self.duration)
        # decided on the plain values under any torch.func wrapper: a time batched by vmap
        # has no single truth value (data-dependent control flow), but each of its values
        # is a time that the policy checks like any other
        plain = plain_value(t0).detach()
        plain_mask = (plain < 0.0) | (plain > self.duration)
        if not bool(plain_mask.any()):
            return None
        if self.outside == "raise":
            bad = plain[plain_mask].flatten()[0].item()
            raise ValueError(
                f"time {bad} is outside [0, {self.duration}]; pass outside='extrapolate' "
                "or 'hold' to the trajectory to evaluate there"
            )
        return out_mask

    def _evaluate(self, t: Tensor) -> Tensor:
        raise NotImplementedError

    @property
    def _span(self) -> float:
        """The duration, for time-limited families."""
        if self.duration is None:
            raise TypeError("this trajectory has no duration")
        return self.duration

    def _endpoints(self) -> tuple[Tensor, Tensor]:
        if self.duration is None:
            raise TypeError("this trajectory has no duration")
        zero = torch.zeros((), dtype=self.dtype, device=self.device)
        return self._evaluate(zero), self._evaluate(zero + self.duration)
