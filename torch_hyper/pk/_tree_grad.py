"""Hand-derived reverse mode of the frame-tree kernel (:mod:`torch_hyper.pk._tree`), planned.

:class:`_BackPlan` is the adjoint of one chunk of :class:`~torch_hyper.pk._tree_plan._Plan`, in
the same style: buffers and a fixed list of ``out=``/in-place ops built once, replayed per chunk.
It reads the forward plan's buffers (``_Plan.saved``) after the forward ran on the same chunk,
so nothing is kept between forward and backward but the joint coefficients: the backward reruns
the forward on each chunk (a forward of one chunk of few lanes is still in the buffers and is
reused), and memory stays that of one chunk at any batch size. It walks the tree the other way,
level by level from the leaves, with the adjoint of every step:

* outputs ``P_f = T_a rel_f``, ``G_f = H_a P_f`` (eq. (39)): ``gT_a += gP rel^T``,
  ``gH_a += gG P^T``, ``gP += H_r^T gG``;
* eq. (48) on the tree, ``H_i = H_p + A_i + sum H_p^a A_i^c``: ``gH_p += gH_i``,
  ``gA_i += gH_i``, ``gH_p,r^a += gH_i^m (A^c)^T``, ``gA^c += H_p,r^a^T gH_i^m``;
* ``A = s J + d J^2``, ``J = [w^ | v]``, ``J^2 = [w w^T - I | w x v]``, ``v = c x w``
  (eq. (50)), ``[w | c] = T_p [u, p; 0, 1]``;
* the sin / 1 - cos series of ``dq`` (reverse order of the recurrence of eq. (31));
* poses ``T_i = T_p x_i``: ``gx_i = R_p^T gT_i``, ``gT_p += gT_i x_i^T``; ``x_i(q0)``.

Checked against autograd through the out-of-place twin ``TreeKernel.run`` and against central
differences (tests/test_pk_tree.py).
"""

from __future__ import annotations

from typing import Any, cast

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

from ._tree_pool import chunking, fuse, output_blocks

__all__ = ["TreeFunction"]


class _BackPlan:
    """Buffers and op list of the adjoint of one forward chunk (see the module docstring).

    Args:
        kern: the :class:`~torch_hyper.pk._tree.TreeKernel`.
        plan: the forward :class:`~torch_hyper.pk._tree_plan._Plan` whose buffers are read;
            its own output buffer ``plan.own`` must exist.

    Attributes:
        gout: (K+1, F, 3, 4, b) gradient of the frames' top rows (filled by the caller).
        gq: (K+1, n, b) gradient of the joint coefficients (after :meth:`run`).
    """

    def __init__(self, kern: Any, plan: Any) -> None:
        dt, dev = kern.dtype, kern.device
        K, b, nm = plan.order, plan.b, kern.nm
        ops: list[tuple[object, tuple[object, ...], dict[str, object]]] = []
        self.ops = ops

        def op(f: object, *args: object, **kw: object) -> None:
            ops.append((f, args, kw))

        def buf(*shape: int) -> Tensor:
            return torch.zeros(shape, dtype=dt, device=dev)

        nfr = plan.rel.shape[0]
        self.gout = buf(K + 1, nfr, 3, 4, b)
        self.gq = buf(K + 1, kern.n_joints, b)
        if nm == 0:
            return  # no moving joint: the gradient is zero
        sv = plan.saved
        qm, x, tp_all = sv["qm"], sv["x"], sv["tp"]
        pose = plan.own_top[0]
        identity_joints = bool(torch.equal(kern.joint_of.cpu(), torch.arange(kern.n_joints)))
        gqm = self.gq if identity_joints else buf(K + 1, nm, b)
        revm = kern.rev.to(dt)
        prism = 1.0 - revm
        gt = buf(nm + 1, 3, 4, b)
        op(Tensor.zero_, gt)
        gh = None
        if K:
            h = sv["h"]
            gh = buf(K, nm + 1, 3, 4, b)
            op(Tensor.zero_, gh)
        widest_run = max(f1 - f0 for f0, f1, _ in plan.runs)
        gp_tot = buf(widest_run, 3, 4, b)
        # 1. outputs: few lanes, all frames at once, gathered and scattered by anchor (fewest
        # ops); many lanes, run by run (consecutive anchors: distinct slots, views, no scatter)
        gather_out = b < _WIDE and len(plan.runs) > 1
        if gather_out:
            self._gathered_outputs(op, kern, plan, gt, gh, buf)
        # runs in pieces of a few frames: each piece's operands stay in cache across its ops
        pieces = [
            (g0, min(g0 + _PIECE, f1), s0 + g0 - f0)
            for f0, f1, s0 in plan.runs
            for g0 in range(f0, f1, _PIECE)
        ]
        for f0, f1, s0 in [] if gather_out else pieces:
            if s0 == 0:
                continue  # a constant frame
            n = f1 - f0
            gp = self.gout[0, f0:f1]
            if K:
                gg, hf, pf = self.gout[1:, f0:f1], h[:, s0 : s0 + n], pose[f0:f1]
                # gP + sum_j H_j,r^T gG_j, accumulated (one fused call, no temporary)
                tot = gp_tot[:n]
                op(Tensor.copy_, tot, gp)
                for k in range(K):
                    for r in range(3):
                        op(Tensor.addcmul_, tot, hf[k, :, r, :3, None, :], gg[k, :, r, None])
                gp = tot
                # gH_a += gG P^T (P's bottom row [0 0 0 1])
                ghf = gh[:, s0 : s0 + n]  # type: ignore[index]
                for j in range(4):
                    op(
                        Tensor.addcmul_,
                        ghf[:, :, :, :3],
                        gg[:, :, :, j, None, :],
                        pf[None, :, None, :, j, :],
                    )
                op(Tensor.add_, ghf[:, :, :, 3], gg[:, :, :, 3])
            dt_a = gt[s0 : s0 + n]
            if plan.rel_eye[f0]:
                op(Tensor.add_, dt_a, gp)
            else:
                rel = plan.rel[f0:f1]  # (n, 3, 4, 1)
                for j in range(4):
                    op(Tensor.addcmul_, dt_a[:, :, :3], gp[:, :, j, None, :], rel[:, None, :, j, :])
                op(Tensor.add_, dt_a[:, :, 3], gp[:, :, 3])
        levels = list(reversed(kern.levels))
        widest = max(j - i for i, j, _ in kern.levels)
        gathered = any(not isinstance(sel, slice) for _, _, sel in kern.levels)
        if K:
            a, s, d = sv["a"], sv["s"], sv["d"]
            jm, j2, w, cp, v = sv["jm"], sv["j2"], sv["w"], sv["c"], sv["v"]
            gh = cast(Tensor, gh)
            ga = buf(K, nm, 3, 4, b)
            hpb = buf(K, widest, 3, 4, b) if gathered else None
            ghb = buf(K, widest, 3, 4, b) if gathered else None
            # 2. eq. (48) backwards, level by level from the leaves
            for i, j, sel in levels:
                n = j - i
                ghi, al, gal = gh[:, i + 1 : j + 1], a[:, i:j], ga[:, i:j]
                if i == 0:  # the first level's parent is the root, H = 0: H_i = A_i
                    op(Tensor.copy_, gal, ghi)
                    continue
                if isinstance(sel, slice):
                    hp, ghp = h[:, sel], gh[:, sel]
                    op(Tensor.add_, ghp, ghi)
                else:
                    hp, ghp = cast(Tensor, hpb)[:, :n], cast(Tensor, ghb)[:, :n]
                    op(torch.index_select, h, 1, sel, out=hp)
                    op(Tensor.copy_, ghp, ghi)
                op(Tensor.copy_, gal, ghi)
                for lag in range(K - 1):  # gH_p^p,r += gH^(p+1+lag) (A^lag)^T
                    m = K - 1 - lag
                    for k in range(4):
                        op(
                            Tensor.addcmul_,
                            ghp[:m, :, :, :3],
                            ghi[lag + 1 :, :, :, k, None, :],
                            al[lag, :, None, :, k, :],
                        )
                for p in range(K - 1):  # gA^lag += H_p^p,r^T gH^(p+1+lag)
                    for r in range(3):
                        op(
                            Tensor.addcmul_,
                            gal[: K - 1 - p],
                            hp[p, :, r, :3, None, :],
                            ghi[p + 1 :, :, r, None, :, :],
                        )
                if not isinstance(sel, slice):
                    op(Tensor.index_add_, gh, 1, sel, ghp)
            # 3. A = s J + d J^2
            tmp_a = buf(K, nm, 3, 4, b)
            gs, gd = buf(K, nm, b), buf(K, nm, b)
            gjj = buf(nm, 3, 8, b)  # [gJ | gJ^2]
            _contract(op, gs, ga, jm, tmp_a, b)
            op(torch.mul, ga[0], s[0, :, None, None, :], out=gjj[:, :, :4])
            for m in range(1, K):
                op(Tensor.addcmul_, gjj[:, :, :4], ga[m], s[m, :, None, None, :])
            if K > 1:
                _contract(op, gd, ga, j2, tmp_a, b)
                op(torch.mul, ga[1], d[1, :, None, None, :], out=gjj[:, :, 4:])
                for m in range(2, K):
                    op(Tensor.addcmul_, gjj[:, :, 4:], ga[m], d[m, :, None, None, :])
            # 4. J, J^2 from w, v; v = c x w; [w | c] from the parent pose
            gw, gc = buf(nm, 3, b), buf(nm, 3, b)
            gj, gv = gjj[:, :, :4], gjj[:, :, 3]
            for e, (r0, c0, r1, c1) in enumerate(((2, 1, 1, 2), (0, 2, 2, 0), (1, 0, 0, 1))):
                op(torch.sub, gj[:, r0, c0], gj[:, r1, c1], out=gw[:, e])
            if K > 1:
                g2, gz = gjj[:, :, 4:7], gjj[:, :, 7]
                sym = buf(nm, 3, 3, b)
                op(torch.add, g2, g2.transpose(1, 2), out=sym)
                for k in range(3):
                    op(Tensor.addcmul_, gw, sym[:, :, k], w[:, k, None, :])
                _cross_acc(op, gw, v, gz)
                _cross_acc(op, gv, gz, w)
            _cross_acc(op, gc, w, gv, zero=True)
            _cross_acc(op, gw, gv, cp)
            if not kern.all_rev:  # prismatic screw (0, w): the raw direction went into v
                op(Tensor.mul_, gw, revm[:, None, None])
                op(Tensor.addcmul_, gw, gv, prism[:, None, None])
                op(Tensor.mul_, gc, revm[:, None, None])
            vec = kern.vec
            gtp = buf(nm, 3, 4, b)
            op(torch.mul, gw[:, :, None, :], vec[:, None, :, 0, None], out=gtp)
            op(Tensor.addcmul_, gtp, gc[:, :, None, :], vec[:, None, :, 1, None])
            slots: list[int] = []
            for _, _, sel in kern.levels:
                slots += (
                    list(range(sel.start, sel.stop)) if isinstance(sel, slice) else sel.tolist()
                )
            if slots == list(range(nm)):
                op(Tensor.add_, gt[:nm], gtp)
            else:
                idx = torch.tensor(slots, dtype=torch.long, device=dev)
                op(Tensor.index_add_, gt, 0, idx, gtp)
            # 5. the series of sin(dq), 1 - cos(dq) backwards (the plan's recurrence, _tree_plan)
            xq, gx = qm[1:], gqm[1:]
            gs0 = buf(K, nm, b) if not kern.all_rev else None
            if gs0 is not None:
                op(Tensor.copy_, gs0, gs)
            op(Tensor.zero_, gx)
            for m in range(K, 0, -1):
                if m >= 2:
                    gdm = gd[m - 1]
                    for i in range(1, m):
                        op(Tensor.addcmul_, gx[i - 1], s[m - i - 1], gdm, value=i / m)
                        op(Tensor.addcmul_, gs[m - i - 1], xq[i - 1], gdm, value=i / m)
                gsm = gs[m - 1]
                op(Tensor.add_, gx[m - 1], gsm)
                for i in range(1, m - 1):
                    op(Tensor.addcmul_, gx[i - 1], d[m - i - 1], gsm, value=-i / m)
                    op(Tensor.addcmul_, gd[m - i - 1], xq[i - 1], gsm, value=-i / m)
            if gs0 is not None:
                op(Tensor.mul_, gx, revm[:, None])
                op(Tensor.addcmul_, gx, gs0, prism[:, None])
        # 6. poses backwards, T_i = T_p x_i
        gloc = buf(nm, 3, 4, b)
        gtb = buf(widest, 3, 4, b) if gathered else None
        for i, j, sel in levels:
            n = j - i
            gti, tpl, xl, gl = gt[i + 1 : j + 1], tp_all[i:j], x[i:j], gloc[i:j]
            op(torch.mul, tpl[:, 0, :3, None, :], gti[:, 0, None, :, :], out=gl)
            for r in (1, 2):
                op(Tensor.addcmul_, gl, tpl[:, r, :3, None, :], gti[:, r, None, :, :])
            if isinstance(sel, slice):
                dst = gt[sel]
                for k in range(4):
                    op(Tensor.addcmul_, dst[:, :, :3], gti[:, :, k, None, :], xl[:, None, :, k, :])
            else:
                dst = cast(Tensor, gtb)[:n]
                op(torch.mul, gti[:, :, 0, None, :], xl[:, None, :, 0, :], out=dst[:, :, :3])
                for k in (1, 2, 3):
                    op(Tensor.addcmul_, dst[:, :, :3], gti[:, :, k, None, :], xl[:, None, :, k, :])
                op(Tensor.zero_, dst[:, :, 3])
            op(Tensor.add_, dst[:, :, 3], gti[:, :, 3])
            if not isinstance(sel, slice):
                op(Tensor.index_add_, gt, 0, sel, dst)
        # x(q0) = C + sin q0 X1 + (1 - cos q0) X2 + q0 X3: dx/dq0 = cos X1 + sin X2 + X3
        q0, gq0 = qm[0], gqm[0]
        dx = buf(nm, 3, 4, b)
        if kern.any_rev:
            sc = buf(2, nm, b)
            op(torch.cos, q0, out=sc[0])
            op(torch.sin, q0, out=sc[1])
            op(torch.mul, kern.x1[..., None], sc[0, :, None, None, :], out=dx)
            op(Tensor.addcmul_, dx, kern.x2[..., None], sc[1, :, None, None, :])
            if not kern.all_rev:
                op(Tensor.add_, dx, kern.x3[..., None])
        else:
            op(Tensor.copy_, dx, kern.x3[..., None])
        op(Tensor.mul_, dx, gloc)
        op(torch.sum, dx, (1, 2), out=gq0)
        if not identity_joints:
            op(Tensor.zero_, self.gq)
            op(Tensor.index_add_, self.gq, 1, kern.joint_of, gqm)
        self.ops = fuse(ops)

    def _gathered_outputs(
        self, op: Any, kern: Any, plan: Any, gt: Tensor, gh: Tensor | None, buf: Any
    ) -> None:
        """Record step 1 for all frames at once (constant frames scatter into the unused
        slot 0: their h is zero)."""
        K, b = plan.order, plan.b
        nfr = plan.rel.shape[0]
        idx = torch.tensor(plan.anchors, dtype=torch.long, device=gt.device)
        pose, gp = plan.own_top[0], self.gout[0]
        tot = buf(nfr, 3, 4, b)
        if K:
            gh = cast(Tensor, gh)
            gg = self.gout[1:]
            hf, tm = buf(K, nfr, 3, 4, b), buf(K, nfr, 3, 4, b)
            op(torch.index_select, plan.h, 1, idx, out=hf)
            op(Tensor.copy_, tot, gp)
            for k in range(K):
                for r in range(3):
                    op(Tensor.addcmul_, tot, hf[k, :, r, :3, None, :], gg[k, :, r, None])
            rot = tm[:, :, :, :3]
            op(torch.mul, gg[:, :, :, 0, None, :], pose[None, :, None, :, 0, :], out=rot)
            for j in (1, 2, 3):
                op(Tensor.addcmul_, rot, gg[:, :, :, j, None, :], pose[None, :, None, :, j, :])
            op(Tensor.copy_, tm[:, :, :, 3], gg[:, :, :, 3])
            op(Tensor.index_add_, gh, 1, idx, tm)
        else:
            op(Tensor.copy_, tot, gp)
        rel = plan.rel  # (F, 3, 4, 1), identity where the frame is its anchor
        gtf = buf(nfr, 3, 4, b)
        op(torch.mul, tot[:, :, 0, None, :], rel[:, None, :, 0, :], out=gtf[:, :, :3])
        for j in (1, 2, 3):
            op(Tensor.addcmul_, gtf[:, :, :3], tot[:, :, j, None, :], rel[:, None, :, j, :])
        op(Tensor.copy_, gtf[:, :, 3], tot[:, :, 3])
        op(Tensor.index_add_, gt, 0, idx, gtf)

    def run(self) -> None:
        """``gq`` from ``gout`` and the forward plan's buffers (same chunk)."""
        for f, args, kw in self.ops:
            f(*args, **kw)  # type: ignore[operator]


def _contract(op: Any, out: Tensor, g: Tensor, m: Tensor, tmp: Tensor, b: int) -> None:
    """Record ``out[k] = sum_(r, c) g[k, :, r, c] m[:, r, c]`` for (K, n, 3, 4, b) ``g``.

    Few lanes: one product and one sum (fewest ops); many: twelve multiply-adds straight into
    the small ``out``, without the (K, n, 3, 4, b) temporary that would leave the cache.
    """
    if b < _WIDE:
        op(torch.mul, g, m[None], out=tmp)
        op(torch.sum, tmp, (2, 3), out=out)
        return
    op(torch.mul, g[:, :, 0, 0], m[None, :, 0, 0], out=out)
    for r in range(3):
        for c in range(4):
            if r or c:
                op(Tensor.addcmul_, out, g[:, :, r, c], m[None, :, r, c])


#: lanes from which :func:`_contract` avoids temporaries (and the outputs go run by run)
_WIDE = 64
#: frames per piece of a run in the outputs' adjoint
_PIECE = 4


def _cross_acc(op: Any, out: Tensor, a: Tensor, b: Tensor, zero: bool = False) -> None:
    """Record ``out += a x b`` (``out = a x b`` if ``zero``) over axis 1 of (n, 3, b) tensors."""
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        if zero:
            op(torch.mul, a[:, j], b[:, k], out=out[:, i])
        else:
            op(Tensor.addcmul_, out[:, i], a[:, j], b[:, k])
        op(Tensor.addcmul_, out[:, i], a[:, k], b[:, j], value=-1.0)


class TreeFunction(torch.autograd.Function):
    """The tree kernel with its hand-derived, planned backward.

    ``qc`` (K+1, B, n) -> one tensor (K+1, B, 4, 4) per frame (views of batch-last blocks, as
    the no-grad route returns). The forward runs the preallocated plan chunk by chunk and keeps
    only ``qc``; the backward reruns the forward in its own, smaller chunks (except the last
    one when the chunks agree and it is still in the plan's buffers: the forward of few lanes runs
    the backward's own plan; wide ones run the forward-only level plan) and replays
    :class:`_BackPlan` on each. Per-frame outputs (not views of one stacked result) keep
    autograd from zero-filling the whole result once per frame.
    """

    @staticmethod
    def forward(ctx: Any, qc: Tensor, kern: Any, frames: tuple[int, ...]) -> tuple[Tensor, ...]:  # type: ignore[override]
        order, batch = qc.shape[0] - 1, qc.shape[1]
        # forward chunks of the forward's size; the backward takes its own (smaller) ones
        step, lanes = chunking(batch, kern.lanes(order, len(frames)))
        blocks = output_blocks(kern, [(order + 1, 4, 4, lanes)] * len(frames), qc)
        qb = qc.detach().permute(0, 2, 1)
        plan = kern.plan(order, step, frames, keep=False)
        b0 = 0
        for b0 in range(0, batch, step):
            r = min(step, batch - b0)
            plan.q[:, :, :r].copy_(qb[:, :, b0 : b0 + r])
            plan.run(per_frame=[blk[..., b0 : b0 + step] for blk in blocks])
        ctx.save_for_backward(qc)
        ctx.set_materialize_grads(False)
        ctx.kern, ctx.frames, ctx.step = kern, frames, step
        ctx.plan, ctx.stamp, ctx.last = plan, plan.stamp, b0
        return tuple(blk[..., :batch].permute(0, 3, 1, 2) for blk in blocks)

    @staticmethod
    @once_differentiable
    def backward(ctx: Any, *grads: Tensor | None) -> tuple[Tensor | None, None, None]:  # type: ignore[override]
        (qc,) = ctx.saved_tensors
        k1, batch, n = qc.shape
        if all(gr is None for gr in grads):
            return None, None, None
        step = chunking(batch, ctx.kern.lanes(k1 - 1, len(ctx.frames), backward=True))[0]
        plan = ctx.kern.plan(k1 - 1, step, ctx.frames)  # this thread's plan
        back = plan.back_plan()
        gout = back.gout
        for f, gr in enumerate(grads):
            if gr is None:
                gout[:, f].zero_()
        qb = qc.detach().permute(0, 2, 1)
        g = qc.new_empty((k1, n, batch))
        for b0 in reversed(range(0, batch, step)):
            r = min(step, batch - b0)
            if not (plan is ctx.plan and plan.stamp == ctx.stamp and b0 == ctx.last):
                plan.q[:, :, :r].copy_(qb[:, :, b0 : b0 + r])
                plan.run_poses()
            if r == batch and len(grads) > 1 and all(gr is not None for gr in grads):
                # one chunk, every frame: one stacked copy instead of one copy per frame
                top = torch.stack([cast(Tensor, gr)[:, :, :3] for gr in grads], 1)
                gout[..., :r].copy_(top.permute(0, 1, 3, 4, 2))
            else:
                for f, gr in enumerate(grads):
                    if gr is not None:
                        gout[:, f, :, :, :r].copy_(gr[:, b0 : b0 + r, :3, :].permute(0, 2, 3, 1))
            back.run()
            g[..., b0 : b0 + r].copy_(back.gq[..., :r])
        ctx.plan = None
        return g.permute(0, 2, 1), None, None
