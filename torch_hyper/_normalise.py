"""``h = g~ g^-1`` (eq. (39)) of a hyper transform stack as one autograd node.

:meth:`torch_hyper.HyperSE3.from_transform` turns the coefficient stack of a hyper pose
``g~`` into the hyper-state ``h``. Written op by op (the reference route, still taken under
``torch.func``, forward-mode AD and ``torch.compile``) it is a batched 3x4 by 4x4 product and
a few index writes, about a dozen autograd nodes, and on the batch-last stacks of the pk
frame-tree kernel each of them copies. Here it is one node: forward and backward are a few
broadcast multiply-adds over the samples, in the samples-innermost layout, with the cotangent
written in the same layout (what the tree kernel's backward reads fastest).

With ``g = [R p; 0 1]`` the plain pose (coefficient 0) and the closed-form rigid inverse
``g^-1 = [R^T, -R^T p; 0 1]``, coefficient m of the top rows is

    h_m = [M_m | t_m - M_m p],    M_m = A_m R^T,    [A_m | t_m] = g~_m[:3]   (m = 0..K)

and with the cotangents ``[Gr_m | gt_m]`` of ``h_m`` and ``Gp`` of the returned pose:

    D_m = Gr_m - gt_m p^T,     dL/dA_m = D_m R,     dL/dt_m = gt_m,
    dL/dR = sum_m D_m^T A_m,   dL/dp = -sum_m M_m^T gt_m,     dL/dg~_0 += Gp,

the derivative of the closed form (as autograd through the reference route gives it); the
bottom rows of ``g~_m`` (m >= 1) get zero. Under ``create_graph=True`` the backward
differentiates the reference route instead, so double backward is exact too.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from ._quadrature import fusable
from ._reuse import reusable

__all__ = ["GRAD_SLOTS", "WIDE", "normalise", "normalise_reference"]

#: from this many samples on, the samples-innermost broadcast form (below it the batched
#: products of the reference, which take fewer ops)
WIDE = 512

#: pooled cotangents kept per shape: one per frame whose gradient is alive at once (all of a
#: robot's frames until the tree kernel's backward has read them)
GRAD_SLOTS = 32


def normalise_reference(c: Tensor) -> tuple[Tensor, Tensor]:
    """``(h34, pose)`` op by op: (K+1, ..., 3, 4) top rows of ``h`` and the plain pose.

    Args:
        c: (K+1, ..., 4, 4) coefficient stack of a hyper pose whose coefficient 0 is rigid.
    """
    pose = c[0]
    rt = pose[..., :3, :3].transpose(-1, -2)
    # closed-form rigid inverse, eq. (39): no general matrix inverse needed
    ginv = torch.zeros_like(pose)
    ginv[..., :3, :3] = rt
    ginv[..., :3, 3:] = -(rt @ pose[..., :3, 3:])
    ginv[..., 3, 3] = 1.0
    return c[..., :3, :] @ ginv, pose


def normalise(c: Tensor) -> tuple[Tensor, Tensor]:
    """``(h34, pose)`` of :func:`normalise_reference`, fused where it may be.

    One autograd node on plain real tensors in eager mode with a non-empty batch; the
    reference route under ``torch.func`` transforms, forward-mode AD, ``torch.compile`` or
    for an empty batch. ``pose`` is then a tensor of its own (not a view of ``c``).
    """
    if c.ndim < 3 or c.shape[1:-2].numel() == 0 or not fusable(c):
        return normalise_reference(c)
    if not (torch.is_grad_enabled() and c.requires_grad):
        with torch.no_grad():
            return _forward(c.detach())
    h34, pose = _Normalise.apply(c)
    return h34, pose


def _batch_last(t: Tensor, lead: int) -> Tensor:
    """(lead..., *B, r, s) -> a (lead..., r, s, Bf) view (a copy only where B cannot flatten)."""
    flat = t.flatten(lead, -3) if t.ndim > lead + 2 else t.unsqueeze(lead)
    return flat.movedim(lead, -1)


def _forward(c: Tensor) -> tuple[Tensor, Tensor]:
    k1, batch = c.shape[0], c.shape[1:-2]
    if batch.numel() < WIDE:  # few samples: the op count dominates, batched products
        return normalise_reference(c.detach())[0], c[0].clone()
    x = _batch_last(c, 1)  # (K+1, 4, 4, Bf)
    hb = _products(x)
    h34 = hb.movedim(-1, 1).reshape((k1,) + batch + (3, 4))
    return h34, c[0].clone()


def _narrow_backward(c: Tensor, gh: Tensor | None, gpose: Tensor | None) -> Tensor:
    """The adjoint for few samples: batched products in the (K+1, *B, 4, 4) layout."""
    pose = c[0]
    r, p = pose[..., :3, :3], pose[..., :3, 3]
    gc = torch.zeros_like(c)
    if gh is not None:
        ginv = torch.zeros_like(pose)
        ginv[..., :3, :3] = r.mT
        ginv[..., :3, 3] = -(r.mT @ p[..., None])[..., 0]
        ginv[..., 3, 3] = 1.0
        gc[..., :3, :] = gh @ ginv.mT  # through h_m = g~_m[:3] g^-1
        dg = (c[..., :3, :].mT @ gh).sum(0)  # dL/d(g^-1), (*B, 4, 4)
        u = dg[..., :3, 3]
        # g^-1 = [R^T, -R^T p]: dL/dR = dG^T - p u^T, dL/dp = -R u
        gc[0, ..., :3, :3] += dg[..., :3, :3].mT - p[..., :, None] * u[..., None, :]
        gc[0, ..., :3, 3] -= (r @ u[..., None])[..., 0]
    if gpose is not None:
        gc[0] += gpose
    return gc


def _products(x: Tensor) -> Tensor:
    """(K+1, 3, 4, Bf) top rows of ``h`` from the batch-last stack ``x`` (K+1, 4, 4, Bf)."""
    k1, bf = x.shape[0], x.shape[-1]
    a, t = x[:, :3, :3], x[:, :3, 3]
    r, p = x[0, :3, :3], x[0, :3, 3]
    hb = x.new_empty((k1, 3, 4, bf))
    m = hb[:, :, :3]
    # M[m, i, k] = sum_l A[m, i, l] R[k, l]
    torch.mul(a[:, :, 0, None], r[None, None, :, 0], out=m)
    m.addcmul_(a[:, :, 1, None], r[None, None, :, 1])
    m.addcmul_(a[:, :, 2, None], r[None, None, :, 2])
    col = hb[:, :, 3]
    col.copy_(t)
    for k in range(3):
        col.addcmul_(m[:, :, k], p[k], value=-1.0)
    return hb


class _Normalise(torch.autograd.Function):
    """``c`` (K+1, *B, 4, 4) -> ``(h34, pose)``; see the module docstring for the adjoint."""

    @staticmethod
    def forward(ctx: Any, c: Tensor) -> tuple[Tensor, Tensor]:  # type: ignore[override]
        h34, pose = _forward(c)
        # the result too: the backward reads its M_m, and an in-place change of it then fails
        # at backward instead of giving a wrong gradient
        ctx.save_for_backward(c, h34)
        ctx.set_materialize_grads(False)
        return h34, pose

    @staticmethod
    def backward(ctx: Any, gh: Tensor | None, gpose: Tensor | None) -> Tensor | None:  # type: ignore[override]
        c, h34 = ctx.saved_tensors
        if gh is None and gpose is None:
            return None
        if torch.is_grad_enabled():  # create_graph: the gradient itself must be differentiable
            with torch.enable_grad():
                h34, pose = normalise_reference(c)
                outs = [(o, g) for o, g in ((h34, gh), (pose, gpose)) if g is not None]
                (gc,) = torch.autograd.grad(
                    [o for o, _ in outs], c, [g for _, g in outs], create_graph=True
                )
            return gc
        k1, batch = c.shape[0], c.shape[1:-2]
        if batch.numel() < WIDE:
            return _narrow_backward(c, gh, gpose)
        x = _batch_last(c, 1)
        bf = x.shape[-1]
        # the cotangent, samples innermost (what the tree kernel's backward copies fastest),
        # and the scratch: pooled, since fresh memory of this size costs page faults
        (gx,) = reusable("normalise.grad", [(k1, 4, 4, bf)], x, slots=GRAD_SLOTS)
        gx[:, 3].zero_()  # the bottom rows of g~ do not enter h
        if gh is None:
            gx[:, :3].zero_()
        else:
            gb, d, dr, dp = reusable(
                "normalise.scratch",
                [(k1, 3, 4, bf), (k1, 3, 3, bf), (k1, 3, 3, bf), (k1, 3, bf)],
                x,
            )
            # every operand samples-innermost and contiguous: broadcast ops over strided
            # operands (a cotangent in the (K+1, *B, 3, 4) layout) run several times slower
            gb.copy_(_batch_last(gh, 1))
            gr, gt = gb[:, :, :3], gb[:, :, 3]
            a, r, p = x[:, :3, :3], x[0, :3, :3], x[0, :3, 3]
            # D = Gr - gt p^T
            torch.addcmul(gr, gt[:, :, None], p[None, None], value=-1.0, out=d)
            da = gx[:, :3, :3]
            # dL/dA[m, i, l] = sum_k D[m, i, k] R[k, l]
            torch.mul(d[:, :, 0, None], r[None, None, 0], out=da)
            da.addcmul_(d[:, :, 1, None], r[None, None, 1])
            da.addcmul_(d[:, :, 2, None], r[None, None, 2])
            gx[:, :3, 3].copy_(gt)
            m = _batch_last(h34, 1)[:, :, :3]  # M_m, as the forward wrote it
            # dL/dR[k, l] = sum_(m, i) D[m, i, k] A[m, i, l];  dL/dp = -sum_(m, i) M[m, i, :] gt
            # (summed over i by broadcast multiply-adds, then over m: no batched tiny GEMMs)
            torch.mul(d[:, 0, :, None], a[:, 0, None], out=dr)
            torch.mul(m[:, 0], gt[:, 0, None], out=dp)
            for i in (1, 2):
                dr.addcmul_(d[:, i, :, None], a[:, i, None])
                dp.addcmul_(m[:, i], gt[:, i, None])
            gx[0, :3, :3] += dr.sum(0)
            gx[0, :3, 3] -= dp.sum(0)
        if gpose is not None:
            gx[0] += _batch_last(gpose, 0)
        # a new tensor on the pooled memory (autograd keeps it rather than cloning it)
        return gx.detach().movedim(-1, 1).reshape((k1,) + batch + (4, 4))
