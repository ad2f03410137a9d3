"""Serial chains: screws, the Theorem-2 hyper-state (eq. (48)) and its fast backward.

Modules, one concern each:

* :mod:`._screw`: :class:`ScrewChain`, the user-facing chain (validation, plain FK, routes).
* :mod:`._plan`: the chain constants and the preallocated, chunked Theorem-2 plan (forward).
* :mod:`._adjoint`: the hand-derived "wrench" adjoint of the plan (reverse mode).
* :mod:`._pool`: the bounded pool of tape slots of the fast backward.
* :mod:`._ops`: op lists of the plan and the adjoint (fused ordered calls).
* :mod:`._backward`: :func:`theorem2_coeffs`: routing between the plan, its
  ``autograd.Function`` and the autograd twin; :func:`plain_poe`.
* :mod:`._reference`: the out-of-place autograd twin and the HyperTensor POE route.

The layer sits on :mod:`torch_hyper._se3` and below :mod:`torch_hyper.pk`, which it never
imports at module level.
"""

from ._backward import SAVE_BYTES as SAVE_BYTES
from ._backward import plain_poe as plain_poe
from ._backward import theorem2_coeffs as theorem2_coeffs
from ._plan import CHUNK as CHUNK
from ._screw import ScrewChain as ScrewChain

__all__ = ["CHUNK", "SAVE_BYTES", "ScrewChain", "plain_poe", "theorem2_coeffs"]
