"""Robot models shipped with torch_hyper.

* :func:`iiwa7`: the KUKA LBR iiwa 7 R800 from its datasheet (URDF, pk chain, ScrewChain,
  joint limits).
* :func:`iiwa7_paper`: the screw geometry that reproduces the paper's Table I (not the
  datasheet geometry; see its docstring).
"""

from ._iiwa7 import IIWA7_URDF_PATH as IIWA7_URDF_PATH
from ._iiwa7 import Iiwa7 as Iiwa7
from ._iiwa7 import iiwa7 as iiwa7
from ._paper import PAPER_DELTA as PAPER_DELTA
from ._paper import PAPER_T as PAPER_T
from ._paper import iiwa7_paper as iiwa7_paper
from ._paper import paper_hyper_state as paper_hyper_state
from ._paper import paper_trajectory as paper_trajectory

__all__ = [
    "IIWA7_URDF_PATH",
    "Iiwa7",
    "PAPER_DELTA",
    "PAPER_T",
    "iiwa7",
    "iiwa7_paper",
    "paper_hyper_state",
    "paper_trajectory",
]
