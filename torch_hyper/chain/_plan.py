"""The preallocated Theorem-2 plan: buffers, prebuilt views and the in-place forward (eq. (48)).

Internal layout is "batch last": (..., b) with the sample axis innermost, so every elementwise
op runs over long contiguous rows. The 3x3 / 3x4 blocks are far too small for BLAS (batched tiny
GEMMs are slower than broadcasting), so products are written as a few broadcast multiply-adds.
Samples are processed in chunks of ``b`` lanes that stay in cache.

In eager torch building a view costs a few microseconds, as much as a multiply-add over a whole
chunk, and a fresh output of more than 128 kB is a fresh mmap (page faults on first touch). So
every buffer is allocated once per (chain, dtype, order, chunk size), every view the kernel
needs is made once, and :meth:`_Plan.run` is only a sequence of ``out=``/in-place ops on them
(about 135 per chunk at K=4, n=7). Below :data:`FUSE_LANES` lanes (a small batch, one chunk)
the ops themselves dominate: each stage then runs as one ordered ``torch._foreach_addcmul_``
call into destinations zeroed first (:class:`._ops._Fma`), about 35 dispatched calls per
chunk. With ``tape=True`` the forward also records what the hand-derived adjoint
(:mod:`._adjoint`) reads: the hyper screws of the joints and the plain end pose.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from .._reuse import PLAN_BYTES, storage_bytes, trim
from ._ops import (
    _ADD,
    _SET,
    _SUB,
    _cross_ops,
    _Fma,
    _Program,
    _run_cross,
    _series_ops,
    _toeplitz_ops,
)

if TYPE_CHECKING:
    from ._adjoint import _Adjoint

#: samples per chunk. Eager torch costs a few microseconds per op and a chunk takes about 135
#: ops (K=4, n=7), so chunks must be long; the buffers take about 5 kB per sample (10 MB per
#: plan at 2048), bounding the memory of any batch size. 2048-4096 were fastest on a 2-core
#: machine with 512 kB L2 per core and 8 MB L3.
CHUNK = 2048

#: below this many lanes (one chunk of a small batch) the op count dominates: the pose chain,
#: the screws, the series and the product each run as one fused call (:class:`._ops._Fma`,
#: destinations zeroed first) and the factors ``A_k`` of all joints as two ops. From it on the
#: product runs joint by joint with its factor in cache.
FUSE_LANES = 512

# flat index of (w x) into [0, w1, w2, w3, -w1, -w2, -w3]
_SKEW_INDEX = (0, 6, 2, 3, 0, 4, 5, 1, 0)


def _skew(w: Tensor, dim: int = 0) -> Tensor:
    """Vector (3 on axis ``dim``) -> matrix ``(w x)`` (3, 3 on axes ``dim``, ``dim+1``)."""
    pad = torch.cat([torch.zeros_like(w.narrow(dim, 0, 1)), w, -w], dim)
    idx = torch.tensor(_SKEW_INDEX, device=w.device)
    out = pad.index_select(dim, idx)
    return out.unflatten(dim, (3, 3))


#: every live :class:`_ChainConsts` (for :func:`._pool.release`)
_LIVE: weakref.WeakSet[_ChainConsts] = weakref.WeakSet()


class _ChainConsts:
    """Per-dtype constants of a chain, precomputed once (shapes with n joints first)."""

    def __init__(self, axes: Tensor, points: Tensor, revolute: Sequence[bool]) -> None:
        dtype, device = axes.dtype, axes.device
        n = axes.shape[0]
        eye3 = torch.eye(3, dtype=dtype, device=device)
        rev = torch.tensor(list(revolute), dtype=torch.bool, device=device)
        self.n = n
        self.all_revolute = bool(rev.all())
        self.any_revolute = bool(rev.any())
        self.rev = rev
        self.revf = rev.to(dtype)
        k1 = _skew(axes, 1)  # (n, 3, 3)
        k2 = axes.unsqueeze(2) * axes.unsqueeze(1) - eye3
        k1 = k1 * self.revf[:, None, None]
        k2 = k2 * self.revf[:, None, None]
        # local factor exp(S_k q) = [I|0] + sin q X1 + (1 - cos q) X2 + q X3 (top 3x4 rows)
        zero = torch.zeros(n, 3, 1, dtype=dtype, device=device)
        self.x1 = torch.cat([k1, -(k1 @ points.unsqueeze(2))], 2)
        self.x2 = torch.cat([k2, -(k2 @ points.unsqueeze(2))], 2)
        pris = (~rev).to(dtype)[:, None, None]
        self.x3 = torch.cat([zero.expand(n, 3, 3), axes.unsqueeze(2)], 2) * pris
        self.base = torch.cat([eye3, zero[0]], 1)  # (3, 4)
        # [w | c] = P_(k-1) [[u, p], [0, 1]]: current direction and current axis point
        vec = torch.zeros(n, 4, 2, dtype=dtype, device=device)
        vec[:, :3, 0] = axes
        vec[:, :3, 1] = points
        vec[:, 3, 1] = 1.0
        self.vec = vec
        self.eye3 = eye3
        self.revolute = tuple(bool(r) for r in revolute)
        self._plans: dict[tuple[int, int, int], _Plan] = {}
        _LIVE.add(self)

    def plan(self, order: int, b: int) -> _Plan:
        """Cached :class:`_Plan` for (order, chunk size) in this thread (a few kept)."""
        key = (order, b, threading.get_ident())
        plan = self._plans.pop(key, None)
        if plan is None:
            with torch.inference_mode(False):  # buffers outlive an inference_mode block
                plan = _Plan(self, order, b)
                plan.nbytes = storage_bytes(plan)
        self._plans[key] = plan  # most recent last
        trim(self._plans, 4, PLAN_BYTES)
        return plan


class _Plan:
    """Preallocated buffers and prebuilt views for the fast Theorem-2 product of one chunk.

    Not differentiable by autograd: :mod:`._backward` wraps it in an ``autograd.Function``
    whose backward is :class:`._adjoint._Adjoint`, and :mod:`._reference` holds the
    out-of-place autograd twin.

    Buffers (n joints, order K, b lanes): ``q`` (K+1, n, b) input; ``x`` (n, 3, 4, b) local
    factors; ``prev`` (n+1, 3, 4, b) poses ``P_(k-1)``; ``jj`` (n, 3, 8, b) current screws
    ``[J_k | J_k^2]``; ``sb``/``cb`` (K, n, b) the series of ``sin dq``/``1 - cos dq``; ``h``
    (K, 3, 4, b) the result. The tape, written only by ``run(tape=True)`` and
    :meth:`rerun_tape` for the adjoint (:meth:`_build_tape`): ``sh_tape`` (n, K+1, 2, 3, b)
    the hyper screws ``Ad_(H^(k)(e)) J_k`` and ``pose_tape`` (3, 4, b) the plain pose
    ``P_n``; short chunks (``fused``) form the hyper screws of all joints at once from the
    partial products ``htape`` (n-1, K, 3, 4, b, scratch), long ones joint by joint from ``h``.

    A tape slot (``root`` given, :mod:`._pool`) owns only the tape and shares all other
    buffers with its root plan: its backward reads the tape and recomputes nothing.
    """

    #: bytes of its own buffers (:func:`torch_hyper._reuse.storage_bytes`), for its cache
    nbytes: int = 0

    def __init__(self, cst: _ChainConsts, order: int, b: int, root: _Plan | None = None) -> None:
        self.order, self.b, self.cst = order, b, cst
        self.dtype, self.device = cst.eye3.dtype, cst.eye3.device
        #: the plan whose buffers (all but ``q`` and ``htape``) this one shares
        self.root: _Plan = self if root is None else root
        self._own: list[Tensor] = []
        self._shared: list[Tensor] = []
        #: tape slots of this plan (:func:`._pool.tape_slots`), each a plan sharing its scratch
        self.slots: list[_Plan] = []
        self.one = torch.ones((), dtype=self.dtype, device=self.device)
        self.fused = b < FUSE_LANES
        self.q = self._scratch(order + 1, cst.n, b)
        self._build_local_factors()
        self._build_poses()
        self._adjoint: _Adjoint | None = None
        #: who ran the forward now held in the buffers (set by the caller after a taped run,
        #: cleared by every run): lets a backward use the buffers in place, see ._backward
        self.stamp: object | None = None
        self._build_screws()  # order 0 too: the adjoint pairs its wrench with the screws
        self._build_tape()
        if order == 0:
            return
        self._build_series()
        self._build_product()
        self._build_hyper_screws()

    def _buf(self, *shape: int) -> Tensor:
        """A buffer of this plan's own: the tape (``sh_tape``, ``pose_tape``)."""
        out = torch.zeros(shape, dtype=self.dtype, device=self.device)
        self._own.append(out)
        return out

    def _scratch(self, *shape: int) -> Tensor:
        """A buffer shared with the root plan (allocated in the same order).

        The adjoint reads none of them but ``h`` (the result) of the root's own last chunk.
        """
        if self.root is self:
            out = torch.zeros(shape, dtype=self.dtype, device=self.device)
        else:
            out = self.root._shared[len(self._shared)]
        self._shared.append(out)
        return out

    @property
    def tape_nbytes(self) -> int:
        """Bytes of this plan's own buffers (what one more tape slot costs)."""
        return sum(t.numel() * t.element_size() for t in self._own)

    # -- construction, one stage each --------------------------------------------------------

    def _build_local_factors(self) -> None:
        """Stage A: local factors ``x_k = exp(S_k q_k)``, top rows (n, 3, 4, b)."""
        cst, n, b = self.cst, self.cst.n, self.b
        q0 = self.q[0]
        self.sin0, self.omc0 = self._scratch(n, b), self._scratch(n, b)
        self.x = self._scratch(n, 3, 4, b)
        self.a_ops: list[tuple[Tensor, Tensor]] = []
        if cst.any_revolute:
            self.a_ops.append((cst.x1[..., None], self.sin0[:, None, None, :]))
            self.a_ops.append((cst.x2[..., None], self.omc0[:, None, None, :]))
        if not cst.all_revolute:
            self.a_ops.append((cst.x3[..., None], q0[:, None, None, :]))
        self.x_diag = torch.diagonal(self.x[:, :, :3], dim1=1, dim2=2)
        # fused: x = ([I|0] + X2) + sin q X1 - cos q X2 + q X3, and ``omc0`` holds cos q
        self.a_const = (cst.base + cst.x2 * cst.revf[:, None, None])[..., None].expand_as(self.x)
        a_fused: list[tuple[Any, ...]] = []
        if cst.any_revolute:
            a_fused += [(self.x, *self.a_ops[0]), (self.x, *self.a_ops[1], -1.0)]
        if not cst.all_revolute:
            a_fused.append((self.x, *self.a_ops[-1]))
        self.a_fused = _Fma(a_fused)

    def _build_poses(self) -> None:
        """Stage B: poses ``prev[k] = P_(k-1)`` (``prev[0] = I`` is set here once)."""
        n = self.cst.n
        self.prev = self._scratch(n + 1, 3, 4, self.b)
        self.prev[0] = self.cst.base[:, :, None]
        self.b_ops = []
        fused: list[tuple[Tensor, ...]] = []
        for k in range(1, n):
            t, xk, dst = self.prev[k], self.x[k], self.prev[k + 1]
            self.b_ops.append(
                (dst, [(t[:, j, None, :], xk[j]) for j in range(3)], dst[:, 3], t[:, 3])
            )
            fused += [(dst, t[:, j, None, :], xk[j]) for j in range(3)] + [
                (dst[:, 3], t[:, 3], self.one)
            ]
        # the whole chain as one ordered call into the zeroed prev[2:]
        self.b_fused = _Fma(fused)

    def _build_screws(self) -> None:
        """Stage C: current screws ``[J | J^2]`` (n, 3, 8, b); the zero diagonal of (w x) stays."""
        cst, n, b = self.cst, self.cst.n, self.b
        pk = self.prev[:n]
        self.wc = self._scratch(n, 3, 2, b)
        self.c_ops = [(pk[:, :, j, None, :], cst.vec[:, None, j, :, None]) for j in range(4)]
        w = self.wc[:, :, 0]
        self.cp = cp = self.wc[:, :, 1]
        self.w_all = w
        self.wr = wr = w if cst.all_revolute else self._scratch(n, 3, b)
        self.jj = jj = self._scratch(n, 3, 8, b)
        # (w x) = [[0, -w2, w1], [w2, 0, -w0], [-w1, w0, 0]]
        self.skew_ops = [
            (jj[:, 0, 1], wr[:, 2], -1.0),
            (jj[:, 0, 2], wr[:, 1], 1.0),
            (jj[:, 1, 0], wr[:, 2], 1.0),
            (jj[:, 1, 2], wr[:, 0], -1.0),
            (jj[:, 2, 0], wr[:, 1], -1.0),
            (jj[:, 2, 1], wr[:, 0], 1.0),
        ]
        self.v = v = jj[:, :, 3]
        self.cross_v = _cross_ops(v, cp, wr)  # v = c x w: the moment of eq. (50)
        self.ww = jj[:, :, 4:7]
        self.ww_args = (wr[:, :, None, :], wr[:, None, :, :])
        self.ww_diag = torch.diagonal(self.ww, dim1=1, dim2=2)
        self.cross_wv = _cross_ops(jj[:, :, 7], wr, v)  # J^2 translation: w x v
        # fused: wc, wr and jj zeroed, then every op of _run_screws in its order as dst += ...;
        # the plain screws (w, v) first: alone they are what the adjoint reads (recompute)
        one, revf = self.one, cst.revf[:, None, None]
        ops: list[tuple[Any, ...]] = [(self.wc, x, y) for x, y in self.c_ops]
        if not cst.all_revolute:
            ops.append((wr, w, revf))
        ops += _cross_fma(self.cross_v)
        if not cst.all_revolute:
            ops.append((v, w, 1.0 - revf))
        self.c_plain_zero = [self.wc, v] + ([] if cst.all_revolute else [wr])
        self.c_plain_fused = _Fma(ops)
        ops += [(dst, src, one, sign) for dst, src, sign in self.skew_ops]
        ops += [(self.ww, *self.ww_args), (self.ww_diag, one, one, -1.0)]
        ops += _cross_fma(self.cross_wv)
        self.c_zero = [self.wc, jj] + ([] if cst.all_revolute else [wr])
        self.c_fused = _Fma(ops)

    def _build_series(self) -> None:
        """Stage D: ``sin(dq)`` in place over ``dq`` (``sb = q[1:]``), ``1 - cos(dq)`` in ``cb``.

        ``cb[0]`` (order 1 of ``1 - cos``) stays zero.
        """
        cst, order, n, b = self.cst, self.order, self.cst.n, self.b
        self.sb = self.q[1:]
        self.cb = self._scratch(order, n, b)
        eb = self._scratch(order, n, b) if order >= 5 else None
        self.zero = torch.zeros((), dtype=self.dtype, device=self.device)
        self.d_ops = _series_ops(self.sb, self.cb, eb)
        # fused: every _SET target (in cb, eb) zeroed first, dst -= x as dst += -1 x 1
        self.d_zero = [self.cb] + ([] if eb is None else [eb])
        self.d_fused = _Fma(
            [
                (d, x, y, v) if how != _SUB else (d, x, self.one, -1.0)
                for d, x, y, v, how in self.d_ops
            ]
        )
        pris = [k for k in range(n) if not cst.revolute[k]]
        self.pris_dq = self._scratch(order, len(pris), b) if pris else None
        self.pris_idx = torch.tensor(pris, dtype=torch.long, device=self.device)

    def _build_product(self) -> None:
        """Stage E: the ordered product ``h`` and the factor ``a_k`` of each joint."""
        order, n, b = self.order, self.cst.n, self.b
        self.h = self._scratch(order, 3, 4, b)
        self.ak = self._scratch(order, 3, 4, b)
        # the partial products H^(1..n-1), for the hyper screws of a fused plan (batched)
        self.htape = self._scratch(max(n - 1, 0) if self.fused else 0, order, 3, 4, b)
        self.full = self._product_ops()
        if self.fused:
            self.ak_all = self._scratch(n, order, 3, 4, b)
            self._fused_ops: dict[tuple[bool, bool], _Fma] = {}

    def _build_tape(self) -> None:
        """The tape: hyper screws ``sh_tape`` (n, K+1, 2, 3, b) and ``pose_tape`` (3, 4, b).

        ``sh_tape[k, a] = (wh, vh)`` is coefficient ``a`` of the hyper screw
        ``Ad_(H^(k)(e)) J_k`` of joint k (0-based; ``H^(k)`` the product of the joints before
        it, coefficient 0 the plain screw ``(w revf, v)``, the first joint's higher ones zero);
        ``pose_tape`` is ``P_n``. With the result ``H`` that is all the adjoint reads (see
        :mod:`._adjoint`), so a slot's backward recomputes nothing.
        """
        n, order, b, one = self.cst.n, self.order, self.b, self.one
        self.sh_tape = self._buf(n, order + 1, 2, 3, self.b)
        self.pose_tape = self._buf(3, 4, b)
        ops = [
            (self.sh_tape[:, 0, 0], self.wr, one, 1.0, True),
            (self.sh_tape[:, 0, 1], self.v, one, 1.0, True),
            (self.pose_tape, self.prev[n], one, 1.0, True),
        ]
        self.plain_tape = _Program(ops, self.fused, one)

    def _build_hyper_screws(self) -> None:
        """Views of ``sh_tape[k, 1:]`` from ``H^(k)``: all joints at once from ``htape`` after
        the product (fused plans), or joint by joint from ``h`` during it (the others)."""
        n, one, sh = self.cst.n, self.one, self.sh_tape
        if self.fused:
            ops = _hyper_screw_ops(sh[1:], self.htape) if n > 1 else []
            self.sh_all = _Program(ops, True, one)
        else:
            self.sh_joint = [
                _Program(_hyper_screw_ops(sh[k : k + 1], self.h[None]), False, one)
                for k in range(1, n)
            ]

    def _product_ops(self) -> tuple[Any, ...]:
        """``(h, ak, build, ops, ops_second)``: the views of the joint-by-joint product."""
        cst, order, n, jj = self.cst, self.order, self.cst.n, self.jj
        h, ak = self.h, self.ak
        # (dst, s_k, J_k, dst[1:], c_k[1:], J_k^2): order 1 of 1 - cos(dq) is zero, skipped
        build = [
            (
                dst,
                self.sb[:, k, None, None, :],
                jj[k, None, :, :4],
                dst[1:],
                self.cb[1:, k, None, None, :],
                jj[k, None, :, 4:],
            )
            for k, dst in enumerate([h] + [ak] * (n - 1))
        ]
        ops = _Fma(_toeplitz_ops(h, ak, order, [(j, 0, 3) for j in range(3)]))
        # after the first joint H = A_1 = s S_1 + c S_1^2 with the constant screw S_1 = J_1
        # (P_0 = I): its rotation block is zero outside the support of S_1 and S_1^2 (e.g. the
        # third row and column for a z axis, all of it for a prismatic joint), so the product
        # for the second joint skips those columns and rows
        rot = (cst.x1[0, :, :3] != 0) | (cst.x2[0, :, :3] != 0)
        support = []
        for j in range(3):
            rows = rot[:, j].nonzero().flatten().tolist()
            if rows:
                support.append((j, rows[0], rows[-1] + 1))
        self.support2 = support
        return h, ak, build, ops, _Fma(_toeplitz_ops(h, ak, order, support))

    def _fused_product(self, tape: bool, last: bool) -> _Fma:
        """Stage E of a small chunk as one ordered call (``h``, ``ak_all``, ``htape`` zeroed).

        The factors ``A_k`` of all joints first (two ops over all joints), then joint by joint
        the tape entry ``H^(k-1)`` (``tape``), the Toeplitz terms and ``H += A_k``; ``last``
        False leaves out the product of the last joint (the rerun of a tape).
        """
        key = (tape, last)
        if key not in self._fused_ops:
            order, n, one, jj = self.order, self.cst.n, self.one, self.jj
            h, akall = self.h, self.ak_all
            s_all = self.sb.permute(1, 0, 2)[:, :, None, None, :]
            ops: list[tuple[Any, ...]] = [(akall, s_all, jj[:, None, :, :4])]
            if order > 1:  # order 1 of 1 - cos(dq) is zero
                c_hi = self.cb.permute(1, 0, 2)[:, 1:, None, None, :]
                ops.append((akall[:, 1:], c_hi, jj[:, None, :, 4:]))
            ops.append((h, akall[0], one))
            full = [(j, 0, 3) for j in range(3)]
            for k in range(1, n):
                if tape:
                    ops.append((self.htape[k - 1], h, one))
                if k < n - 1 or last:
                    support = self.support2 if k == 1 else full
                    ops += _toeplitz_ops(h, akall[k], order, support)
                    ops.append((h, akall[k], one))
            self._fused_ops[key] = _Fma(ops)
        return self._fused_ops[key]

    # -- the forward ---------------------------------------------------------------------------

    def run(self, tape: bool = False) -> None:
        """Compute from ``self.q``; results in ``self.h`` (K, 3, 4, b) and ``self.prev[n]``.

        Args:
            tape: also record the tape (``sh_tape``, ``pose_tape``; see :meth:`_build_tape`)
                for the adjoint: the hyper screws cost about a quarter of the forward.
        """
        self.stamp = None  # the buffers no longer hold anyone's forward
        self.root.stamp = None
        self._run_local_factors()
        self._run_poses()
        if self.order == 0:
            if tape:
                self._run_plain_screws()
                self.plain_tape()
            return
        self._run_screws()
        if tape:
            self.plain_tape()
        self._run_series()
        self._run_product(tape)

    def rerun_tape(self) -> None:
        """The tape alone, from ``self.q``: a backward's rerun of a chunk's forward.

        :meth:`run` with the tape, except the product of the last joint (``H`` itself is not
        needed: the caller has the forward's result), so ``h`` is left partial.
        """
        self.stamp = None
        self.root.stamp = None
        self._run_local_factors()
        self._run_poses()
        if self.order == 0:
            self._run_plain_screws()
            self.plain_tape()
            return
        self._run_screws()
        self.plain_tape()
        self._run_series()
        self._run_product(True, last=False)

    def recompute(self) -> None:
        """What the sweep adjoint of a chunk without a tape reads, from ``self.q`` set again.

        Local factors, plain poses (``P_n`` in ``prev[n]``), the plain current screws
        ``(w_k, v_k)`` and the series ``sin dq``/``1 - cos dq`` (stages A, B, the first half
        of C, D): no ``[J | J^2]``, no product (about a quarter of a forward). Clears the root
        plan's stamp.
        """
        self.stamp = None
        self.root.stamp = None
        self._run_local_factors()
        self._run_poses()
        self._run_plain_screws()
        if self.order > 0:
            self._run_series()

    def _run_local_factors(self) -> None:
        # A: x_k = [I|0] + sin q X1 + (1 - cos q) X2 + q X3
        q0 = self.q[0]
        torch.sin(q0, out=self.sin0)
        torch.cos(q0, out=self.omc0)
        if self.fused:  # omc0 holds cos q
            self.x.copy_(self.a_const)
            self.a_fused()
            return
        self.omc0.neg_().add_(1.0)
        mat, fac = self.a_ops[0]
        torch.mul(mat, fac, out=self.x)
        for mat, fac in self.a_ops[1:]:
            self.x.addcmul_(mat, fac)
        self.x_diag.add_(1.0)

    def _run_poses(self) -> None:
        # B: P_k = P_(k-1) x_k (affine compose of top rows)
        self.prev[1].copy_(self.x[0])
        if self.fused:
            if self.b_fused:
                self.prev[2:].zero_()
                self.b_fused()
            return
        for dst, terms, dst3, t3 in self.b_ops:
            torch.mul(terms[0][0], terms[0][1], out=dst)
            dst.addcmul_(*terms[1])
            dst.addcmul_(*terms[2])
            dst3.add_(t3)

    def _run_plain_screws(self) -> None:
        # C, first half: [w | c] = P_(k-1) [[u, p], [0, 1]], the plain screw (w revf, v)
        cst = self.cst
        if self.fused:
            torch._foreach_zero_(self.c_plain_zero)
            self.c_plain_fused()
            return
        torch.mul(*self.c_ops[0], out=self.wc)
        for mat, fac in self.c_ops[1:]:
            self.wc.addcmul_(mat, fac)
        if not cst.all_revolute:
            torch.mul(self.w_all, cst.revf[:, None, None], out=self.wr)
        _run_cross(self.cross_v)
        if not cst.all_revolute:
            # prismatic screw (0, w): J = [0 | w]; its J^2 term has a zero series
            self.v.addcmul_(self.w_all, (1.0 - cst.revf)[:, None, None])

    def _run_screws(self) -> None:
        # C: the plain screws, then J = [(w x) | c x w], J^2 = [w w^T - I | w x v]
        if self.fused:
            torch._foreach_zero_(self.c_zero)
            self.c_fused()
            return
        self._run_plain_screws()
        for dst, src, sign in self.skew_ops:
            torch.mul(src, sign, out=dst)
        torch.mul(*self.ww_args, out=self.ww)
        self.ww_diag.sub_(1.0)  # (w x)^2 = w w^T - I for a unit w
        _run_cross(self.cross_wv)

    def _run_series(self) -> None:
        # D: sin(dq) in place over dq, and 1 - cos(dq) (see _series_ops)
        if self.pris_dq is not None:
            torch.index_select(self.sb, 1, self.pris_idx, out=self.pris_dq)
        if self.fused:
            for t in self.d_zero:
                t.zero_()
            self.d_fused()
        for dst, x, y, value, how in [] if self.fused else self.d_ops:
            if how == _SET and value == 1.0:
                torch.mul(x, y, out=dst)
            elif how == _SET:  # addcmul from a zero scalar: cheaper than mul then mul_
                torch.addcmul(self.zero, x, y, value=value, out=dst)
            elif how == _ADD:
                dst.addcmul_(x, y, value=value)
            else:
                dst.sub_(x)
        if self.pris_dq is not None:
            # prismatic: exp(J dq) = I + dq J, J^2 = 0
            self.sb[:, self.pris_idx] = self.pris_dq
            self.cb[:, self.pris_idx] = 0.0

    def _run_product(self, tape: bool, last: bool = True) -> None:
        # E: h <- h (I + A_k), A_k = s J_k + c J_k^2 (eq. (48)); coefficient m gains
        # A_m + sum_(p=1..m-1) H_p A_(m-p). Bottom rows are zero, so H_p A needs only the 3x3
        # block of H_p; p runs downwards so that H_p is read before it is updated. ``last``
        # False: no product for the last joint (a rerun of the tape alone).
        if self.fused:
            self.h.zero_()
            self.ak_all.zero_()
            if tape:
                self.htape.zero_()
            self._fused_product(tape, last)()
            if tape:
                self.sh_all()
            return
        h, ak, build, e_ops, e_ops_second = self.full
        order, n = self.order, self.cst.n
        for k, (dst, s, jm, dst_hi, c_hi, j2) in enumerate(build if last else build[:-1]):
            torch.mul(s, jm, out=dst)
            if order > 1:
                dst_hi.addcmul_(c_hi, j2)
            if k > 0:
                (e_ops if k > 1 else e_ops_second)()
                h.add_(ak)
            if tape and k < n - 1:
                self.sh_joint[k]()  # h = H^(k+1): the hyper screw of joint k+1


def _hyper_screw_ops(sh: Tensor, hp: Tensor) -> list[tuple[Any, ...]]:
    """:class:`._ops._Program` ops: coefficients 1..K of ``Ad_(H(e)) J`` into ``sh[:, 1:]``.

    ``wh_a = Q_a w`` and ``vh_a = Q_a v + sum_(b=1..a) t_b x wh_(a-b)`` (``Ad`` of a series,
    coefficient-wise; ``Q_a``/``t_a`` the rotation/translation of coefficient ``a`` of ``H``).

    Args:
        sh: (m, K+1, 2, 3, b) hyper screws of m joints; ``sh[:, 0]`` holds their ``(w, v)``.
        hp: (m, K, 3, 4, b) coefficients 1..K of their partial products ``H``.
    """
    order = hp.shape[1]
    wv = sh[:, 0]
    ops: list[tuple[Any, ...]] = [
        (sh[:, 1:], hp[:, :, None, :, j], wv[:, None, :, None, j], 1.0, j == 0) for j in range(3)
    ]
    for b in range(1, order + 1):
        t, wh = hp[:, b - 1, :, 3], sh[:, : order + 1 - b, 0]
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            dst = sh[:, b:, 1, i]
            ops.append((dst, t[:, j, None], wh[:, :, k], 1.0, False))
            ops.append((dst, t[:, k, None], wh[:, :, j], -1.0, False))
    return ops


def _cross_fma(ops: list[tuple[Tensor, Tensor, Tensor, Tensor, Tensor]]) -> list[tuple[Any, ...]]:
    """:func:`._ops._cross_ops` views as ``dst += a x b`` entries of an :class:`._ops._Fma`."""
    return [t for dst, a1, b2, a2, b1 in ops for t in ((dst, a1, b2), (dst, a2, b1, -1.0))]
