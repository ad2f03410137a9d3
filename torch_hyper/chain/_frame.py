"""The end frame's hyper transform ``g~ = h g`` (eq. (39)) straight from the Theorem-2 plan.

A pytorch-kinematics frame is the series ``g~`` (K+1, B, 4, 4) of its pose, not the hyper-state
``(h, g)``. Formed from :meth:`ScrewChain.hyper_state_coeffs` it costs two batch-order copies
there (the plan's batch-last chunks into ``h`` (K+1, B, 3, 4) and back for a product with
the samples innermost) and two more in the backward, about a quarter of forward + backward at
B = 1e4. Here each chunk's ``H`` and plain pose go from the plan's buffers straight into the
chunk's lanes of a (K+1, 4, 4, B) block, and the backward writes the adjoint's inputs straight
from the cotangent's lanes (:func:`._backward.run_chunks`, :func:`._backward.backward_chunks`).

With ``g = [P; 0 0 0 1] home`` (``P`` the plan's top rows of ``P_n``) and ``G = g[:3]``:
``g~_0 = g``, ``g~_j = [h_j g; 0] = [H_j[:, :3] G + H_j[:, 3] g_3; 0]`` (``g_3`` the bottom
row of ``home``). The cotangents, from ``Gt_j`` (top rows of coefficient j, j = 0..K):
``dL/dH_j = Gt_j g^T`` and ``dL/dG = Gt_0 + sum_j H_j[:, :3]^T Gt_j``, ``dL/dP = dL/dG home^T``.
"""

from __future__ import annotations

from typing import Any, cast

import torch
from torch import Tensor

from .._reuse import reusable
from ._adjoint import _Adjoint
from ._backward import _end_pose, _lanes, _twin, backward_chunks, run_chunks
from ._plan import _ChainConsts, _Plan

__all__ = ["frame_series", "theorem2_frame"]


def frame_series(hc: Tensor, pose: Tensor) -> Tensor:
    """``g~`` (K+1, B, 4, 4) from a hyper-state ``hc`` (K+1, B, 3, 4), ``pose`` (B, 4, 4),
    out of place (differentiable by autograd, any AD mode)."""
    top = hc[1:] @ pose
    return torch.cat([pose[None], torch.cat([top, torch.zeros_like(top[..., :1, :])], -2)], 0)


def theorem2_frame(qc: Tensor, consts: _ChainConsts, home: Tensor | None, bottom: Tensor) -> Tensor:
    """``g~`` (K+1, B, 4, 4) of the end frame by the chunked plan; reverse mode on ``qc`` by
    the hand-derived adjoint (:class:`_FrameTheorem2`).

    Plain reverse mode only (no ``torch.func`` wrapping, no forward-mode dual, constant
    geometry): the caller routes anything else through :func:`frame_series` of the
    hyper-state. The result is a view of a batch-last block (the samples innermost).

    Args:
        qc: (K+1, B, n) joint coefficients. consts: the chain's :class:`._plan._ChainConsts`.
        home: (4, 4) home pose or None. bottom: (1, 1, 4) ``[0 0 0 1] home``.
    """
    lanes = _lanes(qc.shape[1], None)
    if torch.is_grad_enabled() and qc.requires_grad:
        return cast(Tensor, _FrameTheorem2.apply(qc, consts, lanes, home, bottom))
    return _FrameOut(qc, home, bottom).forward(consts, lanes)[0]


class _FrameOut:
    """The (K+1, 4, 4, B) block of one call and the chunk writers of its forward and backward.

    ``hs`` (K, 3, 4, B) keeps the forward's ``H`` for the adjoint (all chunks but one in place
    need it); ``blk[0, :3]`` is ``G``.
    """

    def __init__(self, qc: Tensor, home: Tensor | None, bottom: Tensor) -> None:
        order, batch = qc.shape[0] - 1, qc.shape[1]
        self.qc, self.home, self.order = qc, home, order
        self.row = bottom.reshape(4)
        #: the bottom row is [0 0 0 1] (a rigid home pose): its column terms are copies
        self.unit_row = bool(torch.equal(self.row, torch.eye(4, dtype=qc.dtype)[3].to(qc.device)))
        # from the pool: fresh memory costs page faults (the result is the user's until dropped)
        self.blk, self.hs = reusable(
            "chain.frame", [(order + 1, 4, 4, batch), (order, 3, 4, batch)], qc
        )
        self.blk[0, 3] = self.row[:, None]
        self.blk[1:, 3] = 0.0

    def forward(self, consts: _ChainConsts, lanes: int, stamp: object | None = None) -> Any:
        """Run the plan; returns ``(g~ view (K+1, B, 4, 4), slots)``."""
        slots = run_chunks(self.qc, consts, lanes, self._put, stamp)
        self.versions = (self.blk._version, self.hs._version)
        return self.blk.permute(0, 3, 1, 2), slots

    def intact(self) -> bool:
        """Whether ``blk`` and ``hs`` still hold this call's forward: the pool hands them to a
        later call once nothing else refers to their memory, and a saved-tensor hook (offload,
        non-reentrant checkpointing) replaces the saved result, which alone kept them held;
        any later write bumps their version counters."""
        return (self.blk._version, self.hs._version) == self.versions

    def _put(self, p: _Plan, b0: int, r: int, whole: bool) -> None:
        lanes = slice(b0, b0 + r)
        top = self.blk[0, :3, :, lanes]  # G = P home (3, 4, r)
        pn = p.prev[-1][..., :r]
        if self.home is None:
            top.copy_(pn)
        else:
            torch.mul(pn[:, 0, None, :], self.home[0, :, None], out=top)
            for k in (1, 2, 3):
                top.addcmul_(pn[:, k, None, :], self.home[k, :, None])
        if self.order == 0:
            return
        h = p.h[..., :r]
        self.hs[..., lanes].copy_(h)
        dst = self.blk[1:, :3, :, lanes]  # H_j[:, :3] G + H_j[:, 3] g_3
        torch.mul(h[:, :, 0, None, :], top[None, 0], out=dst)
        for k in (1, 2):
            dst.addcmul_(h[:, :, k, None, :], top[None, k])
        if self.unit_row:
            dst[:, :, 3].add_(h[:, :, 3])
        else:
            dst.addcmul_(h[:, :, 3, None, :], self.row[:, None])

    def backward(
        self, gout: Tensor, consts: _ChainConsts, lanes: int, slots: list[_Plan], stamp: object
    ) -> Tensor:
        """Cotangent of ``qc`` from that of ``g~`` (K+1, B, 4, 4), any strides."""
        gl = gout.permute(0, 2, 3, 1)  # (K+1, 4, 4, B); stride-0 cotangents stay unexpanded
        order, home, blk, hs = self.order, self.home, self.blk, self.hs
        dg = blk.new_empty((3, 4, min(lanes, blk.shape[-1]))) if home is not None else None

        def fill(adj: _Adjoint, b0: int, r: int, whole: bool, in_place: bool) -> None:
            ln = slice(b0, b0 + r)
            top = blk[0, :3, :, ln]
            g_top = adj.g_pose[..., :r] if dg is None else dg[..., :r]  # dL/dG
            g_top.copy_(gl[0, :3, :, ln])
            if order > 0:
                gt = gl[1:, :3, :, ln]  # (K, 3, 4, r)
                gh = adj.g_h[..., :r]
                # dL/dH_j[:, k] = sum_c Gt_j[:, c] g[k, c]
                rot = gh[:, :, :3]
                torch.mul(gt[:, :, None, 0], top[None, None, :, 0], out=rot)
                for c in (1, 2, 3):
                    rot.addcmul_(gt[:, :, None, c], top[None, None, :, c])
                if self.unit_row:
                    gh[:, :, 3].copy_(gt[:, :, 3])
                else:
                    torch.mul(gt[:, :, 0], self.row[0], out=gh[:, :, 3])
                    for c in (1, 2, 3):
                        gh[:, :, 3].add_(gt[:, :, c], alpha=float(self.row[c]))
                h = hs[..., ln]
                for j in range(order):  # dL/dG += H_j[:, :3]^T Gt_j
                    for i in range(3):
                        g_top.addcmul_(h[j, i, :3, None, :], gt[j, i, None])
                if not in_place:
                    adj.h_in[..., :r].copy_(h)
            if dg is not None and home is not None:  # dL/dP = dL/dG home^T
                gp = adj.g_pose[..., :r]
                torch.mul(g_top[:, None, 0], home[None, :, 0, None], out=gp)
                for c in (1, 2, 3):
                    gp.addcmul_(g_top[:, None, c], home[None, :, c, None])

        return backward_chunks(self.qc, consts, lanes, slots, fill, stamp)


class _FrameTheorem2(torch.autograd.Function):
    """:func:`theorem2_frame` with the hand-derived adjoint as backward.

    Under ``create_graph=True`` the backward differentiates the out-of-place twin instead (as
    :class:`._backward._Theorem2` does), so second derivatives are exact.
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any,
        qc: Tensor,
        consts: _ChainConsts,
        lanes: int,
        home: Tensor | None,
        bottom: Tensor,
    ) -> Tensor:
        stamp = object()
        out = _FrameOut(qc.detach(), home, bottom)
        frame, slots = out.forward(consts, lanes, stamp)
        # the output too: an in-place change of it (whose top rows the backward reads as G)
        # then fails at backward instead of giving a wrong gradient
        ctx.save_for_backward(qc, frame)
        ctx.out, ctx.consts, ctx.lanes, ctx.slots, ctx.stamp = out, consts, lanes, slots, stamp
        ctx.home, ctx.bottom = home, bottom
        return frame

    @staticmethod
    def backward(ctx: Any, gout: Tensor) -> tuple[Tensor | None, None, None, None, None]:
        qc, _ = ctx.saved_tensors
        out: _FrameOut = ctx.out
        create = torch.is_grad_enabled()
        # create_graph: the gradient itself must be differentiable; a block that a later call
        # has written: the adjoint would read that call's H and G. Both take the twin.
        if create or not out.intact():
            with torch.enable_grad():
                hc, top = _twin(qc, ctx.consts)
                frame = frame_series(hc, _end_pose(top, ctx.home, ctx.bottom))
                (gq,) = torch.autograd.grad(frame, qc, gout, create_graph=create)
            return gq, None, None, None, None
        gq = out.backward(gout, ctx.consts, ctx.lanes, ctx.slots, ctx.stamp)
        return gq, None, None, None, None
