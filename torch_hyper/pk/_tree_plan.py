"""Preallocated plan of the frame-tree kernel: buffers, views and a fixed op list per chunk.

See :mod:`torch_hyper.pk._tree` for the algorithm (Theorem 2, eq. (48), along pk's frame tree,
level by level); :meth:`torch_hyper.pk._tree.TreeKernel.run` is the out-of-place twin.

Two orders of the same ops, chosen by the plan:

* ``keep=True`` (what the rerun adjoint of :mod:`torch_hyper.pk._tree_grad` reads) or
  few lanes (``b < _LEVEL_LANES``, where dispatch dominates): every stage over all moving joints
  at once (poses, screws, increments, products level by level, then every frame's output), the
  fewest torch calls, every joint's values kept;
* ``keep=False`` on wide chunks (the forward alone): poses and screws of all joints, then *one
  level at a time* its increments ``A``, products ``H`` and frame outputs, in buffers one level
  wide (``H`` of the levels still read, :func:`~torch_hyper.pk._tree_pool.level_buffers`), which
  stay in cache from level to level and chunk to chunk; each frame goes into the caller's result
  as soon as its level is done. A tree takes the depth-first twin of its kernel here
  (:attr:`TreeKernel.wide <torch_hyper.pk._tree.TreeKernel>`): one joint per level, each run of
  a chain of joints forming its poses and screws at its start, each joint continuing its
  parent's ``H`` in place as in the serial kernel.

Outputs are formed in the plan's (K+1, F, 4, 4, b) buffer (one level of frames wide when
``keep=False``), whose bottom rows are set once, and copied into the result; into per-frame
results, a level plan copies only the poses and forms ``G_j = H_j T_f`` straight in the result
(the result is written once, not written to the buffer, read and written again). Either way
every entry of the result is written, so a reused result block never keeps a caller's edits.
Runs of in-place multiply-adds are fused into foreach calls
(:func:`torch_hyper.pk._tree_pool.fuse`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, cast

import torch
from torch import Tensor

from ._tree_out import _OutputOps, _ranges
from ._tree_pool import _chain_runs, fuse, level_buffers

__all__ = ["_Plan"]

Op = tuple[object, tuple[object, ...], dict[str, object]]

#: chunks of at least this many lanes run level by level (see the module docstring)
_LEVEL_LANES = 256


class _Plan(_OutputOps):
    """Preallocated buffers and a prebuilt op list for one chunk of ``b`` samples (no autograd).

    Eager torch costs about a microsecond per view and per op, as much as a multiply-add over a
    whole chunk, so every buffer and every view is made once here and :meth:`run` replays a
    fixed list of ``out=``/in-place calls (the serial kernel's design). Differentiable inputs
    take :meth:`TreeKernel.run` instead, the out-of-place twin.

    Attributes:
        q: (K+1, n, b) input coefficients (filled by :meth:`load`; (K+1, nm, b) in the moving
            frames' order where they are not the joints in order).
        own: (K+1, F, 4, 4, b) the frames' hyper transforms after :meth:`run`.
        stages: (ops, output ops of coefficients >= 1, frames final after them, the buffer
            holding those frames, copies of slot poses into that buffer, which a run into
            per-frame results skips: it reads those poses from their slots) per stage.
        saved: views of the buffers the hand-derived backward reads.
    """

    #: bytes of its own buffers (:func:`torch_hyper._reuse.storage_bytes`), for its cache
    nbytes: int = 0

    def __init__(
        self, kern: Any, order: int, b: int, frames: tuple[int, ...], keep: bool = True
    ) -> None:
        dt, dev = kern.dtype, kern.device
        nm, K = kern.nm, order
        self.order, self.b = order, b
        self._kern = kern
        self._back: Any = None
        #: counts the runs: the backward knows whether the buffers still hold its chunk
        self.stamp = 0
        #: the chain's joint of every moving frame where that is not the identity: then
        #: :meth:`load` gathers the joints straight into ``q`` (K+1, nm, b), in the plan's order
        self.q_gather: Tensor | None = None

        def buf(*shape: int) -> Tensor:
            return torch.zeros(shape, dtype=dt, device=dev)

        self._buf = buf
        self.q = buf(K + 1, kern.n_joints, b)
        nfr = len(frames)
        self.rel = kern.frame_rel[list(frames)][..., None]  # (F, 3, 4, 1)
        anchors = [kern.frame_anchor_slot[f] for f in frames]
        eyes = [kern.frame_rel_is_eye[f] for f in frames]
        self.anchors, self.rel_eye = anchors, eyes
        # runs of frames with consecutive anchor slots (and equal rel-is-identity flags)
        self.runs: list[tuple[int, int, int]] = []
        f0 = 0
        for f in range(1, nfr + 1):
            if (
                f == nfr
                or eyes[f] != eyes[f0]
                or (anchors[f0] == 0) != (anchors[f] == 0)
                or (anchors[f0] != 0 and anchors[f] != anchors[f0] + f - f0)
            ):
                self.runs.append((f0, f, anchors[f0]))
                f0 = f
        by_level = nm > 0 and b >= _LEVEL_LANES and not keep
        self.by_level = self.scratch = by_level
        const = [f for f in range(nfr) if anchors[f] == 0]
        #: where frame f's result is: (buffer, index) per stage (see :meth:`run`)
        self.pos = list(range(nfr))
        #: by level, per moving frame: the operands of ``G_j = H_j T_f`` (see :meth:`run`)
        self.direct: dict[int, tuple[Tensor, ...]] = {}
        if self.scratch:
            widest_f = max(
                [sum(1 for f in range(nfr) if i < anchors[f] <= j) for i, j, _ in kern.levels]
            )
            own = buf(K + 1, max(widest_f, 1), 4, 4, b)
            self.const = buf(K + 1, max(len(const), 1), 4, 4, b)
            self.const[0, :, 3, 3] = 1.0
            for k, f in enumerate(const):  # frames without a moving ancestor: set once
                self.const[0, k, :3] = self.rel[f]
                self.pos[f] = k
        else:
            own = buf(K + 1, nfr, 4, 4, b)
            self.const = own
            for f in const:
                own[0, f, :3] = self.rel[f]
        own[0, :, 3, 3] = 1.0
        self.own, self.own_top = own, own[:, :, :3]
        #: the bottom rows of a hyper transform, (K+1, 4, b): [0, 0, 0, 1] and zeros above
        self.bottom = buf(K + 1, 4, 1)
        self.bottom[0, 3] = 1.0
        self.bottom = self.bottom.expand(K + 1, 4, b)
        #: ``G = H T`` of one frame, formed here (in cache) and written to its result once
        self.gtmp = buf(K, 3, 4, b) if by_level and K else buf(0)
        self.t = buf(1, 3, 4, b)
        self.h = buf(K, 1, 3, 4, b)
        self.saved: dict[str, Tensor] = {}
        #: (ops, output ops of coefficients >= 1, frames final after them, their buffer,
        #: pose copies into that buffer)
        self.stages: list[tuple[list[Op], list[Op], list[int], Tensor, list[Op]]] = [
            ([], [], const, self.const, [])
        ]
        if nm == 0:
            return
        self._build(kern)
        self.stages = [(fuse(o), fuse(g), fr, src, fuse(c)) for o, g, fr, src, c in self.stages]

    # -- construction ------------------------------------------------------------------------

    def _build(self, kern: Any) -> None:
        K, nm, b, buf = self.order, kern.nm, self.b, self._buf
        dt, by_level, scratch = kern.dtype, self.by_level, self.scratch
        pre: list[Op] = self.stages[0][0]

        def rec(ops: list[Op]) -> Callable[..., None]:
            def op(f: object, *args: object, **kw: object) -> None:
                ops.append((f, args, kw))

            return op

        op = rec(pre)
        if bool(torch.equal(kern.joint_of.cpu(), torch.arange(kern.n_joints))):
            qm = self.q
        else:  # loaded in the moving frames' order (one gather, no copy of q first)
            qm = self.q = buf(K + 1, nm, b)
            self.q_gather = kern.joint_of
        self.revm = revm = kern.rev.to(dt)
        self.prism = 1.0 - revm
        rev_list = [bool(r) for r in kern.rev.tolist()]
        self.rev_list = rev_list
        # A: local factors x_f = C + sin q X1 + (1 - cos q) X2 + q X3, all moving frames
        # depth first by level (``kern.dfs``), the first level of each run of a chain of joints
        # forms the poses and screws of its joints (:meth:`_run_start`), then each its level
        dfs = by_level and kern.dfs
        self.x = x = buf(nm, 3, 4, b)
        self.sin0 = buf(nm, b) if kern.any_rev else buf(0)  # sin q, 1 - cos q
        self.omc0 = buf(nm, b) if kern.any_rev else buf(0)
        self.qm = qm
        self._factors(op, 0, nm)
        t = buf(nm + 1, 3, 4, b)
        t[0] = kern.base[:, :, None]
        slots: list[int] = []
        for _, _, sel in kern.levels:
            slots += list(range(sel.start, sel.stop)) if isinstance(sel, slice) else sel.tolist()
        tp_view = slots == list(range(nm))
        # depth first by level, the poses and screws read the parents' poses where they lie
        tp_all = t[:nm] if tp_view or dfs else buf(nm, 3, 4, b)
        w0 = kern.levels[0][1]  # the first level: the root's children, whose parent pose is I
        tp_all[:w0] = kern.base[:, :, None]  # (a view of t[0] already where tp_view)
        if not (tp_view or dfs):  # gathered parents' poses: every root child's is I, set once
            for (i, j, _), ps in zip(kern.levels, kern.level_parents):
                if not any(ps):
                    tp_all[i:j] = kern.base[:, :, None]
        self.t, self.x, self.tp, self.qm = t, x, tp_all, qm
        self.saved = dict(qm=qm, x=x, tp=tp_all, t=t)
        widest = max(j - i for i, j, _ in kern.levels)
        #: screws level by level into buffers one level wide (see the by-level stages)
        self.narrow = scratch and not tp_view and not kern.dfs
        #: per level: the level holding its parents (None: the root), whether its product
        #: continues their H in place, and the buffer of ``hs`` holding its H
        self.plevel, self.inplace, self.hsel = level_buffers(kern.levels, kern.level_parents)
        if K:
            rows = widest if self.narrow else nm
            self.wc, self.jj = buf(rows, 3, 2, b), buf(rows, 3, 8, b)
            self.s, self.d = buf(K, nm, b), buf(K, nm, b)
            self.a = buf(K, widest if scratch else nm, 3, 4, b)
            if scratch:
                # H of the levels whose H is still read (breadth first: the previous and the
                # current level, alternating; see level_buffers)
                self.hs = [buf(K, widest, 3, 4, b) for _ in range(max(self.hsel) + 1)]
            else:
                self.h = buf(K, nm + 1, 3, 4, b)
            self.hbuf = buf(K, widest, 3, 4, b)
            self._series(op, qm[1:], 0, nm)
            self._constant_screws(w0)
        # the stages: one per level (by_level), or all levels in one stage
        level_of_slot = [0] * (nm + 1)
        for li, (i, j, _) in enumerate(kern.levels):
            for s in range(i + 1, j + 1):
                level_of_slot[s] = li
        moving = [f for f in range(len(self.anchors)) if self.anchors[f] != 0]
        if by_level:  # poses and screws of all joints first (few ops), then level by level
            # where the parents' poses are no view of the poses (a tree), the screws go level
            # by level instead, into buffers one level wide, reading the parents' poses where
            # they lie (no gather of a slice of them): the 29-frame tree at B = 1e4 about 4 %
            # faster (82.1 against 85.4 ms, interleaved, AMD EPYC)
            per_level = self.narrow
            levels = [] if dfs else kern.levels  # depth first: the poses by run (_run_start)
            parents = [self._poses(op, lev, tp_view, not per_level) for lev in levels]
            if K and not per_level and nm > w0 and not dfs:
                self._screws(op, w0, nm)
            # runs of slots whose parents are the slots before them (their poses a view)
            runs = {i: (i, j, p) for i, j, p in _chain_runs(kern.level_parents, 0)} if dfs else {}
            for li, lev in enumerate(kern.levels):
                fr = [f for f in moving if level_of_slot[self.anchors[f]] == li]
                if scratch:
                    for k, f in enumerate(fr):
                        self.pos[f] = k
                ops: list[Op] = []
                gops: list[Op] = []
                cops: list[Op] = []
                self.stages.append((ops, gops, fr, self.own, cops))
                lop = rec(ops)
                if li in runs:
                    self._run_start(lop, *runs[li], w0)
                if K and per_level and li > 0:
                    self._screws(lop, lev[0], lev[1], parents[li])
                if K:
                    self._increments(lop, lev[0], lev[1], li)
                    self._products(lop, li)
                self._outputs(lop, rec(gops), fr, li, rec(cops))
        else:
            ops, gops = [], []
            self.stages.append((ops, gops, moving, self.own, []))
            lop = rec(ops)
            for lev in kern.levels:
                self._poses(lop, lev, tp_view)
            if K:
                if nm > w0:
                    self._screws(lop, w0, nm)
                self._increments(lop, 0, nm)
                for li in range(len(kern.levels)):
                    self._products(lop, li)
            self._outputs(lop, rec(gops), moving, None)
        if K and not scratch:
            jj = self.jj
            self.saved.update(
                h=self.h,
                w=self.wc[:, :, 0],
                c=self.wc[:, :, 1],
                v=jj[:, :, 3],
                jm=jj[:, :, :4],
                j2=jj[:, :, 4:],
                s=self.s,
                d=self.d,
                a=self.a,
            )

    def _poses(
        self, op: Callable[..., None], lev: tuple[int, int, Any], tp_view: bool, gather: bool = True
    ) -> Tensor:
        """B: poses of one level, ``T_i = T_p x_i`` (slot 0 is the identity).

        Returns the parents' poses it read: a view of ``tp``, or with ``gather=False`` and a
        slice of parents a view of the poses ``t`` themselves (``tp`` left unwritten).
        """
        i, j, sel = lev
        t, x = self.t, self.x
        dst, tp, xl = t[i + 1 : j + 1], self.tp[i:j], x[i:j]
        if i == 0 or (isinstance(sel, slice) and sel == slice(0, 1)):  # the root's children
            op(Tensor.copy_, dst, xl)
            return tp if i == 0 else t[sel]  # (tp[:w0] holds the identity, set once)
        if not tp_view:
            if isinstance(sel, slice) and not gather:
                tp = t[sel]
            elif isinstance(sel, slice):
                op(Tensor.copy_, tp, t[sel])
            else:
                op(torch.index_select, t, 0, sel, out=tp)
        op(torch.mul, tp[:, :, 0, None, :], xl[:, None, 0], out=dst)
        op(Tensor.addcmul_, dst, tp[:, :, 1, None, :], xl[:, None, 1])
        op(Tensor.addcmul_, dst, tp[:, :, 2, None, :], xl[:, None, 2])
        op(Tensor.add_, dst[:, :, 3], tp[:, :, 3])
        return tp

    def _factors(self, op: Callable[..., None], i: int, j: int) -> None:
        """A: local factors ``x = C + sin q X1 + (1 - cos q) X2 + q X3`` of joints i:j."""
        kern, q0, x = self._kern, self.qm[0, i:j], self.x[i:j]
        if kern.any_rev:
            sin0, omc0 = self.sin0[i:j], self.omc0[i:j]
            op(torch.sin, q0, out=sin0)
            op(torch.cos, q0, out=omc0)
            op(Tensor.neg_, omc0)
            op(Tensor.add_, omc0, 1.0)
            # x = C + sin q X1 in one op, no copy of C (29-frame tree, B = 1e4: 4 % faster)
            c0, c1 = kern.x0[i:j, ..., None], kern.x1[i:j, ..., None]
            op(torch.addcmul, c0, c1, sin0[:, None, None, :], out=x)
            op(Tensor.addcmul_, x, kern.x2[i:j, ..., None], omc0[:, None, None, :])
        else:
            op(Tensor.copy_, x, kern.x0[i:j, ..., None])
        if not kern.all_rev:
            op(Tensor.addcmul_, x, kern.x3[i:j, ..., None], q0[:, None, None, :])

    def _run_start(self, op: Callable[..., None], i: int, j: int, p: int, w0: int) -> None:
        """Depth first: poses and screws of the run of joints i:j, whose parents are the slots
        ``p:p + j - i`` (their poses a view; the screws of the first ``w0`` joints are constant).

        In the stage of the run's first level, so that they are still in cache when its levels
        read them. The 29-frame tree at B = 1e4 runs about 8 % faster depth first than breadth
        first (median of 40-60 interleaved pairs, AMD EPYC), the same with the factors and
        series formed per run too.
        """
        for lev in self._kern.levels[i:j]:
            self._poses(op, lev, False, gather=False)
        r0 = max(i, w0)
        if self.order and r0 < j:
            self._screws(op, r0, j, self.t[p + r0 - i : p + j - i])

    def _screws(self, op: Callable[..., None], i: int, j: int, tp: Tensor | None = None) -> None:
        """C: current screws ``[J | J^2]`` of joints i:j (eq. (50)): direction w, axis point c,
        moment v = c x w; ``J = [w^ | v]``, ``J^2 = [w w^T - I | w x v]``. ``tp``: the
        parents' poses (default ``self.tp[i:j]``)."""
        kern = self._kern
        rev = self.rev_list[i:j]
        any_rev, all_rev = any(rev), all(rev)
        vec, tp = kern.vec[i:j], (self.tp[i:j] if tp is None else tp)
        r0 = 0 if self.narrow else i
        wc, jj = self.wc[r0 : r0 + j - i], self.jj[r0 : r0 + j - i]
        op(torch.mul, tp[:, :, 0, None, :], vec[:, None, 0, :, None], out=wc)
        for c in range(1, 4):
            op(Tensor.addcmul_, wc, tp[:, :, c, None, :], vec[:, None, c, :, None])
        w, cp, v = wc[:, :, 0], wc[:, :, 1], jj[:, :, 3]
        revm, prism = self.revm[i:j], self.prism[i:j]
        if not any_rev:  # prismatic screws (0, w): J = [0 | w], J^2 = 0 (not read)
            if self.narrow:  # the rows of the previous level's screws
                op(Tensor.zero_, jj[:, :, :3])
            op(Tensor.copy_, v, w)
            op(Tensor.zero_, w)
            return
        _cross_ops(op, v, cp, w)
        if not all_rev:
            op(Tensor.mul_, v, revm[:, None, None])
            op(Tensor.addcmul_, v, w, prism[:, None, None])
            op(Tensor.mul_, w, revm[:, None, None])
        for (r, c), (k, sign) in _SKEW.items():
            op(torch.mul, w[:, k], sign, out=jj[:, r, c])
        ww = jj[:, :, 4:7]
        op(torch.mul, w[:, :, None, :], w[:, None, :, :], out=ww)
        op(Tensor.sub_, torch.diagonal(ww, dim1=1, dim2=2), 1.0)
        if not all_rev:
            op(Tensor.mul_, ww, revm[:, None, None, None])
        _cross_ops(op, jj[:, :, 7], w, v)

    def _constant_screws(self, w0: int) -> None:
        """The screws of the first level (the root's children), once: their parent pose is the
        identity, so they are constants. Rows ``:w0`` of ``wc``/``jj``, or one-lane buffers
        ``wc0``/``jj0`` of their own where the screws go level by level (``narrow``)."""
        ops: list[Op] = []

        def rec(f: object, *args: object, **kw: object) -> None:
            ops.append((f, args, kw))

        wc, jj = self.wc, self.jj
        lanes = self.b
        if self.narrow:
            self.wc, self.jj = self._buf(w0, 3, 2, 1), self._buf(w0, 3, 8, 1)
            lanes = 1
        eye = self._kern.base[None, :, :, None].expand(w0, 3, 4, lanes)
        self._screws(rec, 0, w0, eye)
        for f, args, kw in ops:
            f(*args, **kw)  # type: ignore[operator]
        self.jj0 = self.jj
        self.wc, self.jj = wc, jj

    def _series(self, op: Callable[..., None], xq: Tensor, r0: int, r1: int) -> None:
        """D: series of sin(dq) and 1 - cos(dq) of joints r0:r1 (eq. (31)); prismatic: dq, 0."""
        K, s, d, xq = self.order, self.s[:, r0:r1], self.d[:, r0:r1], xq[:, r0:r1]
        for m in range(1, K + 1):
            op(Tensor.copy_, s[m - 1], xq[m - 1])
            for i in range(1, m - 1):
                op(Tensor.addcmul_, s[m - 1], xq[i - 1], d[m - i - 1], value=-i / m)
            if m >= 2:
                op(torch.mul, xq[0], s[m - 2], out=d[m - 1])
                op(Tensor.mul_, d[m - 1], 1.0 / m)
                for i in range(2, m):
                    op(Tensor.addcmul_, d[m - 1], xq[i - 1], s[m - i - 1], value=i / m)
        if not self._kern.all_rev:
            op(Tensor.mul_, s, self.revm[r0:r1, None])
            op(Tensor.addcmul_, s, xq, self.prism[r0:r1, None])

    def _increments(self, op: Callable[..., None], i: int, j: int, li: int | None = None) -> None:
        """E1: ``A = s J + d J^2`` of joints i:j (J^2 is zero for prismatic joints); by level
        (``li``), the root's children have ``H = A``, formed in place."""
        a = self.a[:, : j - i] if self.scratch else self.a[:, i:j]
        if self.scratch and li is not None and self.plevel[li] is None:
            a = self._level_h(li)
        r0 = 0 if self.narrow else i
        s, d, jj = self.s[:, i:j], self.d[:, i:j], self.jj[r0 : r0 + j - i]
        if self.narrow and i == 0:  # the first level's constant screws
            jj = self.jj0
        op(torch.mul, s[:, :, None, None, :], jj[None, :, :, :4], out=a)
        if self.order > 1 and any(self.rev_list[i:j]):
            op(Tensor.addcmul_, a, d[:, :, None, None, :], jj[None, :, :, 4:])

    def _level_h(self, li: int) -> Tensor:
        """H of the slots of level ``li``, (K, width, 3, 4, b)."""
        i, j, _ = self._kern.levels[li]
        if self.scratch:
            return self.hs[self.hsel[li]][:, : j - i]
        return self.h[:, i + 1 : j + 1]

    def _products(self, op: Callable[..., None], li: int) -> None:
        """E2: ``H_f = H_p (I + A_f)`` for level ``li`` (eq. (48)): coefficient m gains
        ``A_m + H_m + sum_(p=1..m-1) H_p A_(m-p)``; H's bottom rows are zero. The first level's
        parents are the root (H = 0): ``H_f = A_f``."""
        K, kern = self.order, self._kern
        i, j, sel = kern.levels[li]
        dst = self._level_h(li)
        al = self.a[:, : j - i] if self.scratch else self.a[:, i:j]
        if self.plevel[li] is None:  # H = A (formed in place by _increments when scratch)
            if not self.scratch:
                op(Tensor.copy_, dst, al)
            return
        cpu = dst.device.type == "cpu"
        if self.scratch and self.inplace[li]:
            # in place, as the serial kernel: H_m += H_p A_(m-p) for p downwards (H_p is read
            # before it is updated), then H += A
            dsts, xs, ys = [], [], []
            for p in range(K - 1, 0, -1):
                for c in range(3):
                    dsts.append(dst[p:])
                    xs.append(dst[p - 1, :, :, c, None, :])
                    ys.append(al[: K - p, :, None, c])
            if dsts and cpu:
                op(torch._foreach_addcmul_, dsts, xs, ys)
            else:
                for args in zip(dsts, xs, ys):
                    op(Tensor.addcmul_, *args)
            op(Tensor.add_, dst, al)
            return
        # the parents' H: views of runs of consecutive parents (at most _RUNS of them), else
        # gathered into ``hbuf``
        pieces: list[tuple[Tensor, Tensor, Tensor]] = []  # (H of the parents, A, H)
        if self.scratch:  # parents: positions in their level
            lp = cast(int, self.plevel[li])  # (the root's children returned above)
            start = kern.levels[lp][0] + 1
            ps = [p - start for p in kern.level_parents[li]]
            src = self.hs[self.hsel[lp]]
        else:
            ps, src = kern.level_parents[li], self.h
        runs = _consecutive(ps)
        if len(runs) <= _RUNS:
            for k0, k1 in runs:
                hp = src[:, ps[k0] : ps[k0] + k1 - k0]
                pieces.append((hp, al[:, k0:k1], dst[:, k0:k1]))
        else:
            hp = self.hbuf[:, : j - i]
            idx = torch.tensor(ps, dtype=torch.long, device=src.device)
            op(torch.index_select, src, 1, idx, out=hp)
            pieces.append((hp, al, dst))
        for hp, al_, dst_ in pieces:
            op(torch.add, hp, al_, out=dst_)
            dsts, xs, ys = [], [], []
            for p in range(K - 1):
                for c in range(3):
                    dsts.append(dst_[p + 1 :])
                    xs.append(hp[p, :, :, c, None, :])
                    ys.append(al_[: K - p - 1, :, None, c])
            if dsts:  # one call: the CPU kernel runs the list in order
                if cpu:
                    op(torch._foreach_addcmul_, dsts, xs, ys)
                else:
                    for args in zip(dsts, xs, ys):
                        op(Tensor.addcmul_, *args)

    # -- running -------------------------------------------------------------------------------

    def load(self, qb: Tensor, b0: int, r: int) -> None:
        """Samples ``b0:b0+r`` of ``qb`` (K+1, n, B) as the chunk's input ``q`` (a copy, or
        the gather into the moving frames' order, :attr:`q_gather`)."""
        src = qb[:, :, b0 : b0 + r]
        if self.q_gather is None:
            self.q[:, :, :r].copy_(src)
        else:
            torch.index_select(src, 1, self.q_gather, out=self.q[:, :, :r])

    def run_poses(self) -> None:
        """The forward into the buffers, with only coefficient 0 of the outputs (in ``own``)."""
        self.stamp += 1
        for ops, _, _, _, cops in self.stages:
            for f, args, kw in ops + cops:
                f(*args, **kw)  # type: ignore[operator]

    def back_plan(self) -> Any:
        """The (cached) :class:`~torch_hyper.pk._tree_grad._BackPlan` reading this plan."""
        if self._back is None:
            from ._tree_grad import _BackPlan

            self._back = _BackPlan(self._kern, self)
        return self._back

    def run(self, dest: Tensor | None = None, per_frame: Sequence[Tensor] | None = None) -> None:
        """Compute from ``self.q`` (K+1, n, b), copying each frame out when its level is done.

        Args:
            dest: (K+1, F, 4, 4, b) for all frames at once, or None.
            per_frame: F tensors (K+1, 4, 4, b), one per frame, or None.

        With neither, a ``keep=True`` plan leaves the results in ``self.own``.
        """
        self.stamp += 1
        pos = self.pos
        # by level into per-frame results: G = H T straight into the result (no copy of it)
        direct = self.by_level and per_frame is not None and bool(self.direct)
        for ops, gops, frames, src, cops in self.stages:
            for f, args, kw in ops:
                f(*args, **kw)  # type: ignore[operator]
            if not direct:
                for f, args, kw in cops + gops:
                    f(*args, **kw)  # type: ignore[operator]
            if not self.by_level or not frames:
                continue
            if per_frame is not None:
                self._write(per_frame, src, frames)
            elif dest is not None:
                for g0, g1 in _ranges(frames):
                    dest[:, g0:g1].copy_(src[:, pos[g0] : pos[g0] + g1 - g0])
        if not self.by_level:  # one stage: every frame at the end
            if per_frame is not None:
                for fr, d in enumerate(per_frame):
                    d.copy_(self.own[:, fr])
            elif dest is not None:
                dest.copy_(self.own)


#: most runs of consecutive parents a level's product takes as views (more: one gather)
_RUNS = 2


def _consecutive(ps: Sequence[int]) -> list[tuple[int, int]]:
    """Maximal ranges ``k0:k1`` of positions over which ``ps`` counts up by one."""
    out: list[tuple[int, int]] = []
    k0 = 0
    for k in range(1, len(ps) + 1):
        if k == len(ps) or ps[k] != ps[k - 1] + 1:
            out.append((k0, k))
            k0 = k
    return out


# (row, col) of (w x) -> (component of w, sign)
_SKEW = {
    (0, 1): (2, -1.0),
    (0, 2): (1, 1.0),
    (1, 0): (2, 1.0),
    (1, 2): (0, -1.0),
    (2, 0): (1, -1.0),
    (2, 1): (0, 1.0),
}


def _cross_ops(op: Callable[..., None], out: Tensor, a: Tensor, b: Tensor) -> None:
    """Record ``out = a x b`` over axis 1 of (n, 3, b) tensors."""
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        op(torch.mul, a[:, j], b[:, k], out=out[:, i])
        op(Tensor.addcmul_, out[:, i], a[:, k], b[:, j], value=-1.0)
