"""torch_hyper: exact higher-order kinematics with nilpotent hypercomplex tensors.

A :class:`HyperTensor` holds ``x0 + x1 e + ... + xK e^K`` with ``e^(K+1) = 0``; evaluating any
function at ``variable(t, K)`` (``t + e``) gives all its time derivatives up to order K exactly.
Coefficients are normalised Taylor coefficients (``x_j = x^(j)/j!``); ``derivative(j)`` is
``j!`` times ``coeff(j)``.
"""

from . import dynamics as dynamics
from . import losses as losses
from . import pk as pk
from . import robots as robots
from . import rules as rules  # fills the HyperTensor rule table
from . import trajectory as trajectory
from ._jet import jet as jet
from ._lift import LiftMode as LiftMode
from ._lift import lift as lift
from ._release import release_buffers as release_buffers
from ._se3 import HyperSE3 as HyperSE3
from ._tensor import HyperTensor as HyperTensor
from ._tensor import constant as constant
from ._tensor import variable as variable
from .chain import ScrewChain as ScrewChain

__version__ = "0.1.0"

__all__ = [
    "dynamics",
    "HyperSE3",
    "HyperTensor",
    "LiftMode",
    "ScrewChain",
    "constant",
    "jet",
    "lift",
    "release_buffers",
    "losses",
    "pk",
    "robots",
    "trajectory",
    "variable",
]
