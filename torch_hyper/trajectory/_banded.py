"""The banded basis of a B-spline at fixed times: ``d+1`` weights per sample, not ``m``.

A degree-``d`` B-spline with ``m`` control points has, at any time, only ``d+1`` basis functions
that are not zero: on piece ``i`` those of control points ``i .. i+d``. The dense basis of
:mod:`._basis` stores all ``m`` columns (``(K+1) * T * m`` elements) and contracts them in one
matrix product; here each sample keeps its piece and its ``(K+1, d+1)`` local weights, so memory
and work grow with ``d+1`` instead of ``m``, and a grid whose dense basis is too large to cache
still avoids the hyper-arithmetic route.

Layout (built once per time grid, cached in :data:`~._basis.BASIS_CACHE`): the samples of each
piece are cut into *chunks* of ``c`` slots, every chunk holds samples of one piece only, so the
contraction is one batched matrix product ``(chunks, (K+1) c, d+1) @ (chunks, d+1, n)`` with
each chunk's window of ``d+1`` control points, followed by one row gather that puts the samples
back in their order. ``c`` is the largest sample count of a piece when that pads the batch to at
most twice the samples (one chunk per piece: a uniform grid), else the mean count per piece
(padding below ``T + L c``). Its backward is the transposed batched product and an
accumulation of ``chunks * (d+1)`` rows into the control points: no ``(K+1, T, m)`` tensor and
no hyper-arithmetic select backward.

The weights are the hyper-route evaluation for unit control points (Horner's rule in hyper
arithmetic on the piece's exact rational power-basis coefficients, with the same outside policy),
restricted to the ``d+1`` active columns: the banded and dense routes agree up to rounding.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor

from .._tensor import HyperTensor
from ._base import horner
from ._basis import BASIS_CACHE, MAX_BANDED_ENTRY_ELEMENTS, cache_blocker

if TYPE_CHECKING:
    from ._bspline import BSpline

__all__ = ["build_banded", "contract_banded", "banded_route"]


def _local_weights(spl: BSpline, t: Tensor) -> tuple[Tensor, Tensor]:
    """Piece index and the ``d+1`` active basis weights of every sample.

    Args:
        spl: the spline (its structure only).
        t: (...) hyper or plain time, not differentiated.

    Returns:
        ``idx`` (...) pieces and ``w`` (K+1, ..., d+1) coefficients (hyper ``t``) or
        (1, ..., d+1) values (plain ``t``): the weight of control point ``idx + l``.

    Raises:
        ValueError: a time outside ``[0, duration]`` under ``outside="raise"``.
    """
    t0 = t.primal if isinstance(t, HyperTensor) else t
    out = spl._outside_mask(t0)
    inside = t if out is None else torch.where(out, torch.zeros_like(t0), t)
    idx, s = spl._local(inside)
    w = horner(spl._piece_matrix()[idx].movedim(-2, 0), s.unsqueeze(-1))
    if out is not None:
        # hold: the end control point with weight 1 and zero derivatives, as the hyper route's
        # constant end series
        d = spl.degree
        late = t0 > spl._span
        ends = torch.zeros(2, d + 1, dtype=w.dtype, device=w.device)
        ends[0, 0] = ends[1, d] = 1.0
        w = torch.where(out.unsqueeze(-1), torch.where(late.unsqueeze(-1), ends[1], ends[0]), w)
        idx = torch.where(late, spl.n_pieces - 1, torch.where(out, 0, idx))
    wc = w.coeffs if isinstance(w, HyperTensor) else w.unsqueeze(0)
    return idx, wc


def build_banded(spl: BSpline, t: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The banded basis of ``spl`` at ``t`` in the chunked layout (see the module docstring).

    Args:
        spl: the spline (its structure only; the control points are not read).
        t: (...) hyper or plain time, not differentiated.

    Returns:
        ``weights`` (chunks, (K+1) c, d+1): chunk ``b``'s slot ``k c + j`` holds coefficient k
        of its sample j's weights (zeros in unused slots); ``rows`` ((K+1) T,): row of the
        flattened product holding coefficient k of sample t (``k T + t``, ``t`` in flattened
        time order); ``windows`` (chunks, d+1): the control points of each chunk.

    Raises:
        ValueError: a time outside ``[0, duration]`` under ``outside="raise"``.
    """
    idx, wc = _local_weights(spl, t)
    k1, d1, n_pieces = wc.shape[0], spl.degree + 1, spl.n_pieces
    idx = idx.reshape(-1)
    wc = wc.reshape(k1, -1, d1)
    n = idx.numel()
    dev = idx.device
    counts = torch.bincount(idx, minlength=n_pieces)
    most = int(counts.max()) if n else 0
    c = max(1, most if most * n_pieces <= 2 * n else -(-n // n_pieces))
    n_chunk = (counts + c - 1) // c
    first_chunk = torch.cumsum(n_chunk, 0) - n_chunk
    first_sorted = torch.cumsum(counts, 0) - counts
    # rank of each sample among its piece's samples (in time order: stable)
    order = torch.argsort(idx, stable=True)
    rank = torch.empty_like(idx)
    rank[order] = torch.arange(n, device=dev) - first_sorted[idx[order]]
    chunk, slot = first_chunk[idx] + rank // c, rank % c
    chunks = int(n_chunk.sum())
    piece = torch.repeat_interleave(torch.arange(n_pieces, device=dev), n_chunk)
    windows = piece.unsqueeze(-1) + torch.arange(d1, device=dev)
    weights = wc.new_zeros(chunks, k1, c, d1)
    weights[chunk, :, slot] = wc.transpose(0, 1)
    k = torch.arange(k1, device=dev).unsqueeze(1)
    rows = (chunk.unsqueeze(0) * k1 + k) * c + slot.unsqueeze(0)
    return weights.reshape(chunks, k1 * c, d1), rows.reshape(-1), windows


def contract_banded(banded: tuple[Tensor, Tensor, Tensor], p: Tensor, shape: torch.Size) -> Tensor:
    """``q = sum_l W[..., l] P[idx + l]``: the banded basis applied to the control points.

    Args:
        banded: :func:`build_banded`'s ``(weights, rows, windows)``.
        p: (m, n) control points (any autograd, ``torch.func`` transforms).
        shape: the time's coefficient shape, (K+1, *T) hyper or (*T) plain.

    Returns:
        (*shape, n).
    """
    weights, rows, windows = banded
    n = p.shape[-1]
    out = torch.bmm(weights, p.to(weights.dtype)[windows])  # (chunks, (K+1) c, n)
    return out.reshape(-1, n).index_select(0, rows).reshape(*shape, n)


def banded_route(spl: BSpline, t: Tensor) -> Tensor | None:
    """``spl(t)`` by the cached banded basis, or None where the route does not apply.

    It applies where the dense basis route would (a family known to be linear, a time that is not
    differentiated, not in inference mode; see :meth:`Trajectory._constant_time`).
    """
    tc = spl._constant_time(t, required=False)
    if tc is None or cache_blocker() is not None:
        return None
    hyper = isinstance(t, HyperTensor)

    def build() -> tuple[Tensor, Tensor, Tensor]:
        return build_banded(spl, HyperTensor.from_coeffs(tc) if hyper else tc)

    key = spl._basis_key(hyper, "banded")
    banded = BASIS_CACHE.get(key, tc, build, max_elements=MAX_BANDED_ENTRY_ELEMENTS)
    q = contract_banded(banded, spl.parameter_matrix(), tc.shape)
    return HyperTensor.from_coeffs(q) if hyper else q
