"""Joint torques and torque rates as profile metrics (``torch-hyper profile --torques``).

At every sample the joint value and its derivatives 1..3 (given, or from the spline fit, whose
degree >= 5 makes ``q'''`` a true derivative of the fit) are the Taylor coefficients of an
order-3 joint series; the recursive Newton-Euler algorithm in truncated Taylor arithmetic
(:meth:`torch_hyper.dynamics.RigidBodyModel.inverse_dynamics_coeffs`) turns it into the torque
series of order 1: ``tau`` [N m] and ``dtau/dt`` [N m/s], exactly for that joint motion. Both
come from one RNEA pass per tile and are reduced like the end link's norms: peak of ``|tau_i|``
and RMS of ``tau_i`` per joint over the samples.

Cost, measured with ``torch-hyper profile --robot iiwa7`` on 50 trajectories x 2000 samples
(2 shared cores, loaded): ``--torques`` adds about 1 s to 4-7 s and 20 MB to 410-450 MB
peak RSS.
"""

from __future__ import annotations

import threading
from typing import Any

from torch import Tensor

from .._series import scale_to_coeffs, scale_to_derivatives
from ._compute import SampleMetric

__all__ = ["TORQUE_GROUP", "TORQUE_UNITS", "torque_metrics"]

#: output key of the torque metrics (one JSON object per trajectory)
TORQUE_GROUP = "torques"
#: metric name -> unit
TORQUE_UNITS = {"tau": "N m", "tau_rate": "N m/s"}


class _TileTorques:
    """One RNEA pass per tile, shared by the two metrics (per worker thread)."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self._local = threading.local()

    def derivatives(self, q_derivs: Tensor) -> Tensor:
        """(2, c, W, n) ``tau`` and ``dtau/dt`` for (K+1 >= 4, c, W, n) joint derivatives."""
        last = getattr(self._local, "last", None)
        if last is not None and last[0] is q_derivs:
            return last[1]  # type: ignore[no-any-return]
        if q_derivs.shape[0] < 4:
            raise ValueError(
                f"torque rates need joint derivatives up to order 3, got {q_derivs.shape[0] - 1}"
            )
        coeffs = self.model.inverse_dynamics_coeffs(scale_to_coeffs(q_derivs[:4]))
        out = scale_to_derivatives(coeffs)
        self._local.last = (q_derivs, out)
        return out

    def tau(self, q_derivs: Tensor, r_derivs: Tensor) -> Tensor:
        return self.derivatives(q_derivs)[0].abs()

    def rate(self, q_derivs: Tensor, r_derivs: Tensor) -> Tensor:
        out = self.derivatives(q_derivs)[1].abs()
        self._local.last = None  # the tile is done: drop its arrays
        return out


def torque_metrics(model: Any) -> tuple[SampleMetric, SampleMetric]:
    """The ``tau`` and ``tau_rate`` metrics of :func:`torch_hyper.profile.profile` (in this
    order: they share one RNEA pass per tile, computed by the first and released by the second).

    Args:
        model: :class:`torch_hyper.dynamics.RigidBodyModel` whose ``joint_names`` are the
            profile input's joints, in order, and whose dtype is the profile's ``dtype``.

    Returns:
        ``(tau, tau_rate)``: per joint, ``|tau|`` [N m] and ``|dtau/dt|`` [N m/s] at every
        sample (columns ``model.joint_names``, group :data:`TORQUE_GROUP`).
    """
    shared = _TileTorques(model)
    cols = tuple(model.joint_names)
    return (
        SampleMetric("tau", cols, TORQUE_UNITS["tau"], shared.tau, group=TORQUE_GROUP),
        SampleMetric("tau_rate", cols, TORQUE_UNITS["tau_rate"], shared.rate, group=TORQUE_GROUP),
    )
