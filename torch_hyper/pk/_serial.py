"""Serial sub-chains of pk chains that keep the chain's dtype and device."""

from __future__ import annotations

import pytorch_kinematics as pk

__all__ = ["serial_chain"]


def serial_chain(chain: pk.Chain, end: str, root: str | None = None) -> pk.SerialChain:
    """The serial sub-chain of ``chain`` from ``root`` to ``end``, in the chain's dtype.

    ``pytorch_kinematics.SerialChain(chain, end)`` rebuilds its chain in float32 unless told
    otherwise and then fails on a float64 chain (``expected scalar type Double but found
    Float``); this passes the chain's dtype and device.

    Args:
        chain: a pk ``Chain`` (any dtype).
        end: name of the end frame.
        root: name of the root frame; None for the chain's root.

    Returns:
        A ``pytorch_kinematics.SerialChain`` with ``dtype == chain.dtype``. As in pk, its root
        frame is the origin of the sub-chain (the root's own offset is dropped).

    Raises:
        TypeError: ``chain`` is not a pk chain.
        ValueError: ``end`` or ``root`` is not a frame of the chain, or ``root`` is not an
            ancestor of ``end``.
    """
    if not isinstance(chain, pk.Chain):
        raise TypeError(f"expected a pytorch_kinematics Chain, got {type(chain).__name__}")
    names = chain.get_frame_names(exclude_fixed=False)
    for what, name in (("end", end), ("root", root)):
        if name is not None and name not in names:
            raise ValueError(f"{what} frame {name!r} is not in the chain; frames: {names}")
    if root is not None:
        path = [chain.idx_to_frame[int(i)] for i in chain.parents_indices[chain.frame_to_idx[end]]]
        if root not in path:
            raise ValueError(f"root frame {root!r} is not on the path to {end!r}: {path}")
    out = pk.SerialChain(chain, end, root or "", dtype=chain.dtype, device=chain.device)
    return out.to(dtype=chain.dtype, device=chain.device)
