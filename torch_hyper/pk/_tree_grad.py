"""Hand-derived reverse mode of the frame-tree kernel (:mod:`torch_hyper.pk._tree`).

The forward pass (``TreeKernel.run`` with ``saved=``) keeps its intermediates; the backward
walks the tree the other way, level by level from the leaves, with the adjoint of every step:

* outputs ``P_f = T_a rel_f``, ``G_f = H_a P_f`` (eq. (39)): ``gT_a += gP rel^T``,
  ``gH_a += gG P^T``, ``gP += H_r^T gG``;
* eq. (48) on the tree, ``H_i = H_p + A_i + sum H_p^a A_i^c``: ``gH_p += gH_i``,
  ``gA_i += gH_i``, ``gH_p,r^a += gH_i^m (A^c)^T``, ``gA^c += H_p,r^a^T gH_i^m``;
* ``A = s J + d J^2``, ``J = [w^ | v]``, ``J^2 = [w w^T - I | w x v]``, ``v = c x w``
  (eq. (50)), ``[w | c] = T_p [u, p; 0, 1]``;
* the sin / 1 - cos series of ``dq`` (reverse order of the recurrence of eq. (31));
* poses ``T_i = T_p x_i``: ``gx_i = R_p^T gT_i``, ``gT_p += gT_i x_i^T``; ``x_i(q0)``.

All in plain batch-last tensors, one op per level and step, as the forward. Checked against
autograd through the out-of-place twin and against central differences (tests/test_pk_tree.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

__all__ = ["TreeFunction"]


# Products of 3x3 / 3x4 blocks as a few broadcast multiply-adds over the batch-last samples
# (no (3, 3, 4, b) temporaries: they would not stay in cache).


def _rt_mul(r: Tensor, g: Tensor) -> Tensor:
    """``R^T g`` for (..., 3, 4|3, b) ``r`` (its 3x3 part) and (..., 3, C, b) ``g``."""
    out = r[..., 0, :3, None, :] * g[..., 0, None, :, :]
    out.addcmul_(r[..., 1, :3, None, :], g[..., 1, None, :, :])
    return out.addcmul_(r[..., 2, :3, None, :], g[..., 2, None, :, :])


def _mul_t(g: Tensor, x: Tensor) -> Tensor:
    """``g X^T`` with ``X`` the 4x4 of top rows ``x``: the adjoint of ``T -> T X`` in ``T``."""
    shape = torch.broadcast_shapes(g.shape, x.shape)
    out = g.new_empty(shape)
    rot = out[..., :3, :]
    torch.mul(g[..., :, 0, None, :], x[..., None, :, 0, :], out=rot)
    for j in (1, 2, 3):
        rot.addcmul_(g[..., :, j, None, :], x[..., None, :, j, :])
    out[..., 3, :] = g[..., :, 3, :]
    return out


def _grad_hr(gy: Tensor, a: Tensor) -> Tensor:
    """``gY A^T`` (3x4 @ 4x3): the adjoint of ``Y = H_r A`` in the 3x3 block ``H_r``."""
    out = gy[..., :, 0, None, :] * a[..., None, :, 0, :]
    for c in (1, 2, 3):
        out.addcmul_(gy[..., :, c, None, :], a[..., None, :, c, :])
    return out


def _cross(a: Tensor, b: Tensor) -> Tensor:
    return torch.linalg.cross(a, b, dim=1)


def tree_backward(kern: Any, frames: Sequence[int], sv: dict, gtop: Tensor) -> Tensor:
    """Gradient of the joint coefficients from the gradient of the frames' top rows.

    Args:
        kern: the :class:`~torch_hyper.pk._tree.TreeKernel`.
        frames: the frames of the forward call.
        sv: the forward's saved intermediates.
        gtop: (K+1, F, 3, 4, b) gradient of the output.

    Returns:
        (K+1, n, b) gradient of the joint coefficients.
    """
    order = gtop.shape[0] - 1
    b = gtop.shape[-1]
    nm = kern.nm
    dev, dt = gtop.device, gtop.dtype
    out = gtop.new_zeros((order + 1, kern.n_joints, b))
    if nm == 0:
        return out
    anchors = torch.tensor([kern.frame_anchor_slot[f] for f in frames], device=dev)
    rel = kern.frame_rel[list(frames)][..., None]
    g_t = gtop.new_zeros((nm + 1, 3, 4, b))
    g_p = gtop[0]
    if order > 0:
        h = sv["h"]
        g_g = gtop[1:]
        g_p = g_p + _rt_mul(h[:, anchors], g_g).sum(0)
        g_h = gtop.new_zeros((order, nm + 1, 3, 4, b))
        g_h.index_add_(1, anchors, _mul_t(g_g, sv["pose"][None]))
    g_t.index_add_(0, anchors, _mul_t(g_p, rel))
    parents = [torch.tensor(ps, device=dev) for ps in kern.level_parents]
    qm = sv["qm"]
    g_dq = None
    if order > 0:
        a = sv["a"]
        g_a = torch.zeros_like(a)
        pairs = [(m, p, m - p - 1) for m in range(order) for p in range(m)]
        pm, pp, pc = (
            torch.tensor(v, dtype=torch.long, device=dev) for v in zip(*pairs or [(0, 0, 0)])
        )
        for (i, j, _), ps in zip(reversed(kern.levels), reversed(parents)):
            g_hi = g_h[:, i + 1 : j + 1]
            g_a[:, i:j] += g_hi
            hp = h[:, ps]
            g_hp = g_hi.clone()
            if pairs:  # the products H_(p+1) A_(m-p), all pairs at once
                al = a[:, i:j]
                gy = g_hi[pm]
                g_hp[:, :, :, :3].index_add_(0, pp, _grad_hr(gy, al[pc]))
                g_a[:, i:j].index_add_(0, pc, _rt_mul(hp[pp], gy))
            g_h.index_add_(1, ps, g_hp)
        jm, j2, s, d = sv["jm"], sv["j2"], sv["s"], sv["d"]
        g_s = (g_a * jm[None]).sum((2, 3))
        g_j = (g_a * s[:, :, None, None, :]).sum(0)
        w, v, c = sv["w"], sv["v"], sv["c"]
        gm = g_j[:, :, :3]
        g_w = torch.stack(
            [gm[:, 2, 1] - gm[:, 1, 2], gm[:, 0, 2] - gm[:, 2, 0], gm[:, 1, 0] - gm[:, 0, 1]], 1
        )
        g_v = g_j[:, :, 3]
        if j2 is not None:
            g_d = (g_a * j2[None]).sum((2, 3))
            g_j2 = (g_a * d[:, :, None, None, :]).sum(0)
            g2, gz = g_j2[:, :, :3], g_j2[:, :, 3]
            g_w = g_w + ((g2 + g2.transpose(1, 2)) * w[:, None, :, :]).sum(2)
            g_w = g_w + _cross(v, gz)
            g_v = g_v + _cross(gz, w)
        else:
            g_d = torch.zeros_like(g_s)
        g_c = _cross(w, g_v)
        g_wr = g_w + _cross(g_v, c)
        if not kern.all_rev:
            rev = kern.rev[:, None, None]
            g_wr = torch.where(rev, g_wr, g_v)
            g_c = torch.where(rev, g_c, 0.0)
        vec = kern.vec
        g_tp = g_wr[:, :, None, :] * vec[:, None, :, 0, None]
        g_tp = g_tp + g_c[:, :, None, :] * vec[:, None, :, 1, None]
        g_t.index_add_(0, torch.cat(parents), g_tp)
        # the series of sin(dq), 1 - cos(dq) backwards (see _tree._sin_1mcos)
        x = qm[1:]
        g_x = torch.zeros_like(x)
        g_s2, g_d2 = g_s.clone(), g_d.clone()
        for m in range(order, 0, -1):
            if m >= 2:
                gdm = g_d2[m - 1]
                for i in range(1, m):
                    g_x[i - 1] += (i / m) * s[m - i - 1] * gdm
                    g_s2[m - i - 1] += (i / m) * x[i - 1] * gdm
            gsm = g_s2[m - 1]
            g_x[m - 1] += gsm
            for i in range(1, m - 1):
                g_x[i - 1] -= (i / m) * d[m - i - 1] * gsm
                g_d2[m - i - 1] -= (i / m) * x[i - 1] * gsm
        if not kern.all_rev:
            g_x = torch.where(kern.rev[None, :, None], g_x, g_s)
        g_dq = g_x
    # poses backwards: T_i = T_p x_i
    xs, tp = sv["x"], sv["tp"]
    g_loc = torch.zeros_like(xs)
    for (i, j, _), ps in zip(reversed(kern.levels), reversed(parents)):
        g_ti = g_t[i + 1 : j + 1]
        g_loc[i:j] = _rt_mul(tp[i:j], g_ti)
        g_t.index_add_(0, ps, _mul_t(g_ti, xs[i:j]))
    q0 = qm[0]
    g_q0 = torch.zeros_like(q0)
    if kern.any_rev:
        g_q0 = g_q0 + (g_loc * kern.x1[..., None]).sum((1, 2)) * torch.cos(q0)
        g_q0 = g_q0 + (g_loc * kern.x2[..., None]).sum((1, 2)) * torch.sin(q0)
    if not kern.all_rev:
        g_q0 = g_q0 + (g_loc * kern.x3[..., None]).sum((1, 2))
    g_qm = g_q0[None] if g_dq is None else torch.cat([g_q0[None], g_dq], 0)
    del dt
    return out.index_add_(1, kern.joint_of, g_qm)


class TreeFunction(torch.autograd.Function):
    """The tree kernel with its hand-derived backward.

    ``qc`` (K+1, B, n) -> one tensor (K+1, B, 4, 4) per frame (views of batch-last blocks, as
    the no-grad route returns). The forward runs the preallocated plan chunk by chunk and keeps
    a copy of each chunk's intermediates; the backward runs :func:`tree_backward` per chunk.
    Per-frame outputs (not views of one stacked result) keep autograd from zero-filling the
    whole result once per frame.
    """

    @staticmethod
    def forward(ctx: Any, qc: Tensor, kern: Any, frames: tuple[int, ...]) -> tuple[Tensor, ...]:  # type: ignore[override]
        from ._tree import chunking

        order, batch = qc.shape[0] - 1, qc.shape[1]
        step, lanes = chunking(batch)
        blocks = [qc.new_empty((order + 1, 4, 4, lanes)) for _ in frames]
        for blk in blocks:
            blk[:, 3].zero_()
            blk[0, 3, 3] = 1.0
        chunks = []
        qb = qc.detach().permute(0, 2, 1)
        plan = kern.plan(order, step, frames)
        for b0 in range(0, batch, step):
            r = min(step, batch - b0)
            plan.q[:, :, :r].copy_(qb[:, :, b0 : b0 + r])
            plan.run(None)
            own = cast(Tensor, plan.own)
            for f, blk in enumerate(blocks):
                blk[:, :3, :, b0 : b0 + step].copy_(own[:, f])
            sv = {k: v[..., :r].clone() for k, v in plan.saved.items()}
            sv["pose"] = own[0, ..., :r].clone()
            chunks.append((b0, r, sv))
        ctx.kern, ctx.frames, ctx.chunks = kern, frames, chunks
        ctx.shape = qc.shape
        return tuple(blk[..., :batch].permute(0, 3, 1, 2) for blk in blocks)

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, *grads: Tensor | None) -> tuple[Tensor, None, None]:  # type: ignore[override]
        order, batch, n = ctx.shape
        ref = next(gr for gr in grads if gr is not None)
        gtop = ref.new_zeros((order, len(ctx.frames), 3, 4, batch))
        for f, gr in enumerate(grads):
            if gr is not None:
                gtop[:, f] = gr[:, :, :3, :].permute(0, 2, 3, 1)
        g = ref.new_empty((order, n, batch))
        for b0, r, sv in ctx.chunks:
            g[..., b0 : b0 + r] = tree_backward(ctx.kern, ctx.frames, sv, gtop[..., b0 : b0 + r])
        ctx.chunks = None
        return g.permute(0, 2, 1), None, None
