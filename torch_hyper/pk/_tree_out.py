"""The frame outputs of a tree plan (:class:`torch_hyper.pk._tree_plan._Plan`): their ops.

Coefficient 0 of a frame's hyper transform is its pose ``T_f = T_anchor rel_f``, coefficient
j >= 1 is ``G_j = H_j[anchor] T_f`` (``g~ = h g``, eq. (39)). :meth:`_OutputOps._outputs`
records them into the plan's own buffer; :meth:`_OutputOps._write` forms them straight in the
caller's per-frame results (a level plan).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor

__all__ = ["_OutputOps", "_ranges"]


class _OutputOps:
    """The output stage of :class:`~torch_hyper.pk._tree_plan._Plan` (a mixin: the plan's
    buffers and views are its attributes)."""

    order: int
    own_top: Tensor
    runs: list[tuple[int, int, int]]
    pos: list[int]
    rel: Tensor
    rel_eye: list[bool]
    t: Tensor
    h: Tensor
    bottom: Tensor
    direct: dict[int, tuple[Tensor, ...]]
    gtmp: Tensor
    _kern: Any

    def _level_h(self, li: int) -> Tensor:
        raise NotImplementedError

    def _outputs(
        self,
        op: Callable[..., None],
        gop: Callable[..., None],
        frames: list[int],
        li: int | None,
        cop: Callable[..., None] | None = None,
    ) -> None:
        """Ops writing the hyper transforms of ``frames`` (output positions, all anchored in
        level ``li``, or anywhere if None) into ``own`` at their positions ``self.pos``.

        Coefficient 0 is the pose ``T_f = T_anchor rel_f``, coefficient j >= 1 is
        ``G_j = H_j[anchor] T_f`` (``g~ = h g``, eq. (39)). Frames whose anchors are consecutive
        slots are handled together through views (no gather). The pose ops go to ``op``, the
        others to ``gop`` (the backward's rerun needs coefficient 0 only). Copies of a pose
        that is a slot's pose as it is go to ``cop`` when given: :meth:`_write` reads those
        poses from their slots, so a run into per-frame results skips them.
        """
        K, own = self.order, self.own_top
        pop = op
        chosen = set(frames)
        for f0, f1, s0 in self.runs:
            fs = [f for f in range(f0, f1) if f in chosen]
            if not fs or s0 == 0:
                continue
            for g0, g1 in _ranges(fs):
                a0 = s0 + g0 - f0
                n, k0 = g1 - g0, self.pos[g0]
                pose, rel = own[0, k0 : k0 + n], self.rel[g0:g1]
                tf = self.t[a0 : a0 + n]
                if self.rel_eye[g0]:
                    (pop if cop is None else cop)(Tensor.copy_, pose, tf)
                else:
                    pop(torch.mul, tf[:, :, 0, None, :], rel[:, None, 0], out=pose)
                    pop(Tensor.addcmul_, pose, tf[:, :, 1, None, :], rel[:, None, 1])
                    pop(Tensor.addcmul_, pose, tf[:, :, 2, None, :], rel[:, None, 2])
                    pop(Tensor.add_, pose[:, :, 3], tf[:, :, 3])
                if K == 0:
                    continue
                if li is None:
                    hf = self.h[:, a0 : a0 + n]
                else:
                    h0 = self._kern.levels[li][0] + 1
                    hf = self._level_h(li)[:, a0 - h0 : a0 - h0 + n]
                g = own[1:, k0 : k0 + n]
                if li is not None:
                    for i in range(n):
                        # the pose as it is in its slot, or as formed in ``own``
                        hi, pi = hf[:, i], (tf if self.rel_eye[g0] else pose)[i]
                        cols = [hi[:, :, c, None, :] for c in range(3)]
                        rows = [pi[None, None, c] for c in range(3)]
                        self.direct[g0 + i] = (pi, *cols, *rows, hi[:, :, 3])
                gop(torch.mul, hf[:, :, :, 0, None, :], pose[None, :, None, 0], out=g)
                gop(Tensor.addcmul_, g, hf[:, :, :, 1, None, :], pose[None, :, None, 1])
                gop(Tensor.addcmul_, g, hf[:, :, :, 2, None, :], pose[None, :, None, 2])
                gop(Tensor.add_, g[:, :, :, 3], hf[:, :, :, 3])

    def _write(self, per_frame: Sequence[Tensor], src: Tensor, frames: Sequence[int]) -> None:
        """The hyper transforms of ``frames`` into their results ``per_frame[f]`` (K+1, 4, 4, b)
        each: the pose from its slot (or ``src``), coefficients 1..K ``G_j = H_j T_f``, the
        bottom rows ([0, 0, 0, 1], zeros above) copied; or all of it copied from ``src`` (a frame
        without a moving ancestor). Every entry is written once.

        ``G`` is formed in the plan's one-frame buffer ``gtmp``, which stays in cache, and its
        last multiply-add writes it into the result: one pass over the result's memory instead
        of the four of forming it there (iiwa 7, all frames, B = 1e4, order 4: about 7 % faster,
        median of 30-40 interleaved pairs, AMD EPYC; the 29-frame tree about the same). Each
        sub-block of the result is one ``as_strided`` view.
        """
        K = self.order
        dst: list[Tensor] = []
        srcs: list[Tensor] = []
        tmp = self.gtmp
        for fr in frames:
            dest = per_frame[fr]
            ops = self.direct.get(fr)
            if ops is None:
                dest.copy_(src[:, self.pos[fr]])
                continue
            st, off = dest.stride(), dest.storage_offset()
            b = dest.shape[-1]
            pose, h0, h1, h2, p0, p1, p2, t = ops
            torch.mul(h0, p0, out=tmp)
            tmp.addcmul_(h1, p1)
            tmp[:, :, 3].add_(t)
            torch.addcmul(tmp, h2, p2, out=dest.as_strided((K, 3, 4, b), st, off + st[0]))
            dst.append(dest.as_strided((3, 4, b), st[1:], off))
            srcs.append(pose)
            dst.append(dest.as_strided((K + 1, 4, b), (st[0], st[2], st[3]), off + 3 * st[1]))
            srcs.append(self.bottom)
        for u, v in zip(dst, srcs):
            u.copy_(v)


def _ranges(fs: Sequence[int]) -> list[tuple[int, int]]:
    """Sorted ints -> maximal runs of consecutive values as (start, stop)."""
    out: list[tuple[int, int]] = []
    for f in fs:
        if out and out[-1][1] == f:
            out[-1] = (out[-1][0], f + 1)
        else:
            out.append((f, f + 1))
    return out
