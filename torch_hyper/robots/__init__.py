"""Robot models shipped with torch_hyper.

* :data:`ROBOTS`: the registry (name -> :class:`Robot`: URDF, end link, joint limits) behind
  ``torch-hyper profile --robot``; adding a robot = one entry + its URDF in ``assets/``.
* :func:`iiwa7`: the KUKA LBR iiwa 7 R800 from its datasheet (URDF, pk chain, ScrewChain,
  joint limits).
* :func:`table1_chain` (old name ``iiwa7_paper``): the screw geometry that reproduces the
  paper's Table I; its docstring says how it differs from the iiwa.
"""

from ._iiwa7 import IIWA7_URDF_PATH as IIWA7_URDF_PATH
from ._iiwa7 import Iiwa7 as Iiwa7
from ._iiwa7 import iiwa7 as iiwa7
from ._paper import PAPER_DELTA as PAPER_DELTA
from ._paper import PAPER_T as PAPER_T
from ._paper import TABLE1 as TABLE1
from ._paper import iiwa7_paper as iiwa7_paper
from ._paper import paper_hyper_state as paper_hyper_state
from ._paper import paper_trajectory as paper_trajectory
from ._paper import table1_chain as table1_chain
from ._registry import ROBOTS as ROBOTS
from ._registry import Limits as Limits
from ._registry import Robot as Robot
from ._registry import get_robot as get_robot
from ._urdf import check_urdf_tree as check_urdf_tree

__all__ = [
    "IIWA7_URDF_PATH",
    "Iiwa7",
    "Limits",
    "PAPER_DELTA",
    "PAPER_T",
    "ROBOTS",
    "Robot",
    "TABLE1",
    "check_urdf_tree",
    "get_robot",
    "iiwa7",
    "iiwa7_paper",
    "paper_hyper_state",
    "paper_trajectory",
    "table1_chain",
]
