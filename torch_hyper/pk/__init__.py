"""pytorch-kinematics bridge: exact hyper-states for any URDF/SDF/MJCF robot.

* :func:`forward_kinematics` / :func:`hyper_states`: pk's own FK run on HyperTensor joint values
  (every frame of a tree in one pass).
* :func:`screw_chain_from_pk` (also ``torch_hyper.ScrewChain.from_pk``): the spatial screws of a
  pk serial chain, for the fast Theorem-2 path.
* ``build_*_from_urdf`` / ``build_*_from_mjcf``: ordinary pk chains whose geometry is exact in
  the requested dtype (pk's own readers round every offset to float32).

See :mod:`torch_hyper.pk._bridge` for the list of pk calls covered with HyperTensor inputs.
"""

from ._bridge import forward_kinematics as forward_kinematics
from ._bridge import forward_kinematics_tensor as forward_kinematics_tensor
from ._bridge import hyper_states as hyper_states
from ._bridge import screw_chain_from_pk as screw_chain_from_pk
from ._loader import build_chain_from_mjcf as build_chain_from_mjcf
from ._loader import build_chain_from_urdf as build_chain_from_urdf
from ._loader import build_serial_chain_from_mjcf as build_serial_chain_from_mjcf
from ._loader import build_serial_chain_from_urdf as build_serial_chain_from_urdf

__all__ = [
    "build_chain_from_mjcf",
    "build_chain_from_urdf",
    "build_serial_chain_from_mjcf",
    "build_serial_chain_from_urdf",
    "forward_kinematics",
    "forward_kinematics_tensor",
    "hyper_states",
    "screw_chain_from_pk",
]
