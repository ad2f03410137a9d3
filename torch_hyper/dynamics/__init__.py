"""Inverse dynamics along hyper joint trajectories: exact torques and their time derivatives.

``model = from_urdf(urdf)`` reads a URDF's inertias and joints; ``model.inverse_dynamics(q)``
for a HyperTensor ``q`` (..., n) of order K (e.g. ``trajectory.sample(times, K)``) runs the
recursive Newton-Euler algorithm in truncated Taylor arithmetic and returns the torques as a
HyperTensor of order K - 2: ``derivative(0)`` is tau [N m], ``derivative(1)`` the torque rate
[N m/s], and so on, exactly. Plain ``inverse_dynamics(q, qd, qdd)`` gives plain torques.
"""

from ._losses import TorqueProfile as TorqueProfile
from ._losses import torque_limit_penalty as torque_limit_penalty
from ._losses import torque_profile as torque_profile
from ._losses import torque_rate_limit_penalty as torque_rate_limit_penalty
from ._losses import torque_rate_penalty as torque_rate_penalty
from ._model import RigidBodyModel as RigidBodyModel
from ._model import from_urdf as from_urdf

__all__ = [
    "RigidBodyModel",
    "TorqueProfile",
    "from_urdf",
    "torque_limit_penalty",
    "torque_profile",
    "torque_rate_limit_penalty",
    "torque_rate_penalty",
]
