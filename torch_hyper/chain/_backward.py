"""Theorem 2 on plain tensors: the chunked fast path, its autograd.Function and the routing.

:func:`theorem2_coeffs` picks one of three routes for the joint coefficient stack ``qc``:

* no AD at all: the preallocated plan (:class:`._plan._Plan`), chunk by chunk;
* reverse-mode autograd on ``qc`` only (the optimiser / training case): :class:`_Theorem2`,
  an ``autograd.Function`` whose forward is the same chunked plan and whose backward is the
  hand-derived "wrench" adjoint :class:`._adjoint._Adjoint` (no reverse sweep: a
  joint-independent wrench series paired with each joint's hyper screw), also chunked, so
  memory stays bounded at any batch size. The forward's tape of a chunk is the hyper screws
  ``Ad_(H^(k)) J_k`` and the plain end pose; the last chunk's stays in the plan's buffers, the
  other chunks run in tape slots of a pool kept across calls (:mod:`._pool`, at most
  :data:`SAVE_BYTES` in all), whose backward recomputes nothing. Chunks beyond the budget
  recompute the plain stages and take the adjoint's sweep form (long chunks, no product
  rerun) or rerun the tape (:meth:`._plan._Plan.rerun_tape`, short chunks). The result ``H``
  is read back from the forward's output. Under
  ``create_graph=True`` (a Hessian-vector product, a gradient penalty) the backward instead
  differentiates the autograd twin, so double backward is exact too (at the twin's cost);
* anything else (the chain geometry requiring grad, forward-mode duals, ``torch.func``
  transforms): the out-of-place autograd twin (:func:`._reference._theorem2_block`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
import torch.autograd.forward_ad as fwAD
from torch import Tensor

from .._reuse import reusable
from ._adjoint import _Adjoint, adjoint_of
from ._plan import CHUNK, _ChainConsts, _Plan
from ._pool import tape_slots
from ._reference import _theorem2_block

__all__ = [
    "FAST_BACKWARD",
    "SAVE_BYTES",
    "SAVE_CHUNK_BYTES",
    "plain_poe",
    "theorem2_coeffs",
    "theorem2_state",
]

#: largest number of bytes all tape slots (:mod:`._pool`) hold together: the forward of a
#: chunk with a slot writes its tape there; chunks beyond it recompute the plain stages in the
#: backward (memory bounded). The slots are kept for the next call. 64 MB: a slot holds the
#: hyper screws and the plain end pose, ``(6 n (K+1) + 12) b`` values: 3.6 MB per 2000 lanes at
#: order 4, n = 7 in float64: all chunks of B = 1e4, 18 of the 50 of B = 1e5 (float32: 36),
#: keeping the peak memory growth of B = 1e5 well under 300 MB.
SAVE_BYTES = 64 * 2**20

#: obsolete, kept for compatibility (no effect): tapes are no longer copied, see :mod:`._pool`
SAVE_CHUNK_BYTES = 2**20

#: ``False`` sends reverse mode on ``qc`` to the autograd twin (the path before the fast
#: backward existed); for benchmarks and debugging only.
FAST_BACKWARD = True


def _functorch_or_dual(*ts: Tensor) -> bool:
    """True when any input is wrapped by a torch.func transform or carries a forward-AD dual."""
    is_wrapped = getattr(torch._C._functorch, "is_functorch_wrapped_tensor", None)
    if is_wrapped is not None and any(is_wrapped(t) for t in ts):
        return True
    return any(fwAD.unpack_dual(t).tangent is not None for t in ts)


def _lanes(batch: int, chunk: int | None) -> int:
    """Lanes per plan: equal chunks rounded up to 16 lanes rather than full ones and a tail.

    At B = 1e4 five chunks of 2000 instead of 2048, saving the work on lanes that are dropped.
    """
    if batch == 0:
        return 1
    step = max(1, chunk or CHUNK)
    n_chunks = -(-batch // step)
    return min(batch, -(-batch // (16 * n_chunks)) * 16)


def _forward_chunks(
    qc: Tensor, consts: _ChainConsts, lanes: int, stamp: object | None = None
) -> tuple[Tensor, Tensor, list[_Plan]]:
    """The plan over all chunks, results in the hyper-state layout: ``(hc, pose, slots)``.

    ``hc`` (K+1, B, 3, 4), ``pose`` (B, 3, 4) batch first; ``stamp`` and ``slots`` as in
    :func:`run_chunks`.
    """
    order, batch = qc.shape[0] - 1, qc.shape[1]
    hc = torch.empty((order + 1, batch, 3, 4), dtype=qc.dtype, device=qc.device)
    hc[0] = consts.base
    pose = torch.empty((batch, 3, 4), dtype=qc.dtype, device=qc.device)

    def put(p: _Plan, b0: int, r: int, whole: bool) -> None:
        if whole:
            if order > 0:
                hc[1:].copy_(p.h.permute(0, 3, 1, 2))
            pose.copy_(p.prev[-1].permute(2, 0, 1))
            return
        if order > 0:
            hc[1:, b0 : b0 + r] = p.h[..., :r].permute(0, 3, 1, 2)
        pose[b0 : b0 + r] = p.prev[-1][..., :r].permute(2, 0, 1)

    return hc, pose, run_chunks(qc, consts, lanes, put, stamp)


def run_chunks(
    qc: Tensor,
    consts: _ChainConsts,
    lanes: int,
    put: Callable[[_Plan, int, int, bool], None],
    stamp: object | None = None,
) -> list[_Plan]:
    """The plan over all chunks; ``put(plan, b0, r, whole)`` takes each chunk's results.

    ``put`` reads the chunk's ``h[..., :r]`` and ``prev[-1][..., :r]`` (samples ``b0:b0+r``;
    ``whole``: one chunk filling the plan, no slicing needed). With ``stamp`` (the fast
    backward's forward) every chunk but the last that gets a tape slot
    (:func:`._pool.tape_slots`, within :data:`SAVE_BYTES`) runs in its slot with its tape, and
    the last chunk runs in the root plan with its tape; each is marked ``.stamp = stamp`` (a
    backward finding the mark uses the tape in place; any later run of that plan clears it).
    Returns the slots.
    """
    order, batch = qc.shape[0] - 1, qc.shape[1]
    if batch == 0:
        return []
    plan = consts.plan(order, lanes)
    starts = range(0, batch, plan.b)
    slots: list[_Plan] = []
    if stamp is not None and len(starts) > 1:
        slots = tape_slots(plan, len(starts) - 1, SAVE_BYTES)
    for c, b0 in enumerate(starts):
        b1 = min(b0 + plan.b, batch)
        r = b1 - b0
        last = c == len(starts) - 1
        p = slots[c] if c < len(slots) else plan
        # a short last chunk reuses the full plan: the stale lanes hold finite values of the
        # previous chunk, every op is lane-wise, and their results are dropped
        whole = r == batch == p.b  # one chunk filling the plan: no slicing (small batches)
        if whole:
            p.q.copy_(qc.permute(0, 2, 1))
        else:
            p.q[:, :, :r].copy_(qc[:, b0:b1].permute(0, 2, 1))
        p.run(tape=p is not plan or (last and stamp is not None))
        put(p, b0, r, whole)
        if p is not plan:
            p.stamp = stamp
    if stamp is not None:
        plan.stamp = stamp
    return slots


def _backward_chunks(
    qc: Tensor,
    hc: Tensor,
    consts: _ChainConsts,
    lanes: int,
    slots: list[_Plan],
    g_hc: Tensor,
    g_pose: Tensor,
    stamp: object | None = None,
) -> Tensor:
    """Cotangent of ``qc`` (K+1, B, n) from those of the hyper-state layout (see
    :func:`backward_chunks`): ``g_hc`` (K+1, B, 3, 4), ``g_pose`` (B, 3, 4); ``hc`` is the
    forward's result."""
    order = qc.shape[0] - 1

    def fill(adj: _Adjoint, b0: int, r: int, whole: bool, in_place: bool) -> None:
        if whole:
            if order > 0:
                adj.g_h.copy_(g_hc[1:].permute(0, 2, 3, 1))
                if not in_place:
                    adj.h_in.copy_(hc[1:].permute(0, 2, 3, 1))
            adj.g_pose.copy_(g_pose.permute(1, 2, 0))
            return
        b1 = b0 + r
        if order > 0:
            adj.g_h[..., :r].copy_(g_hc[1:, b0:b1].permute(0, 2, 3, 1))
            if not in_place:
                adj.h_in[..., :r].copy_(hc[1:, b0:b1].permute(0, 2, 3, 1))
        adj.g_pose[..., :r].copy_(g_pose[b0:b1].permute(1, 2, 0))

    return backward_chunks(qc, consts, lanes, slots, fill, stamp)


def backward_chunks(
    qc: Tensor,
    consts: _ChainConsts,
    lanes: int,
    slots: list[_Plan],
    fill: Callable[[_Adjoint, int, int, bool, bool], None],
    stamp: object | None = None,
) -> Tensor:
    """Cotangent of ``qc`` (K+1, B, n) by the adjoint, chunk by chunk, last chunk first.

    ``fill(adj, b0, r, whole, in_place)`` writes the adjoint's inputs for samples
    ``b0:b0+r``: ``g_h``, ``g_pose`` and, unless ``in_place``, ``h_in`` (the forward's ``H``).
    A chunk's tape comes from its slot (``slots[c]``, when it still holds this call's forward:
    ``.stamp is stamp``, and belongs to this thread's plan; nothing is recomputed), from the
    root plan's buffers when they still hold the forward's last chunk (``in_place``), or, in
    the root plan, from a rerun (:meth:`._plan._Plan.rerun_tape`, short chunks) or a
    recomputation of the plain stages for the adjoint's sweep (:meth:`._plan._Plan.recompute`,
    long chunks).
    """
    order, batch = qc.shape[0] - 1, qc.shape[1]
    (gq,) = reusable("chain.gq", [tuple(qc.shape)], qc)  # fresh memory costs page faults
    if batch == 0:
        return gq
    plan = consts.plan(order, lanes)
    starts = list(range(0, batch, plan.b))
    for c in range(len(starts) - 1, -1, -1):
        b0 = starts[c]
        b1 = min(b0 + plan.b, batch)
        r = b1 - b0
        p, sweep = plan, False
        in_place = c == len(starts) - 1 and stamp is not None and plan.stamp is stamp
        if in_place:
            plan.stamp = None  # the forward's last chunk is still in the buffers: used once
        elif c < len(slots) and slots[c].root is plan and slots[c].stamp is stamp:
            # the slot (of this thread's plan) holds this chunk's tape; it stays valid for a
            # second backward
            p = slots[c]
        else:
            plan.q[:, :, :r].copy_(qc[:, b0:b1].permute(0, 2, 1))
            if plan.fused:
                plan.rerun_tape()
            else:  # long chunks: the sweep adjoint needs no tape, only a quarter of a forward
                plan.recompute()
                sweep = True
        adj = adjoint_of(p)
        whole = r == batch == p.b  # one chunk filling the plan: no slicing (small batches)
        fill(adj, b0, r, whole, in_place)
        adj.run(in_place, sweep)
        if whole:
            gq.copy_(adj.gq.permute(0, 2, 1))
        else:
            gq[:, b0:b1] = adj.gq[..., :r].permute(0, 2, 1)
    return gq.detach()  # a new tensor on the pooled memory: autograd keeps it, no clone


class _Theorem2(torch.autograd.Function):
    """``(hc, pose)`` of :func:`theorem2_coeffs` with the hand-derived adjoint as backward.

    Differentiates w.r.t. the joint coefficient stack only (every order, ``q0`` included); the
    chain geometry is a constant (geometry that requires grad takes the autograd twin).
    """

    @staticmethod
    def forward(
        ctx: Any,
        qc: Tensor,
        consts: _ChainConsts,
        lanes: int,
        end: tuple[Tensor | None, Tensor] | None = None,
    ) -> tuple[Tensor, Tensor]:
        stamp = object()
        hc, pose, slots = _forward_chunks(qc, consts, lanes, stamp)
        if end is not None:
            pose = _end_pose(pose, *end)
        ctx.save_for_backward(qc, hc)
        ctx.consts, ctx.lanes, ctx.slots, ctx.stamp = consts, lanes, slots, stamp
        ctx.end = end
        return hc, pose

    @staticmethod
    def backward(ctx: Any, g_hc: Tensor, g_pose: Tensor) -> tuple[Tensor | None, None, None, None]:
        qc, hc_out = ctx.saved_tensors
        consts: _ChainConsts = ctx.consts
        end: tuple[Tensor | None, Tensor] | None = ctx.end
        if torch.is_grad_enabled():
            # create_graph=True: the gradient itself must be differentiable; the adjoint's
            # in-place buffers are not, so differentiate the out-of-place twin instead
            with torch.enable_grad():
                hc, pose = _twin(qc, consts)
                if end is not None:
                    pose = _end_pose(pose, *end)
                # at order 0 the h stack is the constant base: only what depends on qc
                outs = [(o, g) for o, g in ((hc, g_hc), (pose, g_pose)) if o.requires_grad]
                (gq,) = torch.autograd.grad(
                    [o for o, _ in outs],
                    qc,
                    [g for _, g in outs],
                    create_graph=True,
                    allow_unused=True,
                )
            return gq, None, None, None
        if end is not None:
            # pose = [top @ home; bottom]: the cotangent of top is (g @ home^T)[:3] (the whole
            # product: one flat matrix product, as the autograd of the separate ops formed it)
            g_pose = (g_pose if end[0] is None else g_pose @ end[0].mT)[:, :3]
        gq = _backward_chunks(
            qc.detach(), hc_out, consts, ctx.lanes, ctx.slots, g_hc, g_pose, ctx.stamp
        )
        return gq, None, None, None


def _end_pose(top: Tensor, home: Tensor | None, bottom: Tensor) -> Tensor:
    """(B, 4, 4) ``[top; 0 0 0 1] @ home`` from the (B, 3, 4) top rows and its bottom row.

    ``bottom`` (1, 1, 4) is ``[0 0 0 1] @ home`` (``[0 0 0 1]`` without a home pose).
    """
    if home is not None:
        top = top @ home
    return torch.cat([top, bottom.expand(top.shape[0], 1, 4)], 1)


def _twin(qc: Tensor, consts: _ChainConsts) -> tuple[Tensor, Tensor]:
    """Theorem 2 by the out-of-place autograd twin, in one block: ``(hc, pose)``."""
    batch = qc.shape[1]
    h, top = _theorem2_block(qc.permute(0, 2, 1), consts)
    top0 = consts.base.reshape(1, 1, 3, 4).expand(1, batch, 3, 4)
    hc = torch.cat([top0, h.permute(0, 3, 1, 2)], 0)
    return hc, top.permute(2, 0, 1)


def _fast(
    qc: Tensor, consts: _ChainConsts, lanes: int, end: tuple[Tensor | None, Tensor] | None
) -> tuple[Tensor, Tensor]:
    """The buffered plan, through :class:`_Theorem2` when autograd records ``qc``.

    Eager only (:func:`_route` is a graph break under ``torch.compile``): the plan's ``out=``
    ops on preallocated buffers are not traceable, and need not be.
    """
    if torch.is_grad_enabled() and qc.requires_grad:
        if not FAST_BACKWARD:
            hc, pose = _twin(qc, consts)
        else:
            # the end pose is formed inside the Function: no autograd nodes of its own
            hc, pose = _Theorem2.apply(qc, consts, lanes, end)
            return hc, pose
    else:
        hc, pose, _ = _forward_chunks(qc, consts, lanes)
    return hc, pose if end is None else _end_pose(pose, *end)


def theorem2_coeffs(
    qc: Tensor,
    axes: Tensor,
    points: Tensor,
    revolute: Sequence[bool],
    *,
    chunk: int | None = None,
    consts: _ChainConsts | None = None,
) -> tuple[Tensor, Tensor]:
    """Hyper-state of a product-of-exponentials chain by Theorem 2 (eq. (48)), plain tensors.

    Algorithm:

    1. Split the joint series into primal ``q`` and nilpotent increment ``dq`` (eq. (51)); the
       series of ``sin dq`` and ``1 - cos dq`` terminate because ``dq`` has no e^0 term.
    2. Walk the chain with the plain poses ``P_k`` and move every screw to its current place:
       direction ``w = R u_k``, axis point ``c = R p_k + t``, moment ``v = c x w``
       (eqs. (49)-(50) with the fixed-frame axis of joint k at the current configuration).
    3. Build ``exp(J dq) - I = sin(dq) J + (1 - cos dq) J^2`` (revolute: ``J^3 = -J`` for a
       unit zero-pitch screw) or ``dq J`` (prismatic, ``J^2 = 0``): no matrix exponential.
    4. Multiply the factors in order (eq. (48)). Only the top 3x4 block is stored (the bottom
       row of every non-constant coefficient is zero), the e^0 term of every factor is the
       identity, so coefficient m of a product gains ``A_m + sum_p H_p A_(m-p)`` over
       p = 1..m-1: a (K+1)-Toeplitz contraction done as 3(K-1) fused multiply-adds over the
       whole chunk of samples.

    Gradients: reverse mode w.r.t. ``qc`` runs the hand-derived adjoint of these steps, chunked
    (see the module docstring); ``axes``/``points`` that require grad, forward-mode AD and
    ``torch.func`` transforms use the out-of-place autograd twin (one block).

    Args:
        qc: (K+1, B, n) normalised Taylor coefficients of the joint values (coefficient j is
            q^(j)/j!).
        axes: (n, 3) unit screw directions at the zero configuration, dtype/device of ``qc``.
        points: (n, 3) a point on each axis (ignored for prismatic joints).
        revolute: n flags, True for revolute, False for prismatic.
        chunk: samples per block (default :data:`CHUNK`); the autograd twin uses one block.
        consts: precomputed :class:`_ChainConsts` (optional, saves a few small ops).

    Returns:
        ``(hc, pose)``: ``hc`` (K+1, B, 3, 4) coefficients of the top three rows of ``h``
        (eq. (40); coefficient 0 is ``[I | 0]``); ``pose`` (B, 3, 4) top rows of the plain
        pose ``P_n(q)`` (no home pose).
    """
    if qc.ndim != 3:
        raise ValueError(f"qc must have shape (K+1, B, n), got {tuple(qc.shape)}")
    route = _route if torch.compiler.is_compiling() else _route_eager
    return route(qc, axes, points, revolute, chunk, consts)


def theorem2_state(
    qc: Tensor,
    axes: Tensor,
    points: Tensor,
    revolute: Sequence[bool],
    home: Tensor | None,
    bottom: Tensor,
    consts: _ChainConsts | None = None,
) -> tuple[Tensor, Tensor]:
    """:func:`theorem2_coeffs` with the whole end pose: ``(hc, [pose; 0 0 0 1] @ home)``.

    For :meth:`ScrewChain.hyper_state_coeffs`: on the fast backward route the (B, 4, 4) end
    pose is formed inside the ``autograd.Function`` (its cotangent mapped back by
    ``g[:3] @ home^T``), saving the autograd nodes of the product and the concatenation.

    Args:
        qc, axes, points, revolute, consts: as in :func:`theorem2_coeffs`.
        home: (4, 4) home pose (a constant), or None.
        bottom: (1, 1, 4) ``[0 0 0 1] @ home`` (``[0 0 0 1]`` without a home pose).

    Returns:
        ``(hc, pose)``: ``hc`` (K+1, B, 3, 4) as in :func:`theorem2_coeffs`, ``pose`` (B, 4, 4).
    """
    if qc.ndim != 3:
        raise ValueError(f"qc must have shape (K+1, B, n), got {tuple(qc.shape)}")
    route = _route if torch.compiler.is_compiling() else _route_eager
    return route(qc, axes, points, revolute, None, consts, (home, bottom))


def _route_eager(
    qc: Tensor,
    axes: Tensor,
    points: Tensor,
    revolute: Sequence[bool],
    chunk: int | None,
    consts: _ChainConsts | None,
    end: tuple[Tensor | None, Tensor] | None = None,
) -> tuple[Tensor, Tensor]:
    """:func:`theorem2_coeffs` after its shape check; eager (a graph break under compile).

    With ``end = (home, bottom)`` the pose returned is :func:`_end_pose` of the top rows.
    """
    if consts is None:
        consts = _ChainConsts(axes, points, revolute)
    if qc.shape[2] != consts.n:
        raise ValueError(f"qc has {qc.shape[2]} joints, the chain has {consts.n}")
    geometry_grad = torch.is_grad_enabled() and (axes.requires_grad or points.requires_grad)
    if geometry_grad or _functorch_or_dual(qc, axes, points):
        # geometry ignores consts here: it must stay connected to axes/points
        cst = _ChainConsts(axes, points, revolute) if geometry_grad else consts
        hc, pose = _twin(qc, cst)
        return hc, pose if end is None else _end_pose(pose, *end)
    return _fast(qc, consts, _lanes(qc.shape[1], chunk), end)


#: :func:`_route_eager` as a graph break under ``torch.compile`` (the plan's ``out=`` ops on
#: preallocated buffers are not traceable); eager calls skip the wrapper (about 8 us a call)
_route = torch.compiler.disable(_route_eager)


def plain_poe(
    q: Tensor,
    axes: Tensor,
    points: Tensor,
    revolute: Sequence[bool],
    consts: _ChainConsts | None = None,
) -> Tensor:
    """Plain batched product of exponentials ``P_n(q)`` (eq. (47), no home pose).

    Args:
        q: (..., n) joint values.
        axes: (n, 3) unit directions. points: (n, 3) points on the axes.
        revolute: n flags.
        consts: precomputed :class:`_ChainConsts` of the same chain (optional).

    Returns:
        (..., 4, 4) pose.
    """
    batch_shape = q.shape[:-1]
    n = q.shape[-1]
    _, top = theorem2_coeffs(q.reshape(1, -1, n), axes, points, revolute, consts=consts)
    return _assemble_pose(top, batch_shape)


def _assemble_pose(top: Tensor, batch_shape: torch.Size) -> Tensor:
    """(B, 3, 4) top rows -> (*batch, 4, 4) homogeneous pose."""
    bottom = top.new_tensor([0.0, 0.0, 0.0, 1.0]).expand(top.shape[0], 1, 4)
    return torch.cat([top, bottom], 1).reshape(batch_shape + (4, 4))
