"""Hand-derived adjoint (reverse mode) of the buffered Theorem-2 plan: the "wrench" form.

No reverse sweep of the truncated product: the cotangent of every joint coefficient is a
pairing of one joint-independent series of wrenches with that joint's "hyper screw".
Notation: series in the nilpotent ``e`` with coefficients 0..K, products truncated at K (a
commutative ring, so the SE(3) identities hold coefficient-wise); plain poses ``P_k`` and
current screws ``J_k = Ad_(P_(k-1)) S_k = (w_k, v_k)`` (eqs. (49)-(50); revolute ``w = R u``,
``v = c x w``, prismatic ``w = 0``, ``v = R u``); local factors ``E_k = exp(J_k dq_k(e))``
(eq. (51)), the product ``H = E_1 ... E_n`` (eq. (48)) and its partial products ``H^(k)``
of the joints before joint k (``H^(1) = I``).

Since ``d/dq exp(J q) = J exp(J q)`` and the ring commutes, moving coefficient c of joint k
gives ``dH = Jh_k(e) H(e) e^c`` with the hyper screw ``Jh_k = Ad_(H^(k)(e)) J_k`` (a series of
twists), and for c = 0 (``q0`` also moves ``P_n`` and the later screws) ``dH = Jh_k H - H J_k``,
``dP_n = J_k P_n``. With ``G_m = dL/dH_m`` (top 3x4 rows, m = 1..K) and ``g_P = dL/dP_n``:

1. The wrench series. ``R_l = sum_(m=l..K) G_m H_(m-l)^T`` (``H_0 = I``), and in ``R_0`` also
   ``- sum_m Q_m^T G_m`` (the ``- H J_k`` term; ``Q_m``, ``t_m`` the rotation and translation
   blocks of ``H_m``) and ``g_P P_n^T``; ``W_l = (tau_l, f_l)`` with ``tau`` the axial vector
   of the antisymmetric part of the 3x3 block and ``f`` the last column, so that
   ``<R, [(w x) | v]> = tau . w + f . v``. The axial vector of ``X Y^T`` is
   ``sum_k Y[:, k] x X[:, k]``: crosses of columns, no 3x3 products; ``f_l = G_l[:, 3]``.
2. The hyper screws, on the forward's tape (:meth:`._plan._Plan._build_tape`):
   ``wh_a = Q_a w_k``, ``vh_a = Q_a v_k + sum_(b=1..a) t_b x wh_(a-b)`` with ``Q``, ``t`` those
   of ``H^(k)`` (``Ad`` of a series; ``Jh_(k,0) = J_k``, the first joint's higher terms zero).
3. The pairing ``dL/dq_(k,c) = sum_(a=0..K-c) tau_(a+c) . wh_(k,a) + f_(a+c) . vh_(k,a)``, a
   correlation in the series index, all joints at once.

About 220 multiply-adds per joint and lane at K = 4 (the forward's product: about 500).

Long chunks beyond the tape slots' budget (:mod:`._pool`) have no tape; rather than rerun the
forward they take the same pairing as a forward sweep of wrenches (:meth:`_Adjoint._build_sweep`):
``sum_a W_(a+c) . Jh_(k,a) = Y_(k,c) . J_k`` with ``Y_k = Ad*_(H^(k)) W`` (in the wrench index,
series products become correlations), ``Y_1 = W`` and ``Y_(k+1) = Ad*_(E_k) Y_k``, where
``Ad*_E = I + s ad_J^T + d (ad_J^T)^2`` (``s``, ``d`` the series of ``sin dq``, ``1 - cos dq``
the plan already forms; ``ad_J^3 = -ad_J`` for a unit zero-pitch screw, ``s = dq``, ``d = 0``
for a prismatic one). It needs only the plan's plain stages and series
(:meth:`._plan._Plan.recompute`, about a quarter of a forward), no partial products.

Cross products run on copies whose rows are 0, 1, 2, 0, 1, so that ``a x b`` is two
multiply-adds over rows ``1:4`` and ``2:5``. Only the joint coefficients are differentiated;
the chain geometry is a constant here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from ._ops import _Program

if TYPE_CHECKING:
    from ._plan import _Plan

#: below this many lanes (a small batch, one chunk) each program of the adjoint zeroes its
#: destinations in one call and runs as one ordered fused call (:class:`._ops._Program`), about
#: 15 dispatched calls per chunk; from it on a zeroing memset costs as much as an op, so the
#: first write of a buffer is an ``out=`` op.
FUSE_LANES = 512


class _Adjoint:
    """Backward workspace of one :class:`._plan._Plan` (reads the plan's tape).

    Inputs are written by the caller into ``g_h`` (K, 3, 4, b) and ``g_pose`` (3, 4, b), and,
    unless the plan's ``h`` holds the chunk's result, ``H`` into ``h_in`` (K, 3, 4, b); after
    :meth:`run` the cotangent of ``plan.q`` is in ``gq`` (K+1, n, b). The plan's tape
    (``sh_tape``, ``pose_tape``) must hold the chunk's forward (``run(tape=True)`` or
    :meth:`._plan._Plan.rerun_tape`), or (``run(sweep=True)``, long chunks) its buffers the
    chunk's :meth:`._plan._Plan.recompute`.

    Buffers: ``hx``/``gx`` (K+2, 5, 4, b) the series ``[I | 0], H_1..H_K, P_n`` and
    ``0, G_1..G_K, g_P`` with rows 0, 1, 2, 0, 1; ``tauk`` (K+1 fused, else max(K, 1); 3, 4, b)
    the column crosses of ``tau_l`` before their sum; ``rc`` (6, K, 3, b) the terms of the
    ``- Q^T G`` correction of ``W_0`` before theirs; ``wr5`` (2, K+1, 5, b) the wrenches
    ``(tau, f)`` (``wr`` its rows 0..2; the sweep's ``Y_k``, rows repeated); ``acc``
    (K+1, n, 2, 3, b) the fused pairing before its sum; ``ws``, ``u1``, ``u2`` the sweep's
    screws (rows repeated), ``ad^T Y`` and ``(ad^T)^2 Y``.
    """

    def __init__(self, plan: _Plan, root: _Adjoint | None = None) -> None:
        self.p = plan
        order, n, b = plan.order, plan.cst.n, plan.b
        self.order, self.n = order, n
        # every buffer here is scratch: the adjoints of a plan's tape slots share the root's
        self._root = self if root is None else root
        self._bufs: list[Tensor] = []
        buf = self._buf
        self.gq = buf(order + 1, n, b)
        self.hx, self.gx = hx, gx = buf(order + 2, 5, 4, b), buf(order + 2, 5, 4, b)
        hx[0, :3, :3] = torch.eye(3, dtype=plan.dtype, device=plan.device)[..., None]
        hx[0, 3:5] = hx[0, 0:2]  # H_0 = [I | 0]; G_0 = 0 (never written)
        self.g_h, self.g_pose = gx[1 : order + 1, :3], gx[order + 1, :3]
        self.h_in, self.p_in = hx[1 : order + 1, :3], hx[order + 1, :3]
        self.fused = b < FUSE_LANES  # the programs' layout (see FUSE_LANES)
        # fused: the axial vector of G_l itself as the column crosses with H_0 = I (two ops
        # rather than nine, the arithmetic free), so tauk holds l = 0..K
        self.tauk = buf(order + 1 if self.fused else max(order, 1), 3, 4, b)
        self.rc = buf(6, order, 3, b)
        self.rc_sum = buf(6, b)
        # the wrenches, rows 3, 4 repeating 0, 1 for the sweep's crosses
        self.wr5 = buf(2, order + 1, 5, b)
        self.wr = self.wr5[:, :, :3]
        # long chunks without a tape (beyond the slots' budget) take the sweep instead
        self.can_sweep = not plan.fused
        if self.can_sweep:
            self.ws = buf(n, 2, 5, b)
            self.u1 = buf(2, max(order, 1), 5, b)
            self.u2 = buf(2, max(order - 1, 1), 3, b)
        self._build()

    def _buf(self, *shape: int) -> Tensor:
        """A zero buffer, or (a slot's adjoint) the root adjoint's buffer in allocation order."""
        if self._root is self:
            out = torch.zeros(shape, dtype=self.p.dtype, device=self.p.device)
        else:
            out = self._root._bufs[len(self._bufs)]
        self._bufs.append(out)
        return out

    def _build(self) -> None:
        """Three programs: the wrench's terms, its assembly after the sums, the pairing."""
        p, order, n, one = self.p, self.order, self.n, self.p.one
        hx, gx, tauk, rc, wr = self.hx, self.gx, self.tauk, self.rc, self.wr
        ops: list[tuple[Any, ...]] = []
        # fused, reading the tape (no sweep): the inputs' copies join the first call
        self.fold = self.fused and not self.can_sweep
        if self.fold:
            ops += [
                (self.p_in, p.pose_tape, one, 1.0, True),
                (hx[1:, 3:], hx[1:, :2], one, 1.0, True),
                (gx[1:, 3:], gx[1:, :2], one, 1.0, True),
            ]
        # 1. tau_l: column crosses H_s[:, k] x G_(l+s)[:, k], s = 1..K (s = 0, H_0 = I, adds
        # the axial vector of G_l itself: in the assembly, or here when fused); the first op
        # sets tauk
        s0 = 0 if self.fused else 1
        for s in range(s0, order + 1):
            h, g = hx[s, None], gx[s : order + 1]
            ops.append((tauk[: order + 1 - s], h[:, 1:4], g[:, 2:5], 1.0, s == s0))
            ops.append((tauk[: order + 1 - s], h[:, 2:5], g[:, 1:4], -1.0, False))
        pn, gp = hx[order + 1], gx[order + 1]  # g_P P_n^T joins W_0
        ops.append((tauk[0], pn[1:4], gp[2:5], 1.0, order < s0))
        ops.append((tauk[0], pn[2:5], gp[1:4], -1.0, False))
        post: list[tuple[Any, ...]] = []
        if order > 0:
            # - Q_m^T G_m: axial vector - sum_k Gr[k, :] x Q[k, :] (crosses of rows) ...
            q, gr = hx[1 : order + 1, :3, :3], gx[1 : order + 1, :3, :3]
            for i in range(3):
                j, k = (i + 1) % 3, (i + 2) % 3
                ops.append((rc[i], q[:, :, j], gr[:, :, k], 1.0, True))
                ops.append((rc[i], q[:, :, k], gr[:, :, j], -1.0, False))
            # ... and last column - Q_m^T gamma_m (subtracted after the sum)
            ops.append((rc[3:], q.permute(2, 0, 1, 3), gx[None, 1 : order + 1, :3, 3], 1.0, True))
            # f_l = gamma_l (the last column of G_l) for l >= 1
            ops.append((wr[1, 1:], gx[1 : order + 1, :3, 3], one, 1.0, True))
            # 2. assembly: tau_l += axial(G_l) = G_l[i+2, i+1] - G_l[i+1, i+2] (tau_K has
            # nothing else), the corrections of W_0
            for i in range(3 if s0 else 0):
                j, k = (i + 1) % 3, i + 2
                post.append((wr[0, order, i], gx[order, k, j], one, 1.0, True))
                if order > 1:
                    post.append((wr[0, 1:order, i], gx[1:order, k, j], one, 1.0, False))
                post.append((wr[0, 1:, i], gx[1 : order + 1, i + 1, k % 3], one, -1.0, False))
            post.append((wr[0, 0], self.rc_sum[:3], one, 1.0, False))
            post.append((wr[1, 0], gp[:3, 3], one, 1.0, True))
            post.append((wr[1, 0], self.rc_sum[3:], one, -1.0, False))
        else:
            post.append((wr[1, 0], gp[:3, 3], one, 1.0, True))
        fused = self.fused
        self.first = _Program(ops, fused, one)
        self.post = _Program(post, fused, one)
        self.zero = self.first.zero + self.post.zero
        if self.can_sweep:
            self._build_sweep()
        # 3. the pairing gq_c = sum_a W_(a+c) . Sh_a, component by component (the first
        # joint's hyper screw is its plain screw alone)
        sh, gq = p.sh_tape, self.gq
        self.acc: Tensor | None = None
        if fused:
            # few ops: acc_(c, k) = sum_a W_(a+c) * Sh_(k, a) (6-vectors), then one sum
            self.acc = acc = self._buf(order + 1, n, 2, 3, p.b)
            wt = self.wr.permute(1, 0, 2, 3)  # (K+1, 2, 3, b)
            pair = [
                (acc[: order + 1 - a, a > 0 :], wt[a:, None], sh[None, a > 0 :, a], 1.0, a == 0)
                for a in range(order + 1)
                if a == 0 or n > 1
            ]
            self.acc_flat = acc.flatten(2, 3)
        else:
            pair = [
                (gq[: order + 1 - a, a > 0 :], wr[c, a:, i, None], sh[None, a > 0 :, a, c, i])
                + (1.0, a + c + i == 0)
                for a in range(order + 1)
                for c in range(2)
                for i in range(3)
                if a == 0 or n > 1
            ]
        self.second = _Program(pair, fused, one)
        self.zero += self.second.zero

    def _build_sweep(self) -> None:
        """3'. (long chunks) The pairing as a sweep of ``Y_k = Ad*_(H^(k)) W`` over the joints.

        ``gq_(k, c) = Y_(k, c) . J_k`` and ``Y_(k+1) = Ad*_(E_k) Y_k`` with the local factor
        ``E_k = exp(J_k dq_k(e))``: ``Ad*_E = I + s ad_J^T + d (ad_J^T)^2`` (``s``, ``d`` the
        series of ``sin dq``, ``1 - cos dq``; a prismatic joint has ``s = dq``, ``d = 0``,
        ``w = 0``), ``ad_J^T (tau, f) = (tau x w + f x v, f x w)``, and in the wrench index
        the series products are correlations, ``Y_l += sum_j s_j (ad^T Y)_(l+j) + ...``.
        Everything a joint touches, (K+1, 2, 5, b) a few times, stays in cache.
        """
        p, order, n, one = self.p, self.order, self.n, self.p.one
        y, ws, u1, u2, gq = self.wr5, self.ws, self.u1, self.u2, self.gq
        self.ws_copy = _Program(
            [
                (ws[:, 0, :3], p.wr, one, 1.0, True),
                (ws[:, 1, :3], p.v, one, 1.0, True),
                (ws[:, :, 3:], ws[:, :, :2], one, 1.0, True),
            ],
            False,
            one,
        )

        def cross(dst: Tensor, a: Tensor, b: Tensor, first: bool) -> list[tuple[Any, ...]]:
            # dst (+)= a x b over the rows (second last axis), rows 0, 1, 2, 0, 1 in a and b
            a1, a2, b1, b2 = a[..., 1:4, :], a[..., 2:5, :], b[..., 1:4, :], b[..., 2:5, :]
            return [(dst, a1, b2, 1.0, first), (dst, a2, b1, -1.0, False)]

        ops: list[tuple[Any, ...]] = []
        for k in range(n):
            w5, v5 = ws[k, 0], ws[k, 1]
            pair = [(gq[:, k], y[0, :, i], w5[i]) for i in range(3)]
            pair += [(gq[:, k], y[1, :, i], v5[i]) for i in range(3)]
            ops += [(*t, 1.0, i == 0) for i, t in enumerate(pair)]
            if k == n - 1 or order == 0:
                continue
            ops.append((y[:, 1:, 3:], y[:, 1:, :2], one, 1.0, True))
            # ad^T (tau, f) = (tau x w, f x w) + (f x v, 0), for tau and f at once
            ops += cross(u1[:, :, :3], y[:, 1:], w5, True)
            ops += cross(u1[0, :, :3], y[1, 1:], v5, False)
            if order > 1:
                ops.append((u1[:, 1:, 3:], u1[:, 1:, :2], one, 1.0, True))
                ops += cross(u2, u1[:, 1:], w5, True) + cross(u2[0], u1[1, 1:], v5, False)
            for j in range(1, order + 1):
                ops.append(
                    (y[:, : order + 1 - j, :3], p.sb[j - 1, k], u1[:, j - 1 :, :3], 1.0, False)
                )
            for j in range(2, order + 1):
                ops.append((y[:, : order + 1 - j, :3], p.cb[j - 1, k], u2[:, j - 2 :], 1.0, False))
        self.sweep_prog = _Program(ops, False, one)

    # -- the backward --------------------------------------------------------------------------

    def run(self, h_from_plan: bool = True, sweep: bool = False) -> None:
        """Cotangent of ``plan.q`` into ``self.gq`` from ``g_h``, ``g_pose`` (and ``h_in``).

        Args:
            h_from_plan: take ``H`` from the plan's ``h`` (its forward's result still there);
                otherwise the caller has written it into ``h_in``.
            sweep: (long chunks) pair by the sweep, reading the plan's buffers after
                :meth:`._plan._Plan.recompute` instead of the tape.
        """
        p, order, hx, gx = self.p, self.order, self.hx, self.gx
        if order > 0 and h_from_plan:
            self.h_in.copy_(p.h)
        if not self.fold:
            self.p_in.copy_(p.prev[self.n] if sweep else p.pose_tape)
            hx[1:, 3:].copy_(hx[1:, :2])
            gx[1:, 3:].copy_(gx[1:, :2])
        if self.zero:
            torch._foreach_zero_(self.zero)
        self.first(zeroed=True)
        torch.sum(self.tauk, 2, out=self.wr[0, : self.tauk.shape[0]])
        if order > 0:
            torch.sum(self.rc.flatten(1, 2), 1, out=self.rc_sum)
        self.post(zeroed=True)
        if sweep:
            self.ws_copy()
            self.sweep_prog()
        else:
            self.second(zeroed=True)
            if self.acc is not None:
                torch.sum(self.acc_flat, 2, out=self.gq)


def adjoint_of(plan: _Plan) -> _Adjoint:
    """The backward workspace bound to ``plan``'s buffers (built on first use, kept on the plan)."""
    if plan._adjoint is None:
        root = None if plan.root is plan else adjoint_of(plan.root)
        with torch.inference_mode(False):
            plan._adjoint = _Adjoint(plan, root)
    return plan._adjoint
