"""Preallocated plan of the frame-tree kernel: buffers, views and a fixed op list per chunk.

See :mod:`torch_hyper.pk._tree` for the algorithm (Theorem 2, eq. (48), along pk's frame tree,
level by level); :meth:`torch_hyper.pk._tree.TreeKernel.run` is the out-of-place twin.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, cast

import torch
from torch import Tensor

__all__ = ["_Plan"]

Op = tuple[object, tuple[object, ...], dict[str, object]]


class _Plan:
    """Preallocated buffers and a prebuilt op list for one chunk of ``b`` samples (no autograd).

    Eager torch costs about a microsecond per view and per op, as much as a multiply-add over a
    whole chunk, so every buffer and every view is made once here and :meth:`run` replays a
    fixed list of ``out=``/in-place calls (the serial kernel's design). Differentiable inputs
    take :meth:`TreeKernel.run` instead, the out-of-place twin.
    """

    def __init__(self, kern: Any, order: int, b: int, frames: tuple[int, ...]) -> None:
        dt, dev = kern.dtype, kern.device
        nm, K = kern.nm, order
        self.order, self.b = order, b
        ops: list[tuple[object, tuple[object, ...], dict[str, object]]] = []
        self.ops = ops

        def op(f: object, *args: object, **kw: object) -> None:
            ops.append((f, args, kw))

        def buf(*shape: int) -> Tensor:
            return torch.zeros(shape, dtype=dt, device=dev)

        self.q = buf(K + 1, kern.n_joints, b)
        self.saved: dict[str, Tensor] = {}
        self.own: Tensor | None = None
        self.own_ops: list[tuple[object, tuple[object, ...], dict[str, object]]] = []
        self.pose_ops: list[tuple[object, tuple[object, ...], dict[str, object]]] = []
        #: counts the runs: the backward knows whether the buffers still hold its chunk
        self.stamp = 0
        self._kern = kern
        self._back: Any = None
        nfr = len(frames)
        self.rel = kern.frame_rel[list(frames)][..., None]  # (F, 3, 4, 1)
        # runs of frames with consecutive anchor slots (and equal rel-is-identity flags)
        anchors = [kern.frame_anchor_slot[f] for f in frames]
        eyes = [kern.frame_rel_is_eye[f] for f in frames]
        self.anchors = anchors
        self.rel_eye = eyes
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
        self.single_runs = [(f, f + 1, anchors[f]) for f in range(nfr)]
        self.t = buf(1, 3, 4, b)
        self.h = buf(K, 1, 3, 4, b)
        if nm == 0:
            return
        if bool(torch.equal(kern.joint_of.cpu(), torch.arange(kern.n_joints))):
            qm = self.q
        else:
            qm = buf(K + 1, nm, b)
            op(torch.index_select, self.q, 1, kern.joint_of, out=qm)
        q0 = qm[0]
        revm = kern.rev.to(dt)
        prism = 1.0 - revm
        # A: local factors x_f = C + sin q X1 + (1 - cos q) X2 + q X3, all moving frames
        x = buf(nm, 3, 4, b)
        op(Tensor.copy_, x, kern.x0[..., None])
        if kern.any_rev:
            sin0, omc0 = buf(nm, b), buf(nm, b)
            op(torch.sin, q0, out=sin0)
            op(torch.cos, q0, out=omc0)
            op(Tensor.neg_, omc0)
            op(Tensor.add_, omc0, 1.0)
            op(Tensor.addcmul_, x, kern.x1[..., None], sin0[:, None, None, :])
            op(Tensor.addcmul_, x, kern.x2[..., None], omc0[:, None, None, :])
        if not kern.all_rev:
            op(Tensor.addcmul_, x, kern.x3[..., None], q0[:, None, None, :])
        # B: poses level by level, T[slot] (slot 0: identity); tp[i]: parent pose of joint i
        t = buf(nm + 1, 3, 4, b)
        t[0] = kern.base[:, :, None]
        slots: list[int] = []
        for _, _, sel in kern.levels:
            slots += list(range(sel.start, sel.stop)) if isinstance(sel, slice) else sel.tolist()
        tp_view = slots == list(range(nm))
        tp_all = t[:nm] if tp_view else buf(nm, 3, 4, b)
        for i, j, sel in kern.levels:
            dst, tp, xl = t[i + 1 : j + 1], tp_all[i:j], x[i:j]
            if not tp_view:
                if isinstance(sel, slice):
                    op(Tensor.copy_, tp, t[sel])
                else:
                    op(torch.index_select, t, 0, sel, out=tp)
            op(torch.mul, tp[:, :, 0, None, :], xl[:, None, 0], out=dst)
            op(Tensor.addcmul_, dst, tp[:, :, 1, None, :], xl[:, None, 1])
            op(Tensor.addcmul_, dst, tp[:, :, 2, None, :], xl[:, None, 2])
            op(Tensor.add_, dst[:, :, 3], tp[:, :, 3])
        self.t = t
        self.saved = dict(qm=qm, x=x, tp=tp_all, t=t)
        if K == 0:
            return
        self.h = buf(K, nm + 1, 3, 4, b)
        # C: current screws [J | J^2]: direction w, axis point c, moment v = c x w (eq. (50))
        vec = kern.vec
        wc, jj = buf(nm, 3, 2, b), buf(nm, 3, 8, b)
        op(torch.mul, tp_all[:, :, 0, None, :], vec[:, None, 0, :, None], out=wc)
        for c in range(1, 4):
            op(Tensor.addcmul_, wc, tp_all[:, :, c, None, :], vec[:, None, c, :, None])
        w, cp, v = wc[:, :, 0], wc[:, :, 1], jj[:, :, 3]
        _cross_ops(op, v, cp, w)
        if not kern.all_rev:
            # prismatic screw (0, w): J = [0 | w], J^2 = 0
            op(Tensor.mul_, v, revm[:, None, None])
            op(Tensor.addcmul_, v, w, prism[:, None, None])
            op(Tensor.mul_, w, revm[:, None, None])
        for (r, c), (k, sign) in _SKEW.items():
            op(torch.mul, w[:, k], sign, out=jj[:, r, c])
        ww = jj[:, :, 4:7]
        op(torch.mul, w[:, :, None, :], w[:, None, :, :], out=ww)
        op(Tensor.sub_, torch.diagonal(ww, dim1=1, dim2=2), 1.0)
        if not kern.all_rev:
            op(Tensor.mul_, ww, revm[:, None, None, None])
        _cross_ops(op, jj[:, :, 7], w, v)
        # D: series of sin(dq) and 1 - cos(dq) (eq. (31)); prismatic: dq and 0
        xq = qm[1:]
        s, d = buf(K, nm, b), buf(K, nm, b)
        for m in range(1, K + 1):
            op(Tensor.copy_, s[m - 1], xq[m - 1])
            for i in range(1, m - 1):
                op(Tensor.addcmul_, s[m - 1], xq[i - 1], d[m - i - 1], value=-i / m)
            if m >= 2:
                op(torch.mul, xq[0], s[m - 2], out=d[m - 1])
                op(Tensor.mul_, d[m - 1], 1.0 / m)
                for i in range(2, m):
                    op(Tensor.addcmul_, d[m - 1], xq[i - 1], s[m - i - 1], value=i / m)
        if not kern.all_rev:
            op(Tensor.mul_, s, revm[:, None])
            op(Tensor.addcmul_, s, xq, prism[:, None])
        # E: A = s J + d J^2, then H_f = H_p (I + A_f) level by level (eq. (48)): coefficient
        # m gains A_m + H_m + sum_(p=1..m-1) H_p A_(m-p); H's bottom rows are zero
        a, h = buf(K, nm, 3, 4, b), self.h
        op(torch.mul, s[:, :, None, None, :], jj[None, :, :, :4], out=a)
        if K > 1:
            op(Tensor.addcmul_, a, d[:, :, None, None, :], jj[None, :, :, 4:])
        widest = max(j - i for i, j, _ in kern.levels)
        hbuf = (
            buf(K, widest, 3, 4, b)
            if any(not isinstance(sel, slice) for _, _, sel in kern.levels)
            else None
        )
        for i, j, sel in kern.levels:
            if isinstance(sel, slice):
                hp = h[:, sel]
            else:
                hp = cast(Tensor, hbuf)[:, : j - i]
                op(torch.index_select, h, 1, sel, out=hp)
            dst, al = h[:, i + 1 : j + 1], a[:, i:j]
            op(torch.add, hp, al, out=dst)
            for p in range(K - 1):
                for c in range(3):
                    op(
                        Tensor.addcmul_,
                        dst[p + 1 :],
                        hp[p, :, :, c, None, :],
                        al[: K - p - 1, :, None, c],
                    )
        # what the hand-derived backward (_tree_grad) reads, as views of the buffers
        self.saved = dict(
            qm=qm,
            x=x,
            tp=tp_all,
            t=t,
            h=h,
            w=w,
            c=cp,
            v=v,
            jm=jj[:, :, :4],
            j2=jj[:, :, 4:],
            s=s,
            d=d,
            a=a,
        )

    def output_ops(
        self, dests: Sequence[Tensor], poses_only: bool = False
    ) -> list[tuple[object, tuple[object, ...], dict[str, object]]]:
        """Ops writing the frames' hyper transforms into ``dests``.

        ``dests`` is either one (K+1, F, 3, 4, b) tensor (all frames) or F tensors
        (K+1, 1, 3, 4, b), one per frame.

        Coefficient 0 is the pose ``T_f = T_anchor rel_f``, coefficient j >= 1 is
        ``G_j = H_j[anchor] T_f`` (``g~ = h g``, eq. (39)). Frames whose anchors are consecutive
        slots are handled together through views (no gather); frames without a moving ancestor
        get their constant pose and zero derivatives. ``poses_only``: coefficient 0 only (what
        the backward reads when it recomputes a chunk).
        """
        ops: list[tuple[object, tuple[object, ...], dict[str, object]]] = []

        def op(f: object, *args: object, **kw: object) -> None:
            ops.append((f, args, kw))

        K = 0 if poses_only else self.order
        single = len(dests) > 1 or self.rel.shape[0] == 1
        for f0, f1, s0 in self.single_runs if single else self.runs:
            dest = dests[f0] if single else dests[0][:, f0:f1]
            pose, rel = dest[0], self.rel[f0:f1]
            if s0 == 0:
                op(Tensor.copy_, pose, rel)
                if K:
                    op(Tensor.zero_, dest[1:])
                continue
            tf = self.t[s0 : s0 + f1 - f0]
            if self.rel_eye[f0]:
                op(Tensor.copy_, pose, tf)
            else:
                op(torch.mul, tf[:, :, 0, None, :], rel[:, None, 0], out=pose)
                op(Tensor.addcmul_, pose, tf[:, :, 1, None, :], rel[:, None, 1])
                op(Tensor.addcmul_, pose, tf[:, :, 2, None, :], rel[:, None, 2])
                op(Tensor.add_, pose[:, :, 3], tf[:, :, 3])
            if K == 0:
                continue
            hf, g = self.h[:, s0 : s0 + f1 - f0], dest[1:]
            op(torch.mul, hf[:, :, :, 0, None, :], pose[None, :, None, 0], out=g)
            op(Tensor.addcmul_, g, hf[:, :, :, 1, None, :], pose[None, :, None, 1])
            op(Tensor.addcmul_, g, hf[:, :, :, 2, None, :], pose[None, :, None, 2])
            op(Tensor.add_, g[:, :, :, 3], hf[:, :, :, 3])
        return ops

    def _ensure_own(self) -> None:
        if self.own is None:
            self.own = self.q.new_zeros((self.order + 1, self.rel.shape[0], 3, 4, self.b))
            self.own_ops = self.output_ops([self.own])
            self.pose_ops = self.output_ops([self.own], poses_only=True)

    def run_poses(self) -> None:
        """The forward into the buffers, with only coefficient 0 of the outputs (in ``own``)."""
        self._ensure_own()
        self.stamp += 1
        for f, args, kw in self.ops + self.pose_ops:
            f(*args, **kw)  # type: ignore[operator]

    def back_plan(self) -> Any:
        """The (cached) :class:`~torch_hyper.pk._tree_grad._BackPlan` reading this plan."""
        if self._back is None:
            from ._tree_grad import _BackPlan

            self._ensure_own()
            self._back = _BackPlan(self._kern, self)
        return self._back

    def run(self, dests: Sequence[Tensor] | None) -> None:
        """Compute from ``self.q`` (K+1, n, b) into ``dests`` (see :meth:`output_ops`).

        ``dests=None`` writes into the plan's own buffer ``self.own`` (K+1, F, 3, 4, b) with
        prebuilt ops: for small chunks, building the output views costs more than copying.
        """
        self.stamp += 1
        for f, args, kw in self.ops:
            f(*args, **kw)  # type: ignore[operator]
        if dests is None:
            self._ensure_own()
            ops = self.own_ops
        else:
            ops = self.output_ops(dests)
        for f, args, kw in ops:
            f(*args, **kw)  # type: ignore[operator]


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
