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

The weights of a chunk are one more batched product: the powers ``s^r`` (r = 0..d) of each
sample's local variable (in hyper arithmetic: a few series products on ``(K+1, T)``) times its
piece's exact rational power-basis matrix (the one the hyper route uses); outside samples under
``"hold"`` get the end control point's weight 1 exactly. Banded, dense and hyper routes agree up
to rounding (the same polynomials, summed in another order: in float32 the banded route's error
against float64 is within twice the hyper route's, tests/test_bspline_banded.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor

from .._tensor import HyperTensor
from ._basis import BASIS_CACHE, MAX_BANDED_ENTRY_ELEMENTS, cache_blocker

if TYPE_CHECKING:
    from ._bspline import BSpline

__all__ = ["build_banded", "contract_banded", "banded_route"]


def _local_powers(spl: BSpline, t: Tensor) -> tuple[Tensor, Tensor, Tensor | None]:
    """Piece index and powers of the local variable of every sample.

    Args:
        spl: the spline (its structure only).
        t: (...) hyper or plain time, not differentiated.

    Returns:
        ``idx`` (T,) pieces (times flattened), ``s`` (K+1, T, d+1) coefficients of ``s^r``
        (``(1, T, d+1)`` values for plain ``t``), and for ``outside="hold"`` the (T,) code of
        each sample: 0 inside, 1 before the start, 2 after the end (else None).

    Raises:
        ValueError: a time outside ``[0, duration]`` under ``outside="raise"``.
    """
    t0 = t.primal if isinstance(t, HyperTensor) else t
    out = spl._outside_mask(t0)
    # hold: evaluated at t = 0 (as the hyper route), the weights are replaced afterwards
    inside = t if out is None else torch.where(out, torch.zeros_like(t0), t)
    idx, s = spl._local(inside)
    code = None
    if out is not None:
        late = t0 > spl._span
        idx = torch.where(late, spl.n_pieces - 1, torch.where(out, 0, idx))
        code = (out.to(torch.int64) + late.to(torch.int64)).reshape(-1)
    power, powers = s, [s]
    for _ in range(2, spl.degree + 1):
        power = power * s
        powers.append(power)
    sc = [x.coeffs if isinstance(x, HyperTensor) else x.unsqueeze(0) for x in powers]
    one = torch.zeros_like(sc[0])
    one[0] = 1.0  # s^0: the constant series
    stack = torch.stack([one, *sc], -1)
    return idx.reshape(-1), stack.reshape(one.shape[0], -1, spl.degree + 1), code


def build_banded(spl: BSpline, t: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The banded basis of ``spl`` at ``t`` in the chunked layout (see the module docstring).

    Args:
        spl: the spline (its structure only; the control points are not read).
        t: (...) hyper or plain time, not differentiated.

    Returns:
        ``weights`` (chunks, (K+1) c, d+1): chunk ``b``'s slot ``k c + j`` holds coefficient k
        of its sample j's weights (zeros in unused slots); ``rows`` ((K+1) T,): entry
        ``k T + t`` is the row of the flattened product ``(chunks (K+1) c, n)`` that holds
        coefficient k of sample t (times flattened); ``windows`` (chunks, d+1): the control
        points of each chunk.

    Raises:
        ValueError: a time outside ``[0, duration]`` under ``outside="raise"``.
    """
    idx, powers, code = _local_powers(spl, t)
    k1, d1, n_pieces = powers.shape[0], spl.degree + 1, spl.n_pieces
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
    # the weights of a chunk: its samples' powers of s times its piece's power-basis matrix
    laid = powers.new_zeros(chunks, k1, c, d1)
    laid[chunk, :, slot] = powers.transpose(0, 1)
    a = spl._piece_matrix(powers.dtype)[piece]  # (chunks, d+1, d+1), rounded once
    weights = torch.bmm(laid.reshape(chunks, k1 * c, d1), a).reshape(chunks, k1, c, d1)
    if code is not None:
        # hold: the end control point with weight 1 and zero derivatives (the hyper route's
        # constant end series), set exactly
        o = (code > 0).nonzero().squeeze(-1)
        ends = powers.new_zeros(len(o), k1, d1)
        ends[:, 0, 0] = (code[o] == 1).to(powers.dtype)
        ends[:, 0, d1 - 1] = (code[o] == 2).to(powers.dtype)
        weights[chunk[o], :, slot[o]] = ends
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
