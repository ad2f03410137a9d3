"""Differentiable penalties on exact higher derivatives: jerk, snap and joint limits.

Every penalty takes hyper quantities evaluated on a set of samples (any batch shape, typically
``(N,)`` time samples or ``(B, N)`` for B trajectories) and returns a scalar tensor that
backpropagates to whatever produced them (trajectory parameters, joint values, chain geometry):

* a body point: a HyperTensor ``(..., 3)``, e.g. ``state.point(r)`` (eqs. (45)-(46)), whose
  derivative j is the j-th order motion field ``a_r^(j) = a_j + Phi_j r`` (eq. (2));
* a rigid body: a :class:`~torch_hyper.HyperSE3` hyper-state (eqs. (39)-(44)), from which a
  body point (by default the origin of the body frame, ``state.translation``) and the rotational
  quantities below are taken;
* a frame's hyper transform: a HyperTensor ``(..., 4, 4)`` such as a frame of
  :func:`torch_hyper.pk.forward_kinematics`, whose origin moves along its translation column
  (eq. (38)) (with a rotational term it is normalised by ``HyperSE3.from_transform`` first);
* joint values: a HyperTensor ``(..., n)``, e.g. ``trajectory.sample(times, 4)``;
* several bodies at once (the motion penalties): a mapping such as the frames' dict of
  ``forward_kinematics`` or ``hyper_states``, or a list or tuple; their penalties are summed,
  every frame origin's in one autograd node.

The modules: ``_motion.py`` (derivative and motion penalties), ``_limits.py`` (joint-limit
hinges), ``_common.py`` (their shared checks); the fused nodes are in
:mod:`torch_hyper._quadrature` and :mod:`torch_hyper._origin`.

Reduction over the samples (``reduction=``):

* ``"mean"`` (default): the mean of the per-sample squared norm over every batch axis;
* ``"trapezoid"`` / ``"simpson"``: the integral over time along axis ``time_dim`` of the batch,
  ``int |x^(j)(t)|^2 dt``, by the composite trapezoid rule (any grid, ``times`` or uniform
  spacing ``dt``) or composite Simpson's rule (uniform grid with an odd number >= 3 of samples;
  exact for the integrand's cubic part, error O(dt^4)); the other batch axes are then averaged.

Rotational part (``rotation=``), weighted separately from the translational part:

* ``"angular"`` (default): derivatives of the spatial angular velocity ``w = vect(R' R^T)``
  (eq. (6)). Rotational jerk is ``w''`` and rotational snap is ``w'''`` (the rotational
  analogue of the third / fourth derivative of position, in rad/s^3 and rad/s^4). The series of
  ``w`` is exact: with ``Phi^ = R~ R^T`` (eq. (41)), ``R~' R~^T = Phi^' Phi^^T``, so
  ``w~ = vect(D(Phi^) Phi^^T)`` with ``D`` the derivative of a series; it has order K-1, so
  rotational jerk needs K >= 3 and rotational snap K >= 4.
* ``"phi"``: the squared Frobenius norm of the invariant tensor ``Phi_j = R^(j) R^T``
  (eq. (3)). Note that ``Phi_j`` is not zero for a constant angular velocity (e.g.
  ``Phi_2 = Phi_1' + Phi_1^2``, eq. (5)), so this also penalises centripetal-type terms.

Cost: in eager mode the translational term of :func:`motion_penalty` (and so :func:`jerk_penalty`
/ :func:`snap_penalty`), :func:`derivative_penalty` and :func:`joint_limit_penalty` each run as
one autograd node on the plain coefficient stack (:mod:`torch_hyper._quadrature`; the same
values, double backward included), or as plain ops with no node where nothing requires grad
(``torch.no_grad``, inference mode, constant inputs). Under ``torch.func`` transforms,
forward-mode AD, ``torch.compile``, for differentiated ``times``, limits or weights, or a point
that must be broadcast, they are composed op by op.
"""

from __future__ import annotations

from .._quadrature import _simpson_weights as _simpson_weights
from .._quadrature import time_integral as time_integral

# torque penalties live with the dynamics; re-exported so that every loss is found here
from ..dynamics._losses import torque_limit_penalty as torque_limit_penalty
from ..dynamics._losses import torque_rate_limit_penalty as torque_rate_limit_penalty
from ..dynamics._losses import torque_rate_penalty as torque_rate_penalty
from ._common import Body as Body
from ._limits import acceleration_limit_penalty as acceleration_limit_penalty
from ._limits import jerk_limit_penalty as jerk_limit_penalty
from ._limits import joint_limit_penalty as joint_limit_penalty
from ._limits import limit_penalty as limit_penalty
from ._limits import position_limit_penalty as position_limit_penalty
from ._limits import velocity_limit_penalty as velocity_limit_penalty
from ._motion import angular_velocity as angular_velocity
from ._motion import derivative_penalty as derivative_penalty
from ._motion import jerk_penalty as jerk_penalty
from ._motion import joint_jerk_penalty as joint_jerk_penalty
from ._motion import joint_snap_penalty as joint_snap_penalty
from ._motion import motion_penalty as motion_penalty
from ._motion import snap_penalty as snap_penalty

__all__ = [
    "time_integral",
    "derivative_penalty",
    "angular_velocity",
    "motion_penalty",
    "jerk_penalty",
    "snap_penalty",
    "joint_jerk_penalty",
    "joint_snap_penalty",
    "limit_penalty",
    "velocity_limit_penalty",
    "acceleration_limit_penalty",
    "jerk_limit_penalty",
    "position_limit_penalty",
    "joint_limit_penalty",
    "torque_rate_penalty",
    "torque_limit_penalty",
    "torque_rate_limit_penalty",
]
