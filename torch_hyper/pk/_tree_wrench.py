"""Reverse mode of the frame-tree kernel read off its own outputs: no rerun of the forward.

The adjoint of :mod:`torch_hyper.pk._tree_grad` needs, per chunk, the products ``H`` of every
slot, which it gets by rerunning the forward. When the requested frames include the pk parent
frame of every moving frame (all frames, the default of ``forward_kinematics``), the outputs
themselves hold everything the adjoint needs, and the forward is not run again:

* frames fixed to an earlier frame of their anchor slot (and no joint's parent) are folded
  into it first: ``T^f2 = T^f1 C`` with the constant ``C = rel_f1^-1 rel_f2``, so
  ``G^f1 += G^f2 C^T`` and f2's output is neither copied nor given a series of its own (the
  iiwa 7's flange frame, 4 of the 29-frame benchmark tree's: its forward+backward at B = 1e4
  6-9 % faster, interleaved);
* each frame's wrench series straight from its full hyper pose ``T^f`` (the output) and its
  cotangent ``G^f`` (coefficients 0..K, top 3x4 rows):
  ``R^f_l = sum_(m>=l) G^f_m T^f_(m-l)^T``, ``tau^f_l = sum_(m>=l) sum_n T^f_(m-l),n x G^f_m,n``
  over the columns n, ``f^f_l = G^f_l[:, 3]`` (``T_b``'s bottom row is ``[0 0 0 delta_b0]``);
* the frames' wrenches summed into their anchor slots, then over subtrees (leaves first);
* every joint's hyper screw ``Sh_i = Ad_(T_p(e) S_i) (a_i, 0)`` (revolute) or ``(0, S_R a_i)``
  (prismatic) from the full hyper pose ``T_p`` of its parent frame (an output) and the joint's
  static offset ``S_i`` (``T_f = T_p S_i M_i(q_i)``): with ``[w | c](e) = T_p(e) [S_R a, S_t; 0,
  1]`` the axis direction and point series, ``Sh = (w, c x w)`` (series products);
* ``dL/dq_(i,c) = sum_(a=0..K-c) <W_(i,a+c), Sh_(i,a)>`` (see :mod:`._tree_grad`).

:class:`_OutputAdjoint` records it in the buffer style of the forward plan (buffers and a fixed
list of ops, replayed per chunk). Either the caller copies each chunk's outputs and cotangents of
all frames in (few samples; a narrow tree's sums and origin penalties), or, on many samples,
:meth:`_OutputAdjoint.run_frames` reads them frame by frame, in wide chunks, into one frame's
buffers that stay in cache for its wrench series and its joints' axes (the 29-frame tree at
B = 1e4, forward + backward against the all-frames route's: 0.72x under dense cotangents,
0.85x for a sum or a snap penalty; origin penalties' cotangents read as their one column).
Checked against autograd through the out-of-place twin ``TreeKernel.run`` and central
differences (tests/test_pk_tree.py, tests/test_pk_tree_grad.py).
"""

from __future__ import annotations

import threading
from typing import Any

import torch
from torch import Tensor

from .._reuse import PLAN_BYTES, storage_bytes, trim
from ._tree_pool import fuse

__all__ = ["output_adjoint", "outputs_suffice"]


#: ``False`` keeps every frame's own wrench series (no merging of frames that share an anchor
#: slot, step 0 of :class:`_OutputAdjoint`); for benchmarks and debugging only
MERGE_FRAMES = True


def outputs_suffice(kern: Any, frames: tuple[int, ...]) -> bool:
    """Whether ``frames`` include the parent frame of every moving frame of ``kern``."""
    have = set(frames)
    return kern.nm > 0 and all(p in have for p in kern.joint_parent_frame)


class _OutputAdjoint:
    """Buffers and op list of the adjoint from the outputs, for chunks of ``b`` lanes.

    Args:
        kern: the :class:`~torch_hyper.pk._tree.TreeKernel` (with a moving joint).
        order: K.
        b: lanes per chunk.
        frames: the frames of the forward (their parent frames included, see
            :func:`outputs_suffice`).

    Attributes:
        tt: (K+1, F, 4, 3, b) the frames' hyper poses, top rows, column by column
            (``tt[m, f, n, r] = T^f_m[r, n]``, filled by the caller): each column's three rows
            are contiguous, so the ops below run over rows of 3 b values.
        gout: (K+1, F, 4, 5, b) their cotangents, column by column, in rows 0..2 (filled by
            the caller; rows 3, 4 repeat rows 0, 1 after :meth:`run`: cyclic row shifts as
            views).
        gq: (K+1, n, b) gradient of the joint coefficients (after :meth:`run`).
    """

    #: bytes of its own buffers (:func:`torch_hyper._reuse.storage_bytes`), for its cache
    nbytes: int = 0

    def __init__(
        self,
        kern: Any,
        order: int,
        b: int,
        frames: tuple[int, ...],
        lane_constant: bool = False,
        frame_wise: bool = False,
    ) -> None:
        dt, dev = kern.dtype, kern.device
        K, nm, nfr = order, kern.nm, len(frames)
        ops: list[tuple[object, tuple[object, ...], dict[str, object]]] = []

        def op(f: object, *args: object, **kw: object) -> None:
            ops.append((f, args, kw))

        def buf(*shape: int) -> Tensor:
            return torch.zeros(shape, dtype=dt, device=dev)

        # 0. frames that share their anchor slot with an earlier frame and are no joint's
        # parent frame are merged into that one: T^f2 = T^f1 C with C = rel_f1^-1 rel_f2
        # constant, so f2's cotangent folds into f1's (G^f1 += G^f2 C^T) and f2 needs neither
        # its output copied nor a wrench series of its own. They go last inside (``at``).
        raw = [kern.frame_anchor_slot[f] for f in frames]
        pos: dict[int, int] = {}
        for k, f in enumerate(frames):
            pos.setdefault(f, k)
        parents = {pos[p] for p in kern.joint_parent_frame}
        head: dict[int, int] = {}  # slot -> its first frame position
        merged: list[tuple[int, int]] = []  # (position, representative position)
        for k, a in enumerate(raw):
            if a == 0:
                continue
            if a in head and k not in parents and MERGE_FRAMES:
                merged.append((k, head[a]))
            else:
                head.setdefault(a, k)
        gone = {k for k, _ in merged}
        kept = [k for k in range(nfr) if k not in gone]
        reps = sorted({k1 for _, k1 in merged})
        nk = len(kept)
        # inside: the kept frames (their folded cotangents), the merged ones, then the
        # representatives' own cotangents as written (so that the fold is a set, not an add)
        inner = {k: j for j, k in enumerate(kept)}
        #: where the caller writes each frame position's cotangent (an entry of ``gout``)
        self.g_at = [0] * nfr
        for j, k in enumerate(kept):
            self.g_at[k] = j
        for i, (k, _) in enumerate(merged):
            self.g_at[k] = nk + i
        for i, k in enumerate(reps):
            self.g_at[k] = nk + len(merged) + i
        #: the frame positions whose outputs the caller copies into ``tt``, in its order
        self.needs_output = kept
        self.frame_wise = frame_wise
        if frame_wise:
            # one frame at a time (see :meth:`run_frames`): its output and folded cotangent
            self.tt = tt = buf(K + 1, 1, 4, 3, b)
            self.gout = g = buf(K + 1, 1, 4, 5, 1 if lane_constant else b)
        else:
            self.tt = tt = buf(K + 1, nk, 4, 3, b)
            # cotangents the same in every sample (a sum's): one lane, broadcast by the ops
            lanes = 1 if lane_constant else b
            self.gout = g = buf(K + 1, nk + len(merged) + len(reps), 4, 5, lanes)
        self.gq = buf(K + 1, kern.n_joints, b)
        identity_joints = bool(torch.equal(kern.joint_of.cpu(), torch.arange(kern.n_joints)))
        gqm = self.gq if identity_joints else buf(K + 1, nm, b)
        self.prep: list[tuple[Any, tuple[object, ...], dict[str, object]]] = []
        self._prep_j: dict[int, list[tuple[Any, tuple[object, ...], dict[str, object]]]] = {}
        if not frame_wise:
            for k1 in reps:
                self.prep.append(
                    (Tensor.copy_, (g[:, inner[k1], :, :3], g[:, self.g_at[k1], :, :3]), {})
                )
        eye = torch.eye(4, dtype=dt, device=dev)
        #: frame-wise: per kept position, the merged positions folded into it and their C
        self.folds: dict[int, list[tuple[int, Tensor]]] = {}
        for k2, k1 in merged:
            rel1, rel2 = eye.clone(), eye.clone()
            rel1[:3] = kern.frame_rel[frames[k1]]
            rel2[:3] = kern.frame_rel[frames[k2]]
            c = torch.linalg.solve(rel1, rel2)  # rel_f1^-1 rel_f2
            self.folds.setdefault(k1, []).append((k2, c))
            if frame_wise:
                continue
            dst, src = g[:, inner[k1], :, :3], g[:, self.g_at[k2]]
            for col in range(4):  # G^f1[:, n] += sum_col G^f2[:, col] C[n, col]
                self.prep.append(
                    (Tensor.addcmul_, (dst, src[:, col, None, :3], c[:, col, None, None]), {})
                )
        positions = kept
        frames = tuple(frames[k] for k in kept)
        nfr = nk
        # 1. every frame's wrench series (frames without a moving ancestor left out where they
        # lie outside a range of the others). Rows of ``wf``: tau in the cyclic order (tau_2,
        # tau_0, tau_1), two rows of partial sums (tau_2, tau_0), then f; tau += t_n x g_n is
        # tau_(r-1) += t_r g_(r+1), tau_(r+1) -= t_r g_(r+2) (all of one sign, then the other:
        # each run is one fused call)
        anchors = [kern.frame_anchor_slot[f] for f in frames]
        moved = [k for k in range(nfr) if anchors[k] != 0]
        lo, hi = (moved[0], moved[-1] + 1) if moved else (0, 0)
        if hi - lo != len(moved):
            lo, hi = 0, nfr
        gm, tm = g[:, lo:hi], tt[:, lo:hi]
        # one frame more than the moved ones: a zero wrench for the slots without a frame
        nw = hi - lo
        wf = buf(K + 1, nw + 1, 8, b)
        x = wf[:, :nw, :5]
        zero = torch.zeros((), dtype=dt, device=dev)
        #: frame-wise, per kept position: its wrench series from its cotangent (cyclic rows,
        #: step 1), the zeroing of that series (no cotangent), its joints' axes (a parent)
        self.wrench_ops: dict[int, list[tuple[Any, tuple[object, ...], dict[str, object]]]] = {}
        self.zero_ops: dict[int, list[tuple[Any, tuple[object, ...], dict[str, object]]]] = {}
        self.axis_ops: dict[int, list[tuple[Any, tuple[object, ...], dict[str, object]]]] = {}
        self._wf_at: dict[int, slice] = {}
        self._wf, self._zero = wf, zero
        #: frame-wise, per coefficient j: each position's wrench ops for cotangents zero but in
        #: coefficient j's translation column (origin penalties'), made on first use
        self._wrench_j: dict[int, dict[int, list[Any]]] = {}
        if frame_wise:
            for k in range(lo, hi):
                if anchors[k] == 0:
                    continue
                own: list[tuple[Any, tuple[object, ...], dict[str, object]]] = []
                own.append((Tensor.copy_, (g[:, :, :, 3:], g[:, :, :, :2]), {}))
                at = slice(k - lo, k - lo + 1)
                _step1_ops(own.append, tt, g, wf[:, at, :5], wf[:, at, 5:], K, zero)
                self.wrench_ops[positions[k]] = own
                self.zero_ops[positions[k]] = [(Tensor.zero_, (wf[:, at],), {})]
                self._wf_at[positions[k]] = at
        else:
            # the cyclic rows 3, 4 of the cotangents (after the folds): per chunk, or once for
            # cotangents that are the same for every chunk (see :meth:`run`)
            self.prep.append((Tensor.copy_, (gm[:, :, :, 3:], gm[:, :, :, :2]), {}))
            _step1_ops(lambda o: ops.append(o), tm, gm, x, wf[:, :nw, 5:], K, zero)
        n1 = len(ops)  # the end of step 1 (see :meth:`_ops_at`)
        self._step1 = (x, tm, gm, wf, nw, zero)
        # 2. into the anchor slots (runs of consecutive anchors as views; slot 0, the root,
        # is never read), then the partial sums folded in and the subtree sums from the leaves
        wr = buf(K + 1, nm + 1, 8, b)
        # every slot's first frame gathered in one call (slot 0, the root, never read, and slots
        # without a frame get the zero wrench ``wf[:, nw]``), later frames of a slot added
        first_of = [nw] * (nm + 1)
        extra: list[tuple[int, int]] = []
        for k in range(lo, hi):
            a = anchors[k]
            if a == 0:
                continue
            if first_of[a] == nw:
                first_of[a] = k - lo
            else:
                extra.append((a, k - lo))
        op(torch.index_select, wf, 1, torch.tensor(first_of, dtype=torch.long, device=dev), out=wr)
        for a, k in extra:
            op(Tensor.add_, wr[:, a], wf[:, k])
        op(Tensor.add_, wr[:, :, :2], wr[:, :, 3:5])
        subtree_sums(op, kern, wr, buf)
        wj = wr[:, 1:]  # (K+1, nm, 8, b): the wrench below each joint
        # 3. hyper screws from the parent frames' hyper poses (never merged: kept in ``tt``)
        pos = {}
        for k, f in enumerate(frames):
            pos.setdefault(f, k)
        pp = [pos[p] for p in kern.joint_parent_frame]
        wc = buf(K + 1, nm, 2, 3, b)  # direction and point series [w | c] = T_p [S_R a, S_t; 0 1]
        vec = kern.vec_parent[None, :, :, :, None, None]  # (1, nm, 4, 2, 1, 1)
        if frame_wise:  # each parent frame's joints while its output is in ``tt``
            i = 0
            while i < nm:
                i1 = i + 1
                while i1 < nm and pp[i1] == pp[i]:
                    i1 += 1
                own = self.axis_ops.setdefault(positions[pp[i]], [])
                _axis_ops(own.append, tt, vec[:, i:i1], wc[:, i:i1])
                i = i1
        else:
            if pp == list(range(pp[0], pp[0] + nm)):
                tp = tt[:, pp[0] : pp[0] + nm]
            else:
                tp = buf(K + 1, nm, 4, 3, b)
                index = torch.tensor(pp, dtype=torch.long, device=dev)
                op(torch.index_select, tt, 1, index, out=tp)
            _axis_ops(lambda o: ops.append(o), tp, vec, wc)
        w, cp = wc[:, :, 0], wc[:, :, 1]  # (K+1, nm, 3, b)
        vh = buf(K + 1, nm, 3, b)  # revolute: v = c x w, as series
        if kern.any_rev:
            for sign in (1.0, -1.0):
                for lag in range(K + 1):  # vh_a += c_lag x w_(a-lag)
                    for i in range(3):
                        j, k = (i + 1) % 3, (i + 2) % 3
                        if sign < 0:
                            j, k = k, j
                        if sign > 0 and lag == 0:  # the first term of each row: no zeroing
                            op(torch.mul, cp[None, 0, :, j], w[:, :, k], out=vh[:, :, i])
                            continue
                        op(
                            Tensor.addcmul_,
                            vh[lag:, :, i],
                            cp[None, lag, :, j],
                            w[: K + 1 - lag, :, k],
                            value=sign,
                        )
        wh: Tensor | None = w
        if not kern.all_rev:  # prismatic screws (0, w(e)): the raw direction goes into v
            revm = kern.rev.to(dt)[:, None, None]
            if kern.any_rev:
                op(Tensor.mul_, vh, revm)
                op(Tensor.addcmul_, vh, w, 1.0 - revm)
                wh = buf(K + 1, nm, 3, b)
                op(torch.mul, w, revm, out=wh)
            else:
                vh, wh = w, None
        # 4. pairing: (row of wr, component of w or v)
        pairs = [(5, 0), (6, 1), (7, 2)]
        if wh is not None:
            pairs = [(0, 2), (1, 0), (2, 1)] + pairs
        first = True
        for a in range(K + 1):
            for r, c in pairs:
                src = (vh if r >= 5 else wh)[None, a, :, c]  # type: ignore[index]
                if first:
                    op(torch.mul, wj[:, :, r], src, out=gqm)
                    first = False
                else:
                    op(Tensor.addcmul_, gqm[: K + 1 - a], wj[a:, :, r], src)
        if not identity_joints:
            op(Tensor.zero_, self.gq)
            op(Tensor.index_add_, self.gq, 1, kern.joint_of, gqm)
        self.ops = fuse(ops)
        self._rest = ops[n1:]
        for table in (self.wrench_ops, self.axis_ops):
            for k in table:
                table[k] = fuse(table[k])
        #: frame-wise: every kept position with work of its own, in the order it is run
        self.frame_order = sorted(set(self.wrench_ops) | set(self.axis_ops))
        self._ops_j: dict[int, list[tuple[Any, tuple[object, ...], dict[str, object]]]] = {}

    def run(self, prep: bool = True, j: int | None = None) -> None:
        """``gq`` from ``tt`` and ``gout`` (rows 0..2).

        Args:
            prep: fill rows 3, 4 of ``gout`` first (False: they hold this chunk's already, the
                caller ran :meth:`prepare` after writing cotangents the same for every chunk).
            j: the cotangents are zero but in coefficient j (origin penalties of one order):
                step 1 forms only the terms that can be nonzero (:meth:`_ops_at`).
        """
        ops = self.ops if j is None else self._ops_at(j)
        for f, args, kw in (self.prep + ops) if prep else ops:
            f(*args, **kw)  # type: ignore[operator]

    def run_frames(
        self,
        outputs: list[Tensor],
        cotangents: list[Tensor | None],
        b0: int,
        r: int,
        j: int | None = None,
    ) -> None:
        """Frame-wise (``frame_wise=True``): ``gq`` of lanes ``b0:b0 + r`` read off the
        frames' results and cotangents where they lie, one frame at a time.

        Each frame's output and cotangent (with those of the frames merged into it) are copied
        into one frame's buffers, which stay in cache for its wrench series and its joints'
        axes; the all-frames buffers of the other mode, many chunks of them, do not (29-frame
        tree, B = 1e4, dense cotangents: see ``_FRAME_WISE_LANES`` in ._tree_grad).

        Args:
            outputs: per frame position, (K+1, 4, 3, L) its result's top rows column by column
                (``blocks[f][:, :3].transpose(1, 2)``), L >= b0 + r.
            cotangents: per frame position, (K+1, 4, 3, B) its cotangent column by column, or
                None (zero); with ``j``, (3, B) the translation column of its coefficient j.
            b0, r: the lanes (r <= the chunk's lanes).
            j: the cotangents are zero but in coefficient j's translation column (origin
                penalties of one order): step 1 forms only the terms that can be nonzero.
        """
        if j is None:
            # cotangents the same for every sample (a sum's): one lane, broadcast by the ops
            w = 1 if self.gout.shape[-1] == 1 else r
            g1 = self.gout[:, 0, :, :3, :w]
            series_of = self.wrench_ops

            def load(k: int) -> None:  # the frame's cotangent, with those folded into it
                own = cotangents[k]
                if own is None:
                    g1.zero_()
                else:
                    g1.copy_(own[..., b0 : b0 + w])
                for k2, c in self.folds.get(k, ()):
                    src = cotangents[k2]
                    if src is not None:  # G^f1[:, n] += sum_col G^f2[:, col] C[n, col]
                        src = src[..., b0 : b0 + w]
                        for col in range(4):
                            g1.addcmul_(src[:, col, None], c[:, col, None, None])

        else:
            series_of = self._column_ops(j)
            gj = self.gout[j, 0, :, :3, :r]  # (4, 3, r): coefficient j, column by column
            self.gout.zero_()  # every other coefficient stays zero

            def load(k: int) -> None:  # the translation column, and those folded into it
                gj.zero_()
                own = cotangents[k]
                if own is not None:
                    gj[3].copy_(own[:, b0 : b0 + r])
                for k2, c in self.folds.get(k, ()):
                    src = cotangents[k2]
                    if src is not None:  # G^f1[:, n] += G^f2[:, 3] C[n, 3]
                        gj.addcmul_(src[None, :, b0 : b0 + r], c[:, 3, None, None])

        t1 = self.tt[:, 0, :, :, :r]
        for k in self.frame_order:
            axes = self.axis_ops.get(k, [])
            series = series_of.get(k)
            folded = (cotangents[k2] for k2, _ in self.folds.get(k, ()))
            wanted = series is not None and any(c is not None for c in (cotangents[k], *folded))
            if wanted or axes:
                t1.copy_(outputs[k][..., b0 : b0 + r])
            if wanted:
                load(k)
            first = series if wanted and series is not None else self.zero_ops.get(k, [])
            for f, args, kw in [*first, *axes]:
                f(*args, **kw)  # type: ignore[operator]
        for f, args, kw in self.ops:
            f(*args, **kw)  # type: ignore[operator]

    def _column_ops(self, j: int) -> dict[int, list[Any]]:
        """Per position, the wrench ops for cotangents zero but in coefficient j (made once)."""
        ops_j = self._wrench_j.get(j)
        if ops_j is None:
            ops_j = self._wrench_j[j] = {}
            gj = self.gout[j : j + 1]
            for k, at in self._wf_at.items():
                seq: list[Any] = [(Tensor.copy_, (gj[:, :, :, 3:], gj[:, :, :, :2]), {})]
                wf = self._wf[:, at]
                _step1_at_ops(
                    seq.append, self.tt, self.gout, wf[:, :, :5], wf[:, :, 5:], j, self._zero
                )
                ops_j[k] = fuse(seq)
        return ops_j

    def _ops_at(self, j: int) -> list[tuple[Any, tuple[object, ...], dict[str, object]]]:
        """The op list for cotangents zero but in coefficient j: ``R_l = G_j T_(j-l)^T`` has one
        term for l <= j and none above, so step 1 writes each coefficient l <= j from one lag
        (a third of its work at order 4, j = 4) and zeroes those above; the rest as in
        :attr:`ops`."""
        got = self._ops_j.get(j)
        if got is not None:
            return got
        x, tm, gm, wf, nw, zero = self._step1
        ops: list[tuple[Any, tuple[object, ...], dict[str, object]]] = []
        _step1_at_ops(ops.append, tm, gm, x, wf[:, :nw, 5:], j, zero)
        got = self._ops_j[j] = fuse(ops + self._rest)
        return got

    def prepare(self, j: int | None = None) -> None:
        """Rows 3, 4 of ``gout`` from rows 0, 1, after the folds (what :meth:`run` does first).

        Args:
            j: coefficient j alone (the others as the last full preparation left them: for
                cotangents that change from chunk to chunk in that coefficient only, an origin
                penalty's).
        """
        for f, args, kw in self.prep if j is None else self._prep_at(j):
            f(*args, **kw)  # type: ignore[operator]

    def _prep_at(self, j: int) -> list[tuple[Any, tuple[object, ...], dict[str, object]]]:
        """The preparation restricted to coefficient j: every op of it reads and writes
        ``gout`` coefficient by coefficient (its other operands are constants)."""
        got = self._prep_j.get(j)
        if got is None:
            base = self.gout.untyped_storage().data_ptr()

            def cut(a: object) -> object:
                if isinstance(a, Tensor) and a.untyped_storage().data_ptr() == base:
                    return a[j : j + 1]
                return a

            got = [(f, tuple(cut(a) for a in args), kw) for f, args, kw in self.prep]
            self._prep_j[j] = got
        return got


def _step1_ops(
    add: Any, tm: Tensor, gm: Tensor, x: Tensor, f_rows: Tensor, order: int, zero: Tensor
) -> None:
    """Record step 1 of :class:`_OutputAdjoint`: the frames' wrench series ``x`` (rows tau_2,
    tau_0, tau_1, then two rows of partial sums) and ``f_rows`` (f) from their hyper poses
    ``tm`` (K+1, F, 4, 3, b) and cotangents ``gm`` (K+1, F, 4, 5, b, cyclic rows 3, 4 set).

    ``tau += t_n x g_n`` is ``tau_(r-1) += t_r g_(r+1)``, ``tau_(r+1) -= t_r g_(r+2)`` (all of one
    sign, then the other: each run is one fused call). ``add(op)`` records ``(f, args, kw)``.
    """
    K = order
    # the first term of rows 0..2 by mul, of rows 3, 4 from a zero scalar (no zeroing)
    add((torch.mul, (tm[None, 0, :, 0], gm[:, :, 0, 1:4]), {"out": x[:, :, 0:3]}))
    t1 = tm[None, 0, :, 0, 1:3]  # rows 1, 2 of column 0: the second pass's rows 3, 4
    add((torch.addcmul, (zero, t1, gm[:, :, 0, 3:5]), {"value": -1.0, "out": x[:, :, 3:5]}))
    for x0, g0, sign in ((0, 1, 1.0), (2, 2, -1.0)):
        for lag in range(K + 1):
            for n in range(4):
                if lag == 0 and n == 0:
                    if sign < 0:  # row 2 gains it; rows 3, 4 were formed above
                        t0 = tm[None, 0, :, 0, 0]
                        add((Tensor.addcmul_, (x[:, :, 2], t0, gm[:, :, 0, 2]), {"value": sign}))
                    continue
                dst, src = x[: K + 1 - lag, :, x0 : x0 + 3], gm[lag:, :, n, g0 : g0 + 3]
                add((Tensor.addcmul_, (dst, tm[None, lag, :, n], src), {"value": sign}))
    add((Tensor.copy_, (f_rows, gm[:, :, 3, :3]), {}))


def _axis_ops(add: Any, tp: Tensor, vec: Tensor, wc: Tensor) -> None:
    """Record ``wc = T_p [S_R a, S_t; 0 1]`` (the joints' direction and point series, (K+1, m,
    2, 3, b)) from their parent frames' hyper poses ``tp`` (K+1, m or 1, 4, 3, b) and the
    constants ``vec`` (1, m, 4, 2, 1, 1)."""
    add((torch.mul, (tp[:, :, None, 0], vec[:, :, 0]), {"out": wc}))
    for n in range(1, 4):
        add((Tensor.addcmul_, (wc, tp[:, :, None, n], vec[:, :, n]), {}))


def _step1_at_ops(
    add: Any, tm: Tensor, gm: Tensor, x: Tensor, f_rows: Tensor, j: int, zero: Tensor
) -> None:
    """Record step 1 for cotangents zero but in coefficient j (see
    :meth:`_OutputAdjoint._ops_at`); arguments as :func:`_step1_ops`."""
    if j + 1 < x.shape[0]:
        add((Tensor.zero_, (x[j + 1 :],), {}))
    gj = gm[j : j + 1]
    for lag in range(j + 1):  # coefficient l = j - lag: its first terms (as in step 1)
        xl, tl = x[j - lag : j - lag + 1], tm[None, lag]
        add((torch.mul, (tl[:, :, 0], gj[:, :, 0, 1:4]), {"out": xl[:, :, 0:3]}))
        first = (zero, tl[:, :, 0, 1:3], gj[:, :, 0, 3:5])
        add((torch.addcmul, first, {"value": -1.0, "out": xl[:, :, 3:5]}))
    for x0, g0, sign in ((0, 1, 1.0), (2, 2, -1.0)):
        for lag in range(j + 1):
            xl, tl = x[j - lag : j - lag + 1], tm[None, lag]
            if sign < 0:
                row2 = (xl[:, :, 2], tl[:, :, 0, 0], gj[:, :, 0, 2])
                add((Tensor.addcmul_, row2, {"value": sign}))
            for n in range(1, 4):
                args = (xl[:, :, x0 : x0 + 3], tl[:, :, n], gj[:, :, n, g0 : g0 + 3])
                add((Tensor.addcmul_, args, {"value": sign}))
    add((Tensor.copy_, (f_rows, gm[:, :, 3, :3]), {}))


def output_adjoint(
    kern: Any, order: int, b: int, frames: tuple[int, ...], **modes: bool
) -> _OutputAdjoint:
    """The cached :class:`_OutputAdjoint` of (order, lanes, frames, ``modes``: its keyword
    flags ``lane_constant``, the cotangents the same in every sample, ``gout`` of one lane, and
    ``frame_wise``, see :meth:`_OutputAdjoint.run_frames`) in this thread (a few kept)."""
    cache = kern._out_adjoints
    on = tuple(sorted(name for name, flag in modes.items() if flag))
    key = (order, b, frames, on, threading.get_ident())
    adj = cache.pop(key, None)
    if adj is None:
        adj = _OutputAdjoint(kern, order, b, frames, **modes)
        adj.nbytes = storage_bytes(adj)
    cache[key] = adj  # most recent last
    trim(cache, 4, PLAN_BYTES)
    return adj


def subtree_sums(op: Any, kern: Any, wr: Tensor, buf: Any) -> None:
    """Record the subtree sums of per-joint wrench series ``wr`` (K+1, 1 + nm, C, b), in place.

    Level by level from the leaves, each joint's entry gains those of its children (entry 0 is
    the root: the first level's parent, not needed). ``op(f, *args)`` records a call, ``buf``
    makes a scratch buffer of a shape (for index_add_, which refuses a source inside its
    destination).
    """
    widest = max(j - i for i, j, _ in kern.levels)
    wtmp = None
    for i, j, sel in reversed(kern.levels[1:]):
        if isinstance(sel, slice):
            op(Tensor.add_, wr[:, sel], wr[:, i + 1 : j + 1])
        else:
            if wtmp is None:
                wtmp = buf(wr.shape[0], widest, *wr.shape[2:])
            src = wtmp[:, : j - i]
            op(Tensor.copy_, src, wr[:, i + 1 : j + 1])
            op(Tensor.index_add_, wr, 1, sel, src)
