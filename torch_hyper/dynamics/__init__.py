"""Inverse dynamics along hyper joint trajectories: exact torques and their time derivatives."""

from ._model import RigidBodyModel as RigidBodyModel
from ._model import from_urdf as from_urdf

__all__ = ["RigidBodyModel", "from_urdf"]
