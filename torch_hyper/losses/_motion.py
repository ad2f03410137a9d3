"""Penalties on a derivative of hyper quantities: joint values, body points, rigid bodies.

:func:`derivative_penalty` (any hyper quantity, e.g. joint values), :func:`motion_penalty` and
its jerk / snap forms (a body point, a hyper-state or a frame's hyper transform, or several
bodies at once), :func:`angular_velocity`; see :mod:`torch_hyper.losses` for the reductions and
the fused routes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, cast

import torch
from torch import Tensor

from .. import _origin as O
from .. import _quadrature as Q
from .. import _series as S
from .._quadrature import reduce_samples as _reduce
from .._se3 import HyperSE3, vect
from .._tensor import HyperTensor
from . import _common as C
from ._common import Body


def derivative_penalty(
    x: HyperTensor,
    j: int,
    *,
    weights: Tensor | None = None,
    reduction: str = "mean",
    times: Tensor | None = None,
    dt: float | None = None,
    time_dim: int = 0,
) -> Tensor:
    """Squared norm of the j-th time derivative of a hyper quantity, reduced over samples.

    ``P = reduce_samples( sum_k w_k (x_k^(j))^2 )`` with ``x^(j) = j! x.coeff(j)``.

    Args:
        x: HyperTensor (..., d) of order >= j (a body point, joint values, ...).
        j: derivative order >= 1 (3: jerk, 4: snap).
        weights: optional (d,) or scalar weights per component.
        reduction: ``"mean"`` (default: the plain mean of the per-sample values over every
            batch axis; no time grid, so not an integral and not scaled by the duration),
            ``"trapezoid"`` or ``"simpson"`` (the integral over time along ``time_dim``, then
            the mean over the other batch axes; see :mod:`torch_hyper.losses`).
        times: (N,) times of the samples along ``time_dim``; integrating reductions only
            (with ``"mean"`` it is an error, not ignored).
        dt: uniform spacing instead of ``times`` (likewise integrating reductions only).
        time_dim: batch axis of ``x`` that is time (integrating reductions).

    Returns:
        0-d tensor.

    Raises:
        ValueError: ``times`` or ``dt`` with ``reduction="mean"``; a grid that the rule cannot
            use (:func:`torch_hyper.losses.time_integral`).
    """
    if isinstance(j, bool) or not isinstance(j, int) or j < 1:
        raise ValueError(f"j must be an int >= 1, got {j!r}")
    x = C._check_hyper(x, "x", j)
    c = x.coeffs
    if C.fast_route(c, x.shape[:-1], times):
        comp = C._weights(weights, x.shape[-1], c, "weights")
        if comp is None or Q.fusable(comp) and not comp.requires_grad:
            tdim = C._batch_dim(time_dim, x.ndim - 1)
            w = Q.sample_weights(x.shape[:-1], reduction, times, dt, tdim, c.dtype, c.device)
            return Q.squared_derivative_sum(c, j, comp, w)
    return C._squared_penalty(C._derivative(x, j), weights, reduction, times, dt, time_dim)


def angular_velocity(state: HyperSE3) -> HyperTensor:
    """Exact series of the spatial angular velocity ``w = vect(R' R^T)`` (eq. (6)).

    ``R~ = Phi^ R`` (eq. (41)) gives ``R~' R~^T = Phi^' Phi^^T`` (``R R^T = I``), so
    ``w~ = vect(D(Phi^) Phi^^T)``, where ``D`` shifts the series (``D(x)_m = (m+1) x_(m+1)``).

    Args:
        state: hyper-state of order K >= 2.

    Returns:
        HyperTensor (..., 3) of order K-1: derivative i is ``w^(i)`` [rad/s^(i+1)].
    """
    if not isinstance(state, HyperSE3):
        raise TypeError(f"state must be a HyperSE3, got {type(state).__name__}")
    if state.order < 2:
        raise ValueError("angular_velocity needs a hyper-state of order K >= 2")
    c = state.coeffs[..., :3]  # (K+1, ..., 3, 3) series of Phi^
    return HyperTensor(vect(S.matmul(S.derivative_series(c), c[:-1].mT)))


def _angular_derivative(state: HyperSE3, m: int) -> Tensor:
    """(..., 3) derivative m of ``w`` alone: ``m! vect(sum_p (p+1) Phi^_(p+1) Phi^_(m-p)^T)``.

    Coefficient m of the series of :func:`angular_velocity` (a truncated Cauchy product), without
    the other orders.
    """
    c = state.coeffs[..., :3]
    scale = torch.arange(1, m + 2, dtype=c.dtype, device=c.device).reshape(
        (m + 1,) + (1,) * (c.ndim - 1)
    )
    terms = (c[1 : m + 2] * scale) @ c[: m + 1].flip(0).mT  # p = 0..m
    return vect(terms.sum(0)) * S.factorial(m)


def motion_penalty(
    x: Body | Mapping[str, Body] | Sequence[Body],
    j: int,
    *,
    point: Tensor | None = None,
    translation_weight: float = 1.0,
    rotation_weight: float = 0.0,
    rotation: str = "angular",
    reduction: str = "mean",
    times: Tensor | None = None,
    dt: float | None = None,
    time_dim: int = 0,
) -> Tensor:
    """Translational + rotational j-th order motion penalty of a body (point).

    ``P = w_t reduce(|a_r^(j)|^2) + w_r reduce(|rot_j|^2)``, where ``a_r^(j)`` is the j-th
    derivative of the body point's position (eq. (2)) and ``rot_j`` is ``w^(j-1)`` (angular,
    default) or ``Phi_j`` (``rotation="phi"``, Frobenius norm); see the module docstring.

    Args:
        x: a :class:`HyperSE3` (..., order >= j), a hyper body point HyperTensor (..., 3)
            (translational part only; ``rotation_weight`` must then be 0), or a hyper transform
            HyperTensor (..., 4, 4) such as a frame of :func:`torch_hyper.pk.forward_kinematics`
            (its origin; with ``rotation_weight`` it is normalised by
            :meth:`HyperSE3.from_transform` first); or several of them, a mapping (the frames
            of ``forward_kinematics`` or ``hyper_states``) or a list or tuple, whose
            penalties are summed: the origins of every frame in one autograd node (a robot's
            every link at a small batch costs about what one link does).
        j: derivative order >= 1.
        point: (..., 3) current world position of the body point for a HyperSE3 (default: the
            origin of the body frame, ``x.translation``).
        translation_weight: weight of the translational part [1/(m/s^j)^2 in SI units].
        rotation_weight: weight of the rotational part.
        rotation: ``"angular"`` or ``"phi"``.
        reduction, times, dt, time_dim: as in :func:`derivative_penalty`.

    Returns:
        0-d tensor.
    """
    if isinstance(j, bool) or not isinstance(j, int) or j < 1:
        raise ValueError(f"j must be an int >= 1, got {j!r}")
    if rotation not in ("angular", "phi"):
        raise ValueError(f"rotation must be 'angular' or 'phi', got {rotation!r}")
    kw: dict[str, Any] = {"reduction": reduction, "times": times, "dt": dt, "time_dim": time_dim}
    if isinstance(x, (Mapping, list, tuple)):
        if point is not None:
            raise ValueError("point= is one body's point; penalise several bodies one by one")
        weights = {
            "translation_weight": translation_weight,
            "rotation_weight": rotation_weight,
            "rotation": rotation,
        }
        bodies = list(x.values()) if isinstance(x, Mapping) else list(x)
        return _bodies_penalty(bodies, j, weights, kw)
    if isinstance(x, HyperTensor) and x.ndim >= 2 and x.shape[-2:] == (4, 4):
        if point is not None:
            raise ValueError("point= is only meaningful for a HyperSE3 (from_transform)")
        if rotation_weight != 0.0:  # the rotational terms need h = g~ g^-1
            return motion_penalty(
                HyperSE3.from_transform(x),
                j,
                translation_weight=translation_weight,
                rotation_weight=rotation_weight,
                rotation=rotation,
                **kw,
            )
        if x.order < j:
            raise ValueError(f"the hyper transform has order {x.order}; this penalty needs >= {j}")
        # its origin moves along the translation column of g~ (eq. (38))
        origin = _fused_origin_penalty(x.coeffs, j, kw)
        if origin is None:
            origin = derivative_penalty(cast(HyperTensor, x[..., :3, 3]), j, **kw)
        return origin if translation_weight == 1.0 else translation_weight * origin
    if isinstance(x, HyperTensor):
        if point is not None:
            raise ValueError("point= is only meaningful for a HyperSE3")
        if rotation_weight != 0.0:
            raise ValueError("a hyper point has no rotation; pass the HyperSE3 for rotation_weight")
        if x.shape[-1] != 3:
            raise ValueError(
                "a hyper point must have shape (..., 3) (or a hyper transform (..., 4, 4)), "
                f"got {tuple(x.shape)}"
            )
        return translation_weight * derivative_penalty(x, j, **kw)
    if not isinstance(x, HyperSE3):
        raise TypeError(f"x must be a HyperSE3 or a HyperTensor point, got {type(x).__name__}")
    if x.order < j:
        raise ValueError(f"the hyper-state has order {x.order}; this penalty needs order >= {j}")
    total: Tensor | None = None
    if translation_weight != 0.0:
        total = _fused_point_penalty(x, point, j, reduction, times, dt, time_dim)
        if total is None:
            r = x.translation if point is None else point
            # derivative j of the body point alone, on the plain stack (eq. (2))
            d = x.point_derivative(r, j)
            # time_dim is an axis of x's batch: a point that broadcasts it to more leading axes
            # (several points per sample) moves it by as many axes
            lead = d.ndim - 1 - len(x.shape)
            at = C._batch_dim(time_dim, len(x.shape)) + lead
            total = C._squared_penalty(d, None, **{**kw, "time_dim": at})
        if translation_weight != 1.0:
            total = translation_weight * total
    if rotation_weight != 0.0:
        if rotation == "angular":
            if j < 2:
                w1 = vect(x.phi(1))  # j = 1: the angular velocity itself
                per = (w1 * w1).sum(-1)
            else:
                wj = _angular_derivative(x, j - 1)
                per = (wj * wj).sum(-1)
        else:
            phi_j = x.phi(j)
            per = (phi_j * phi_j).sum((-2, -1))
        rot_term = rotation_weight * _reduce(
            per, reduction, times, dt, C._batch_dim(time_dim, len(x.shape))
        )
        total = rot_term if total is None else total + rot_term
    if total is None:
        return x.coeffs.sum() * 0.0
    return total


def _fused_point_penalty(
    x: HyperSE3,
    point: Tensor | None,
    j: int,
    reduction: str,
    times: Tensor | None,
    dt: float | None,
    time_dim: int,
) -> Tensor | None:
    """The translational term as one autograd node, or None where the op-by-op route must run
    (a point of another shape, dtype or device than the batch, which it broadcasts or
    converts; ``torch.func``; compile; differentiated times; an empty batch)."""
    c = x.coeffs
    source = x._origin_source() if point is None else None
    if source is not None:
        # built from a hyper transform (from_transform): the origin's series is its translation
        # column, read there (one node, and h's own backward does not run)
        kw = {"reduction": reduction, "times": times, "dt": dt, "time_dim": time_dim}
        return _fused_origin_penalty(source, j, kw)
    if point is None:
        src, from_pose = x.pose, True
    elif (
        type(point) is Tensor
        and point.shape == x.shape + (3,)
        and point.dtype == c.dtype
        and point.device == c.device
    ):
        src, from_pose = point, False
    else:
        return None
    if not C.fast_route(c, x.shape, times, src):
        return None
    tdim = C._batch_dim(time_dim, len(x.shape))
    w = Q.sample_weights(x.shape, reduction, times, dt, tdim, c.dtype, c.device)
    return Q.squared_point_derivative_sum(c, src, j, w, from_pose=from_pose)


def _bodies_penalty(xs: list[Any], j: int, weights: dict[str, Any], kw: dict[str, Any]) -> Tensor:
    """:func:`motion_penalty` of several bodies, summed; ``weights``: its translation and
    rotation keywords, ``kw`` the reduction's.

    The origins of hyper transforms, and of states built from one (``HyperSE3.from_transform``,
    :func:`torch_hyper.pk.hyper_states`) whose transform is unedited, go through one node
    (:func:`torch_hyper._origin.squared_origin_derivative_sums`) when their stacks share
    shape, dtype and device; the rest body by body.
    """
    if not xs:
        raise ValueError("motion_penalty got no bodies (an empty mapping or sequence)")
    fused: list[tuple[Any, Tensor]] = []  # (body, the stack of its origin)
    rest: list[Any] = []
    for x in xs:
        s = _origin_stack(x) if weights["rotation_weight"] == 0.0 else None
        if s is not None and s.shape[0] <= j:
            raise ValueError(f"a body has order {s.shape[0] - 1}; this penalty needs >= {j}")
        if s is None:
            rest.append(x)
        else:
            fused.append((x, s))
    total: Tensor | None = None
    if fused:
        stacks = [s for _, s in fused]
        s0 = stacks[0]
        same = all(
            s.shape == s0.shape and s.dtype == s0.dtype and s.device == s0.device for s in stacks
        )
        w = _origin_weights(stacks, kw) if same else None
        if w is not None:
            total = O.squared_origin_derivative_sums(stacks, j, w)
            if weights["translation_weight"] != 1.0:
                total = weights["translation_weight"] * total
        else:  # shapes differ (bodies of several calls), or torch.func / compile: one by one
            rest = [x for x, _ in fused] + rest
    for x in rest:
        term = motion_penalty(x, j, **weights, **kw)
        total = term if total is None else total + term
    return cast(Tensor, total)


def _origin_stack(x: object) -> Tensor | None:
    """The coefficient stack whose translation column is ``x``'s origin: a hyper transform's
    own, a state's unedited source transform's (``HyperSE3.from_transform``), else None."""
    if type(x) is HyperTensor:
        c = x.coeffs
        return c if c.ndim >= 3 and c.shape[-2:] == (4, 4) else None
    if isinstance(x, HyperSE3):
        return x._origin_source()
    return None


def _fused_origin_penalty(stack: Tensor, j: int, kw: dict[str, Any]) -> Tensor | None:
    """The origin term of a hyper transform stack (K+1, *B, 4, 4) as one node, or None where
    the op-by-op route must run (as :func:`_fused_point_penalty`); ``kw``: the reduction's
    ``reduction``, ``times``, ``dt``, ``time_dim``."""
    w = _origin_weights([stack], kw)
    return None if w is None else O.squared_origin_derivative_sum(stack, j, w)


def _origin_weights(stacks: list[Tensor], kw: dict[str, Any]) -> Tensor | None:
    """The reduction's sample weights for hyper transform stacks of one batch shape, or None
    where the op-by-op route must run (``torch.func``, compile, differentiated times, an empty
    batch)."""
    s0 = stacks[0]
    batch, times = s0.shape[1:-2], kw["times"]
    if not C.fast_route(s0, batch, times, *stacks[1:]):
        return None
    tdim = C._batch_dim(kw["time_dim"], len(batch))
    return Q.sample_weights(batch, kw["reduction"], times, kw["dt"], tdim, s0.dtype, s0.device)


def jerk_penalty(x: Body | Mapping[str, Body] | Sequence[Body], **kwargs: Any) -> Tensor:
    """Jerk penalty of a body (point): :func:`motion_penalty` with j = 3 (needs order >= 3).

    Translational: ``|d^3 r/dt^3|^2`` [m^2/s^6]; rotational (``rotation_weight``): ``|w''|^2``
    (or ``|Phi_3|_F^2``). Keyword arguments as in :func:`motion_penalty`.
    """
    return motion_penalty(x, 3, **kwargs)


def snap_penalty(x: Body | Mapping[str, Body] | Sequence[Body], **kwargs: Any) -> Tensor:
    """Snap penalty of a body (point): :func:`motion_penalty` with j = 4 (needs order >= 4).

    Translational: ``|d^4 r/dt^4|^2`` [m^2/s^8]; rotational (``rotation_weight``): ``|w'''|^2``
    (or ``|Phi_4|_F^2``). A B-spline trajectory needs degree >= 5 for this to be meaningful
    (see :class:`torch_hyper.trajectory.BSpline`). Keyword arguments as in
    :func:`motion_penalty`.
    """
    return motion_penalty(x, 4, **kwargs)


def joint_jerk_penalty(q: HyperTensor, **kwargs: Any) -> Tensor:
    """Joint-space jerk penalty ``reduce(sum_k w_k (q_k''')^2)``: :func:`derivative_penalty`, j=3.

    Args:
        q: HyperTensor (..., n) joint values, order >= 3.
        **kwargs: ``weights``, ``reduction``, ``times``, ``dt``, ``time_dim``.
    """
    return derivative_penalty(q, 3, **kwargs)


def joint_snap_penalty(q: HyperTensor, **kwargs: Any) -> Tensor:
    """Joint-space snap penalty ``reduce(sum_k w_k (q_k'''')^2)``: :func:`derivative_penalty`, j=4.

    Args:
        q: HyperTensor (..., n) joint values, order >= 4.
        **kwargs: ``weights``, ``reduction``, ``times``, ``dt``, ``time_dim``.
    """
    return derivative_penalty(q, 4, **kwargs)
