"""pytorch-kinematics bridge: exact hyper-states for any URDF/SDF/MJCF robot.

* :func:`forward_kinematics` / :func:`hyper_states`: every frame of a pk chain (any tree) in one
  pass, by the frame-tree kernel (Theorem 2 along the tree; ``method="lift"``: pk's own FK run
  on HyperTensor joint values, the reference).
* :func:`screw_chain_from_pk` (also ``torch_hyper.ScrewChain.from_pk``): the spatial screws of a
  pk serial chain, for the fast Theorem-2 path.
* ``build_*_from_urdf`` / ``build_*_from_mjcf`` / :func:`build_chain_from_sdf`: ordinary pk
  chains whose geometry is exact in the requested dtype (pk's own readers round every offset to
  float32); MJCF follows MuJoCo's kinematics (a floating base by ``body=<base>``, without
  missing mesh files, ``sites=False`` for a site named like a body), SDF the SDFormat
  specification. They take text (str or bytes, with or without an XML declaration) or a path.
* :func:`serial_chain`: a serial sub-chain in the chain's dtype (pk's ``SerialChain`` fails on
  float64 chains unless told the dtype).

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
from ._sdf import build_chain_from_sdf as build_chain_from_sdf
from ._serial import serial_chain as serial_chain

__all__ = [
    "build_chain_from_mjcf",
    "build_chain_from_sdf",
    "build_chain_from_urdf",
    "build_serial_chain_from_mjcf",
    "build_serial_chain_from_urdf",
    "forward_kinematics",
    "forward_kinematics_tensor",
    "hyper_states",
    "screw_chain_from_pk",
    "serial_chain",
]
