"""Compatibility alias: the chain layer now lives in :mod:`torch_hyper.chain`.

Kept so that ``from torch_hyper._chain import ScrewChain`` (and the kernel names) keep working.
"""

from .chain import CHUNK as CHUNK
from .chain import ScrewChain as ScrewChain
from .chain import plain_poe as plain_poe
from .chain import theorem2_coeffs as theorem2_coeffs
from .chain._backward import _assemble_pose as _assemble_pose
from .chain._plan import _ChainConsts as _ChainConsts
from .chain._plan import _Plan as _Plan
from .chain._plan import _skew as _skew
from .chain._reference import _screw_blocks as _screw_blocks
from .chain._reference import _theorem2_block as _theorem2_block

__all__ = ["CHUNK", "ScrewChain", "plain_poe", "theorem2_coeffs"]
