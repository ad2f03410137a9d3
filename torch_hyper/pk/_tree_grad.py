"""Hand-derived reverse mode of the frame-tree kernel (:mod:`torch_hyper.pk._tree`), planned.

The adjoint has no reverse sweep of the forward's products. Every frame's output is a full hyper
pose ``T_f(e) = H_a(e) P_f`` (``H_a`` the product of eq. (48) at the frame's anchor, ``P_f``
its plain pose; eq. (39)), and joint i enters every frame below it through its own factor, so
(everything commutes in the ring of truncated series; ``d/dq exp(S q) = S exp(S q)``)

    dT_f / dq_(i,c) = Sh_i(e) T_f(e) e^c,        Sh_i = Ad_(H_p(i)(e)) J_i,

with ``J_i = (w_i, v_i)`` the plain current screw (eq. (50)) and ``H_p(i)`` the product at the
joint's parent slot: the joint's *hyper screw*, shared by all frames below it. With the
cotangents ``G^f_m`` (m = 0..K, top 3x4 rows) the gradient is a pairing of series,

    dL/dq_(i,c) = sum_(a=0..K-c) <W_(i,a+c), Sh_(i,a)>,

where ``W_i`` sums over the frames below joint i the wrench series of
``R^f_l = sum_(m>=l) G^f_m T^f_(m-l)^T``: ``tau = (R21 - R12, R02 - R20, R10 - R01)``,
``f = R[:, 3]`` (so that ``<R, [w^ | v]> = tau.w + f.v``). Since ``T^f = H_a P_f``,
``R^f_l = sum_m Gt^f_m H_a,(m-l)^T`` with ``Gt^f = G^f P_f^T``: the frames' ``Gt`` are summed
per anchor slot first, the series product with ``H`` is taken once per slot, and the wrenches
are summed over subtrees (reverse, level by level). Per chunk the backward therefore needs the
plain poses of the frames, the products ``H`` of every slot and the plain screws, which it gets
by rerunning the forward's poses, screws and products on the chunk (no sin / 1 - cos series
adjoint, no factor adjoint). :class:`_BackPlan` is that adjoint in the buffer style of
:class:`~torch_hyper.pk._tree_plan._Plan`: buffers and a fixed op list built once, replayed per
chunk, so memory stays that of one chunk at any batch size.

Checked against autograd through the out-of-place twin ``TreeKernel.run`` and against central
differences (tests/test_pk_tree.py, tests/test_pk_tree_grad.py).
"""

from __future__ import annotations

from typing import Any, cast

import torch
from torch import Tensor

from .._origin import origin_mark
from .._reuse import reusable
from ._tree_pool import chunking, forward_plan, fuse, output_blocks
from ._tree_wrench import output_adjoint, outputs_suffice, subtree_sums

__all__ = ["TreeFunction"]


class _BackPlan:
    """Buffers and op list of the adjoint of one forward chunk (see the module docstring).

    Args:
        kern: the :class:`~torch_hyper.pk._tree.TreeKernel`.
        plan: the forward :class:`~torch_hyper.pk._tree_plan._Plan` (``keep=True``) whose
            buffers are read after :meth:`~torch_hyper.pk._tree_plan._Plan.run_poses` ran on
            the same chunk: frame poses ``own[0]``, products ``h`` (K, nm+1, 3, 4, b; slot 0,
            the root, zero), screws ``w``, ``v`` (nm, 3, b).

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
        identity_joints = bool(torch.equal(kern.joint_of.cpu(), torch.arange(kern.n_joints)))
        gqm = self.gq if identity_joints else buf(K + 1, nm, b)
        if K:
            h, w, v = plan.saved["h"], plan.saved["w"], plan.saved["v"]
        else:  # the order-0 plan forms no screws: form them here from the parent poses
            plan.wc, plan.jj = buf(nm, 3, 2, b), buf(nm, 3, 8, b)
            plan._screws(op, 0, nm)
            h, w, v = None, plan.wc[:, :, 0], plan.jj[:, :, 3]
        # 1. Gt = G P^T of every frame (P's bottom row [0 0 0 1]), summed per anchor slot
        gs = buf(K + 1, nm + 1, 3, 4, b)
        op(Tensor.zero_, gs)
        self._anchor_sums(op, plan, gs, buf)
        # 2. wrench series per slot: R_l = Gt_l + sum_(j>=1) Gt_(l+j) H_j^T (3x3 block; the
        # translation column is Gt_l's: H_j's bottom row is zero)
        wr = buf(K + 1, nm + 1, 6, b)  # [tau | f]
        rr = buf(K + 1, nm, 3, 3, b)
        op(Tensor.copy_, rr, gs[:, 1:, :, :3])
        for j in range(1, K + 1):
            for k in range(4):
                op(
                    Tensor.addcmul_,
                    rr[: K + 1 - j],
                    gs[j:, 1:, :, k, None, :],
                    cast(Tensor, h)[None, j - 1, 1:, None, :, k, :],
                )
        for e, (r0, c0, r1, c1) in enumerate(((2, 1, 1, 2), (0, 2, 2, 0), (1, 0, 0, 1))):
            op(torch.sub, rr[:, :, r0, c0], rr[:, :, r1, c1], out=wr[:, 1:, e])
        op(Tensor.copy_, wr[:, 1:, 3:], gs[:, 1:, :, 3])
        # 3. subtree sums, from the leaves (the first level's parent is the root: not needed)
        subtree_sums(op, kern, wr, buf)
        wj = wr[:, 1:]  # (K+1, nm, 6, b): the wrench below each joint
        # 4. pairing with the hyper screws; coefficient 0 of Sh_i is J_i = (w, v)
        jv = (w, v)
        for c in range(6):
            src = jv[c // 3][None, :, c % 3]
            if c == 0:
                op(torch.mul, wj[:, :, 0], src, out=gqm)
            else:
                op(Tensor.addcmul_, gqm, wj[:, :, c], src)
        if K:
            sh = self._hyper_screws(op, kern, h, w, v, buf)  # (K, nm, 6, b), coefficients 1..K
            for a in range(1, K + 1):
                for c in range(6):
                    op(Tensor.addcmul_, gqm[: K + 1 - a], wj[a:, :, c], sh[None, a - 1, :, c])
        if not identity_joints:
            op(Tensor.zero_, self.gq)
            op(Tensor.index_add_, self.gq, 1, kern.joint_of, gqm)
        self.ops = fuse(ops)

    def _anchor_sums(self, op: Any, plan: Any, gs: Tensor, buf: Any) -> None:
        """Record ``gs[:, a] += G^f P_f^T`` for every frame f of anchor slot a (a constant
        frame's anchor is slot 0, the root, which nothing reads).

        Few lanes: all frames at once, scattered by anchor (fewest ops); many lanes: run by run
        (consecutive anchors: distinct slots, views, no scatter) in pieces of a few frames.
        """
        K, b = plan.order, plan.b
        pose, gg = plan.own_top[0], self.gout
        if b < _WIDE and len(plan.runs) > 1:
            nfr = pose.shape[0]
            idx = torch.tensor(plan.anchors, dtype=torch.long, device=gs.device)
            gt = buf(K + 1, nfr, 3, 4, b)
            rot = gt[:, :, :, :3]
            op(torch.mul, gg[:, :, :, 0, None, :], pose[None, :, None, :, 0, :], out=rot)
            for k in (1, 2, 3):
                op(Tensor.addcmul_, rot, gg[:, :, :, k, None, :], pose[None, :, None, :, k, :])
            op(Tensor.copy_, gt[:, :, :, 3], gg[:, :, :, 3])
            op(Tensor.index_add_, gs, 1, idx, gt)
            return
        for f0, f1, s0 in plan.runs:
            if s0 == 0:
                continue
            for g0 in range(f0, f1, _PIECE):
                g1 = min(g0 + _PIECE, f1)
                a0, n = s0 + g0 - f0, g1 - g0
                dst, gf, pf = gs[:, a0 : a0 + n], gg[:, g0:g1], pose[g0:g1]
                for k in range(4):
                    op(
                        Tensor.addcmul_,
                        dst[:, :, :, :3],
                        gf[:, :, :, k, None, :],
                        pf[None, :, None, :, k, :],
                    )
                op(Tensor.add_, dst[:, :, :, 3], gf[:, :, :, 3])

    @staticmethod
    def _hyper_screws(op: Any, kern: Any, h: Tensor, w: Tensor, v: Tensor, buf: Any) -> Tensor:
        """Record coefficients 1..K of every joint's hyper screw ``Sh = Ad_(H_p) J``,
        (K, nm, 6, b): with ``Q_a``, ``t_a`` the rotation and translation blocks of coefficient a
        of the parent's ``H`` (``Q_0 = I``, ``t_0 = 0``),
        ``wh_a = Q_a w``, ``vh_a = Q_a v + sum_(j=1..a) t_j x wh_(a-j)``."""
        K, nm, b = h.shape[0], kern.nm, h.shape[-1]
        parents = [p for ps in kern.level_parents for p in ps]
        if parents == list(range(nm)):
            hp = h[:, :nm]
        else:
            hp = buf(K, nm, 3, 4, b)
            idx = torch.tensor(parents, dtype=torch.long, device=h.device)
            op(torch.index_select, h, 1, idx, out=hp)
        sh = buf(K, nm, 6, b)
        wh, vh = sh[:, :, :3], sh[:, :, 3:]
        for dst, x in ((wh, w), (vh, v)):
            op(torch.mul, hp[:, :, :, 0], x[None, :, None, 0], out=dst)
            for k in (1, 2):
                op(Tensor.addcmul_, dst, hp[:, :, :, k], x[None, :, None, k])
        t = hp[:, :, :, 3]  # (K, nm, 3, b)
        _cross_acc(op, vh, t, w[None].expand(K, nm, 3, b))  # j = a: t_a x w
        for j in range(1, K):  # vh_a += t_j x wh_(a-j), a - j >= 1
            _cross_acc(op, vh[j:], t[j - 1, None].expand(K - j, nm, 3, b), wh[: K - j])
        return sh

    def run(self) -> None:
        """``gq`` from ``gout`` and the forward plan's buffers (same chunk)."""
        for f, args, kw in self.ops:
            f(*args, **kw)  # type: ignore[operator]


#: lanes from which the frames' sums go run by run (fewer lanes: gathered and scattered)
_WIDE = 64
#: chunk lanes from which cotangents zero but in one coefficient take the adjoint's op list for
#: them (:meth:`._tree_wrench._OutputAdjoint._ops_at`: less data, a few more ops). Interleaved,
#: snap penalty of every frame, forward + backward: iiwa 7 at B = 256 2.34 against 2.63 ms and
#: tree29 6.69 against 6.91 ms; at B = 101 (one chunk of 101 lanes) 1.86 against 1.74 ms
_SPARSE_LANES = 128
#: ``False`` gives cotangents the same in every sample (a sum's) an adjoint of full lanes
#: rather than one of a single broadcast lane (the 29-frame tree's sum loss at B = 1e4,
#: interleaved: 187 against 166 ms forward + backward); for benchmarks and debugging only
LANE_CONSTANT = True
#: frames per piece of a run in step 1
_PIECE = 4


def _cross_acc(op: Any, out: Tensor, a: Tensor, b: Tensor) -> None:
    """Record ``out += a x b`` over axis -2 of (..., 3, b) tensors."""
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        op(Tensor.addcmul_, out[..., i, :], a[..., j, :], b[..., k, :])
        op(Tensor.addcmul_, out[..., i, :], a[..., k, :], b[..., j, :], value=-1.0)


def _column_block(
    marks: list[tuple[int, Tensor, int] | None], at: list[int], device: torch.device
) -> tuple[Tensor, Tensor, int, list[int]] | None:
    """``(src, idx, j, frames)`` when the column cotangents of at least two frames (``marks``:
    :func:`torch_hyper._origin.origin_mark` of each frame's, None for the others) are views of
    one block (one penalty's backward) at consecutive places k0.., all of coefficient j:
    ``src`` (m, 3, B) their columns, ``idx`` their entries in ``gout`` (``at``), ``frames``
    their positions in ``grads``. Else None."""
    found = [(mk[2], f) for f, mk in enumerate(marks) if mk is not None]
    if len(found) < 2:
        return None
    j, block = None, None
    for mk in marks:
        if mk is None:
            continue
        if block is None:
            j, block = mk[0], mk[1]
        elif mk[1] is not block or mk[0] != j:
            return None
    found.sort()
    k0 = found[0][0]
    if [k for k, _ in found] != list(range(k0, k0 + len(found))):
        return None
    frames = [f for _, f in found]
    idx = _index([at[f] for f in frames], device)
    return cast(Tensor, block)[:, k0 : k0 + len(found)].transpose(0, 1), idx, cast(int, j), frames


#: index tensors of :func:`_column_block`, by (entries, device): a penalty's backward asks for
#: the same few on every call
_INDEX: dict[tuple[tuple[int, ...], torch.device], Tensor] = {}


def _index(entries: list[int], device: torch.device) -> Tensor:
    key = (tuple(entries), device)
    idx = _INDEX.get(key)
    if idx is None:
        if len(_INDEX) >= 64:
            _INDEX.clear()
        with torch.inference_mode(False):
            idx = _INDEX[key] = torch.tensor(entries, dtype=torch.long, device=device)
    return idx


class TreeFunction(torch.autograd.Function):
    """The tree kernel with its hand-derived, planned backward.

    ``qc`` (K+1, B, n) -> one tensor (K+1, B, 4, 4) per frame (views of batch-last blocks, as
    the no-grad route returns). The forward runs the preallocated plan chunk by chunk and keeps
    ``qc`` and its result blocks. Where the frames include every moving frame's parent frame
    (:func:`._tree_wrench.outputs_suffice`) and the results were not edited in place since, the
    backward reads them (:class:`._tree_wrench._OutputAdjoint`: no forward again; on
    :data:`_FRAME_WISE_MIN` samples or more frame by frame, see ``_frame_wise_grad``). Otherwise
    it reruns the forward in its own, smaller chunks (except the last one when the chunks agree
    and it is still in the plan's buffers: the forward of few lanes runs the backward's own
    plan; wide ones run the forward-only level plan) and replays :class:`_BackPlan` on each.
    Either way memory is that of one chunk beyond the results (which, on the first route, the
    graph keeps until its backward ran, even where the caller dropped them). Per-frame outputs
    (not views of one stacked result) keep autograd from zero-filling the whole result once per
    frame. A cotangent the same for every sample (a sum) is written once, and where every
    cotangent is, the adjoint reads them from one broadcast lane. An origin penalty's
    (:func:`torch_hyper._origin.origin_mark`: zero but one translation column) is read by
    that column alone, the columns of one penalty's frames in one copy per chunk, and where
    every cotangent is zero but in one coefficient the adjoint forms only the terms that can
    be nonzero.
    """

    @staticmethod
    def forward(ctx: Any, qc: Tensor, kern: Any, frames: tuple[int, ...]) -> tuple[Tensor, ...]:  # type: ignore[override]
        order, batch = qc.shape[0] - 1, qc.shape[1]
        # forward chunks of the forward's size; the backward takes its own (smaller) ones
        step, lanes = chunking(batch, kern.lanes(order, len(frames)))
        # the no-grad route's per-frame block shape: both routes share one reusable set
        shape = (order + 1, 1, 4, 4, lanes)
        blocks = [blk[:, 0] for blk in output_blocks(kern, [shape] * len(frames), qc)]
        qb = qc.detach().permute(0, 2, 1)
        plan = forward_plan(kern, order, step, frames)
        b0 = 0
        for b0 in range(0, batch, step):
            r = min(step, batch - b0)
            plan.load(qb, b0, r)
            plan.run(per_frame=[blk[..., b0 : b0 + step] for blk in blocks])
        ctx.save_for_backward(qc)
        ctx.set_materialize_grads(False)
        ctx.kern, ctx.frames, ctx.step = kern, frames, step
        ctx.plan, ctx.stamp, ctx.last = plan, plan.stamp, b0
        # the blocks themselves (not the returned views: no reference cycle through the graph)
        # and their versions, which an in-place edit of a result (even detached) changes
        ctx.blocks = blocks if outputs_suffice(kern, frames) else None
        ctx.versions = [blk._version for blk in blocks]
        return tuple(blk[..., :batch].permute(0, 3, 1, 2) for blk in blocks)

    @staticmethod
    def backward(ctx: Any, *grads: Tensor | None) -> tuple[Tensor | None, None, None]:  # type: ignore[override]
        (qc,) = ctx.saved_tensors
        k1, batch, n = qc.shape
        blocks, ctx.blocks = ctx.blocks, None
        if all(gr is None for gr in grads):
            return None, None, None
        kern, frames = ctx.kern, ctx.frames
        if torch.is_grad_enabled():
            # create_graph=True: the gradient itself must be differentiable (a Hessian-vector
            # product); the adjoint's in-place buffers are not, so differentiate the
            # out-of-place twin instead. (Marking the backward once-differentiable would not
            # do: ``torch.autograd.grad(..., inputs=q)`` prunes its error node, which hangs off
            # a detached alias, and the kernel's second-order part would silently be missing.)
            ctx.plan = None
            return _twin_grad(kern, qc, frames, grads), None, None
        step = chunking(batch, kern.lanes(k1 - 1, len(frames), backward=True))[0]
        plan, fresh = ctx.plan, False
        if plan is not None and step >= batch and plan.b == step and not plan.by_level:
            # one chunk, perhaps still in the buffers of this thread's plan: then nothing is
            # rerun and the adjoint of _BackPlan is the cheaper one
            plan = kern.plan(k1 - 1, step, frames)
            fresh = plan is ctx.plan and plan.stamp == ctx.stamp
        at = list(range(len(grads)))  # the gout entry of each frame's cotangent
        outputs_ok = (
            blocks is not None and not fresh and [blk._version for blk in blocks] == ctx.versions
        )
        # every cotangent the same for every sample (a sum's): the adjoint's of one lane
        flat = all(gr is None or gr.stride(1) == 0 for gr in grads) and LANE_CONSTANT
        # cotangents the same for every sample are one lane on either route: only the results
        # read frame by frame differ, which pays where the all-frames chunk of them is large
        # (and so are origin penalties' columns)
        wide = qc.element_size() * k1 * 12 * len(frames) * step > _FRAME_WISE_BYTES
        column = _one_column(grads) if wide else None
        if outputs_ok and batch >= _FRAME_WISE_MIN and FRAME_WISE:
            if (flat and wide) or column is not None or (not flat and _dense(grads)):
                ctx.plan = None
                g = _frame_wise_grad(kern, qc, frames, blocks, grads, flat, column)
                return g, None, None
        if outputs_ok:
            adj = output_adjoint(kern, k1 - 1, step, frames, lane_constant=flat)
            gout = adj.gout[:, :, :, :3].transpose(2, 3)  # (K+1, F', 3, 4, b) views
            at = adj.g_at
        else:
            plan = kern.plan(k1 - 1, step, frames)  # this thread's plan
            back, blocks = plan.back_plan(), None
            gout = back.gout
        # cotangents the same for every sample (stride 0, e.g. from a sum): written once
        same = [gr is not None and gr.stride(1) == 0 for gr in grads]
        # an origin penalty's cotangent, zero but coefficient j's translation column: zeroed
        # once, that column alone copied per chunk (a 20th of the cotangent at order 4); the
        # columns of one penalty's frames lie in one block: one copy per chunk for all of them
        marks = [None if gr is None or same[f] else origin_mark(gr) for f, gr in enumerate(grads)]
        col = [None if mk is None else mk[0] for mk in marks]
        block = _column_block(marks, at, gout.device)
        zeroed = all(gr is None or col[f] is not None for f, gr in enumerate(grads))
        if zeroed:
            gout.zero_()  # every frame's entry in one call (the adjoint's own ones it sets)
        for f, gr in enumerate(grads):
            if gr is None or col[f] is not None:
                if not zeroed:
                    gout[:, at[f]].zero_()
            elif same[f]:
                gout[:, at[f]].copy_(gr[:, :1, :3, :].permute(0, 2, 3, 1))
        inblock = set(block[3]) if block is not None else set()
        chunked = [
            f for f, gr in enumerate(grads) if gr is not None and not same[f] and f not in inblock
        ]
        dense = [f for f in chunked if col[f] is None]
        # coefficients of the column cotangents: with no dense one, the adjoint's preparation
        # of its cotangents runs once for all coefficients, then per chunk for these alone
        cols = sorted({cast(int, col[f]) for f in chunked + sorted(inblock) if col[f] is not None})
        # every view made once: per chunk only its lanes are sliced (the 29-frame tree at
        # B = 1e4 makes 40 chunks of 29 frames)
        gsrc = [
            cast(Tensor, grads[f])[:, :, :3, :].permute(0, 2, 3, 1)
            if col[f] is None
            else cast(Tensor, grads[f])[col[f], :, :3, 3].mT
            for f in chunked
        ]
        gdst = [gout[:, at[f]] if col[f] is None else gout[col[f], at[f], :, 3] for f in chunked]
        if blocks is not None:
            # the outputs the adjoint reads (frames merged into another of their slot: none)
            tops = [blocks[f][:, :3].transpose(1, 2) for f in adj.needs_output]
            tts = [adj.tt[:, j] for j in range(len(adj.needs_output))]
        # several chunks and no dense cotangent: the fixed part in gout for every chunk is
        # prepared once, per chunk only the coefficients of the column cotangents
        once = not dense and step < batch
        if blocks is not None and once:
            adj.prepare()
        # every cotangent zero but in one coefficient (origin penalties of one order): on wide
        # chunks the adjoint forms only the terms that can be nonzero
        sparse = len(cols) == 1 and not dense and not any(same) and step >= _SPARSE_LANES
        only = cols[0] if sparse else None
        qb = qc.detach().permute(0, 2, 1)
        # in qc's own layout, from the pool (fresh memory costs page faults, and a gradient
        # that does not match its leaf's layout is cloned by autograd)
        (g,) = reusable("tree.gq", [(k1, batch, n)], qc)
        for b0 in reversed(range(0, batch, step)):
            r = min(step, batch - b0)
            if blocks is not None:
                # one foreach call per chunk (29-frame tree, B = 1e4: forward+backward 2.7 %
                # faster than a copy per frame, interleaved)
                torch._foreach_copy_(
                    tts if r == step else [d[..., :r] for d in tts],
                    [t[..., b0 : b0 + r] for t in tops],
                )
            elif not (plan is ctx.plan and plan.stamp == ctx.stamp and b0 == ctx.last):
                plan.load(qb, b0, r)
                plan.run_poses()
            if r == batch and len(dense) == len(grads) > 1 and at == list(range(len(grads))):
                # one chunk, every frame: one stacked copy instead of one copy per frame
                top = torch.stack([cast(Tensor, gr)[:, :, :3] for gr in grads], 1)
                gout[:, : len(grads), ..., :r].copy_(top.permute(0, 1, 3, 4, 2))
            elif chunked:
                torch._foreach_copy_(
                    [d[..., :r] for d in gdst], [t[..., b0 : b0 + r] for t in gsrc]
                )
            if block is not None:
                src, idx, j = block[:3]
                gout[j, :, :, 3, :r].index_copy_(0, idx, src[..., b0 : b0 + r])
            if blocks is not None:
                if once:
                    for j in cols:
                        adj.prepare(j)
                adj.run(prep=not once, j=only)
                gq = adj.gq
            else:
                back.run()
                gq = back.gq
            g[:, b0 : b0 + r].copy_(gq[..., :r].permute(0, 2, 1))
        ctx.plan = None
        return g.detach(), None, None  # a new tensor on the pooled memory: autograd keeps it


#: ``False`` keeps dense cotangents on the all-frames adjoint (benchmarks and debugging only)
FRAME_WISE = True
#: samples from which dense cotangents of every frame take the frame-wise adjoint
#: (:meth:`._tree_wrench._OutputAdjoint.run_frames`), and its chunk: one frame's output and
#: cotangent of this many lanes (about 1.3 MB at order 4 in float64) stay in cache while its
#: wrench series is formed, where the all-frames chunks copy every frame's short runs into
#: buffers that do not
_FRAME_WISE_LANES = 2048
_FRAME_WISE_MIN = 512
#: cotangents the same for every sample (a sum's) and origin penalties' take the frame-wise
#: adjoint where the all-frames route's results of one chunk exceed this: at B = 1e4, order 4,
#: the 29-frame tree (3.6 MB per 256-lane chunk) 0.84x (sum) and 0.85x (snap penalty), the
#: iiwa 7 (2.2 MB per 512-lane chunk) 1.02x and 0.99x: break-even (medians of interleaved pairs)
_FRAME_WISE_BYTES = 2 << 20


def _dense(grads: tuple[Tensor | None, ...]) -> bool:
    """Every cotangent given differs between samples and is no origin penalty's (those have
    cheaper routes, the all-frames adjoint reading one lane or one column)."""
    return all(gr is None or (gr.stride(1) != 0 and origin_mark(gr) is None) for gr in grads)


def _one_column(grads: tuple[Tensor | None, ...]) -> int | None:
    """j when every cotangent given is an origin penalty's of coefficient j, else None."""
    cols = set()
    for gr in grads:
        if gr is not None:
            mark = origin_mark(gr)
            if mark is None:
                return None
            cols.add(mark[0])
    return cols.pop() if len(cols) == 1 else None


def _frame_wise_grad(
    kern: Any,
    qc: Tensor,
    frames: tuple[int, ...],
    blocks: list[Tensor],
    grads: tuple[Any, ...],
    lane_constant: bool,
    column: int | None,
) -> Tensor:
    """``dL/dqc`` by the frame-wise adjoint from the results ``blocks`` and dense cotangents
    (or, ``lane_constant``, cotangents the same for every sample; ``column``, origin
    penalties' of that coefficient, read from their penalty's block of columns)."""
    k1, batch, n = qc.shape
    step = chunking(batch, _FRAME_WISE_LANES)[0]
    adj = output_adjoint(kern, k1 - 1, step, frames, lane_constant=lane_constant, frame_wise=True)
    outputs = [blk[:, :3].transpose(1, 2) for blk in blocks]  # (K+1, 4, 3, L) column by column
    cotangents: list[Tensor | None]
    if column is not None:  # (3, B) each: the translation column of coefficient ``column``
        marks = [None if gr is None else origin_mark(gr) for gr in grads]
        cotangents = [None if mk is None else mk[1][:, mk[2]] for mk in marks]
    else:  # (K+1, 4, 3, B) column by column; None: zero
        cotangents = [None if gr is None else gr[:, :, :3, :].permute(0, 3, 2, 1) for gr in grads]
    (g,) = reusable("tree.gq", [(k1, batch, n)], qc)
    for b0 in range(0, batch, step):
        r = min(step, batch - b0)
        adj.run_frames(outputs, cotangents, b0, r, column)
        g[:, b0 : b0 + r].copy_(adj.gq[..., :r].permute(0, 2, 1))
    return g.detach()


def _twin_grad(
    kern: Any, qc: Tensor, frames: tuple[int, ...], grads: tuple[Tensor | None, ...]
) -> Tensor | None:
    """``dL/dqc`` for the frames' cotangents ``grads`` through the out-of-place twin
    (``TreeKernel.run``), as a differentiable function of ``qc`` and ``grads``: the frames'
    top rows are the twin's (the bottom rows are constants, their cotangents do not matter)."""
    with torch.enable_grad():
        top = kern.run(qc.permute(0, 2, 1), frames)  # (K+1, F, 3, 4, B)
        used = [f for f, gr in enumerate(grads) if gr is not None]
        # the cotangents as grad_outputs, not as factors of a scalar: their own dependence on
        # qc is autograd's to follow (a factor would be differentiated here too)
        (gq,) = torch.autograd.grad(
            [top[:, f] for f in used],
            qc,
            [cast(Tensor, grads[f])[:, :, :3, :].permute(0, 2, 3, 1) for f in used],
            create_graph=True,
            allow_unused=True,
        )
    return gq
