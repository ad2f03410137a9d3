"""Hand-derived adjoint (reverse mode) of the buffered Theorem-2 plan, in the same buffer style.

Given the cotangents ``G = dL/dh`` (coefficients 1..K of the top rows of ``h``) and
``dL/dP_n`` of the plain pose, one chunk of :class:`._plan._Plan` is differentiated stage by
stage, in reverse (the letters are those of :meth:`._plan._Plan.run`):

E. The truncated ordered product ``H^(k) = H^(k-1) (I + A_k)`` (eq. (48)), whose coefficient m
   is ``H_m + A_m + sum_p H_p A_(m-p)``: its adjoint is a correlation in the series index,
   ``dA_(k,r) = G_r + sum_p H^(k-1)_p^T G_(p+r)`` and ``G_p <- G_p + sum_r G_(p+r) A_(k,r)^T``
   (rotation columns only: the bottom row of every ``A`` is zero). The partial products
   ``H^(k-1)`` (rotation blocks) come from the tape: written by the forward, or rerun.
D. ``A_(k,r) = s_r J_k + d_r J_k^2`` gives ``ds, dd, dJ, dJ^2``; the series ``s = sin x``,
   ``d = 1 - cos x`` of the nilpotent increment have the linearisation ``ds = (1 - d) dx``,
   ``dd = s dx``, so ``dx_i = ds_i + sum_r (s_r dd_(i+r) - d_r ds_(i+r))`` (a correlation
   again; prismatic joints have ``s = dx``, ``d = 0``).
C. ``J = [(w x) | c x w]``, ``J^2 = [w w^T - I | w x v]`` with ``[w | c] = P_(k-1) [u, p]``:
   the adjoints of skew, outer and cross products, then ``dP_(k-1) += [dw | dc] [u, p]^T``.
B. The plain pose chain ``P_k = P_(k-1) x_k``: the usual reverse sweep.
A. ``x_k = [I|0] + sin q X1 + (1 - cos q) X2 + q X3``: ``dq0 = <dx, cos q X1 + sin q X2 + X3>``.

Only the joint coefficients are differentiated; the chain geometry is a constant here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from ._ops import _cross_ops, _Fma, _run_cross, _run_cross_add

if TYPE_CHECKING:
    from ._plan import _Plan

_Op = tuple[Tensor, Tensor, Tensor]

#: from this many lanes on, the product's adjoint runs joint by joint in cache and the inner
#: products ``<dA_r, [J | J^2]>`` as 12 fused multiply-adds straight into ``[ds | dd]`` (2.2x
#: faster than a product temporary and a reduction at 2048 lanes); below it, where the op count
#: dominates, the factors and contractions run once over all joints and the whole product
#: sweep is one ordered fused call (:meth:`_Adjoint._build_fused_product`). The screw and pose
#: sweeps are one fused call on a plan with ``fused`` set (``b < _plan.FUSE_LANES``).
DOT_FMA_LANES = 512


class _Adjoint:
    """Backward workspace of one :class:`._plan._Plan` (reads the plan's forward buffers).

    Inputs are written by the caller into ``g_h`` (K, 3, 4, b) and ``g_pose`` (3, 4, b); after
    :meth:`run` the cotangent of ``plan.q`` is in ``gq`` (K+1, n, b). The plan's buffers must
    hold the forward of the same chunk, run with ``tape=True``.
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
        self.gprev = buf(n + 1, 3, 4, b)
        self.g_pose = self.gprev[n]
        self.gx = buf(n, 3, 4, b)
        # A: <dx, X_m> for the constant X1, X2 (and X3) of every joint as one batched product
        cst = plan.cst
        xs = [cst.x1, cst.x2] + ([] if cst.all_revolute else [cst.x3])
        self.xs = torch.stack(xs, 1).flatten(2)  # (n, m, 12)
        self.e_all = buf(n, len(xs), b)
        self.gx_flat = self.gx.flatten(1, 2)  # (n, 12, b)
        self.e = [self.e_all[:, m] for m in range(len(xs))]
        if order > 0:
            self.g_h = buf(order, 3, 4, b)
            self._build_product()
            self._build_series()
            self._build_screws()
        self._build_poses()
        if order > 0 and plan.fused:
            self._build_fused_screws_poses()

    # -- construction --------------------------------------------------------------------------

    def _buf(self, *shape: int) -> Tensor:
        """A zero buffer, or (a slot's adjoint) the root adjoint's buffer in allocation order."""
        if self._root is self:
            out = torch.zeros(shape, dtype=self.p.dtype, device=self.p.device)
        else:
            out = self._root._bufs[len(self._bufs)]
        self._bufs.append(out)
        return out

    def _build_product(self) -> None:
        """E: ping-pong buffers for ``G`` and the correlation views of every joint.

        Two layouts, by lane count. From :data:`DOT_FMA_LANES` lanes on, everything of one
        joint (its factor ``A_k``, ``dA_k`` and the contractions of ``dA_k`` with
        ``[J_k, J_k^2]`` and ``[s_k, d_k]``) is done while its (K, 3, 4, b) blocks are in cache:
        over all joints at once the same ops ran 2x slower at b = 2048. Below it the op count
        dominates, so ``A_k`` and ``dA_k`` get one (n, K, 3, 4, b) buffer each and the factors
        and both contractions run once for all joints (about 50 ops fewer per chunk at n = 7).
        """
        p, order, n, b = self.p, self.order, self.n, self.p.b
        buf = self._buf
        self.g_alt = buf(order, 3, 4, b)
        self.dot_fma = b >= DOT_FMA_LANES
        self.batched = not self.dot_fma
        # [s | d] of every joint, (n, K, 2, b), and the cotangents [ds | dd], [dJ | dJ^2]
        self.sd = buf(n, order, 2, b)
        self.gsd = buf(n, order, 2, b)
        self.gjj = buf(n, 2, 3, 4, b)
        self.s_t, self.d_t = self.sd[:, :, 0], self.sd[:, :, 1]
        self.gs, self.gd = self.gsd[:, :, 0], self.gsd[:, :, 1]
        self.g_j, self.g_j2 = self.gjj[:, 0], self.gjj[:, 1]
        self.sd_src = ((self.s_t, p.sb.permute(1, 0, 2)), (self.d_t, p.cb.permute(1, 0, 2)))
        if self.batched:
            ga_all, ak_all = buf(n, order, 3, 4, b), buf(n, order, 3, 4, b)
            self.ga_all, self.ak_all = ga_all, ak_all
            self.tmp2 = buf(n, order, 2, 3, 4, b)
            jj = p.jj.unflatten(2, (2, 4))  # (n, 3, 2, 4, b)
            # A_k = s J + d J^2 for all joints, orders 1..K-1 (the G update never reads A_K);
            # d_1 = 0
            km = order - 1
            self.ak_ops = (
                (ak_all[:, :km], self.s_t[:, :km, None, None, :], jj[:, None, :, 0]),
                (ak_all[:, 1:km], self.d_t[:, 1:km, None, None, :], jj[:, None, :, 1]),
            )
            # [ds | dd]_r = <dA_r, [J | J^2]>, reduced over the 3x4 block
            self.dot_args = (ga_all[:, :, None], jj.permute(0, 2, 1, 3, 4)[:, None])
            # [dJ | dJ^2] = sum_r [s_r | d_r] dA_r
            sd6 = self.sd[:, :, :, None, None, :]
            self.gjj_first = (sd6[:, 0], ga_all[:, 0, None])
            self.gjj_ops = _Fma(
                [(self.gjj, sd6[:, r], ga_all[:, r, None]) for r in range(1, order)]
            )
            # G after each joint but the first, for the whole sweep as one ordered call
            # G as each joint receives it, by joint: g_k[n-1] is the input, joint k writes
            # g_k[k-1]; dA = G + ... is then one add over all joints after the sweep
            self.g_k = buf(n, order, 3, 4, b)
            self.g_h = self.g_k[n - 1]
        else:
            self.ga, self.ak = buf(order, 3, 4, b), buf(order, 3, 4, b)
            self.tmp2 = buf(1)
        bufs = (self.g_h, self.g_alt)
        # per joint, last first: (k, dst, (J_k, J_k^2), s_k, d_k, [J|J^2] as (2, 3, 4, b),
        # [s|d] as (K, 2, 1, 1, b), the first term of each correlation, the other terms, the
        # slots the first terms miss, the sources of the first terms). The first term is
        # written out of place from ``src`` (no full copy); the slots it misses are copied.
        self.e_steps: list[tuple[Any, ...]] = []
        for t, k in enumerate(range(n - 1, -1, -1)):
            src, dst = bufs[t % 2], bufs[(t + 1) % 2]
            ga = self.ga_all[k] if self.batched else self.ga
            ak = self.ak_all[k] if self.batched else self.ak
            jk = p.jj[k].unflatten(1, (2, 4)).permute(1, 0, 2, 3)
            sdk = self.sd[k, :, :, None, None, :]
            to_a: list[_Op] = []
            to_g: list[_Op] = []
            rest: list[tuple[Tensor, Tensor]] = [(ga, src)]
            if k > 0 and order > 1:
                hk = p.htape[k - 1]
                to_a = [
                    (ga[: order - q], hk[q - 1, i, None, :, None, :], src[q:, i, None, :, :])
                    for q in range(1, order)
                    for i in range(3)
                ]
                to_g = [
                    (
                        dst[: order - r, :, :3],
                        src[r:, :, j, None, :],
                        ak[r - 1, None, None, :, j, :],
                    )
                    for r in range(1, order)
                    for j in range(4)
                ]
                rest = [
                    (ga[order - 1], src[order - 1]),
                    (dst[:, :, 3], src[:, :, 3]),
                    (dst[order - 1, :, :3], src[order - 1, :, :3]),
                ]
            elif k > 0:
                rest = [(ga, src), (dst, src)]
            first = (src[: order - 1], src[: order - 1, :, :3])
            # for A_k = s J + d J^2 at orders 1..K-1 (the G update never reads A_K); d_1 = 0
            km = order - 1
            sk = (self.sd[k, :km, 0, None, None, :], ak[:km])
            dk = (self.sd[k, 1:km, 1, None, None, :], ak[1:km])
            jjk = (p.jj[k, :, :4], p.jj[k, :, 4:])
            g = self.gjj[k]  # [dJ | dJ^2] = sum_r [s_r | d_r] dA_r
            to_gjj = _Fma([(g, sdk[r], ga[r, None]) for r in range(1, order)])
            gsdk, ij = self.gsd[k], [(i, j) for i in range(3) for j in range(4)]
            dots = [(gsdk, ga[:, None, i, j], jk[:, i, j]) for i, j in ij]
            gjj0 = (g, sdk[0], ga[0, None])
            steps = (_Fma(to_a[1:]), _Fma(to_g[1:]), to_gjj, dots[0], _Fma(dots[1:]), gjj0)
            self.e_steps.append(
                (k, dst, jjk, sk, dk, jk, sdk, ga, ak, to_a[:1], to_g[:1], steps, rest, first)
            )
        if self.batched:
            self._build_fused_product()

    def _build_fused_product(self) -> None:
        """E of a small chunk as one ordered call into the zeroed ``ak_all``, ``ga_all``, ``g_k``.

        The factors of all joints, then joint by joint (last first) the terms of ``dA_k - G``
        and ``G' = G + ...`` of the per-joint layout, each joint's ``G'`` in its own slot of
        ``g_k`` (a zeroed destination instead of a copy); :meth:`_run_product` then adds
        ``G`` to ``dA`` of all joints at once.
        """
        p, order, n, one = self.p, self.order, self.n, self.p.one
        ops: list[tuple[Any, ...]] = list(self.ak_ops)
        for k in range(n - 1, 0, -1):
            src, dst, ga, ak = self.g_k[k], self.g_k[k - 1], self.ga_all[k], self.ak_all[k]
            hk = p.htape[k - 1]
            ops += [
                (ga[: order - q], hk[q - 1, i, None, :, None, :], src[q:, i, None, :, :])
                for q in range(1, order)
                for i in range(3)
            ]
            ops.append((dst, src, one))
            ops += [
                (dst[: order - r, :, :3], src[r:, :, j, None, :], ak[r - 1, None, None, :, j, :])
                for r in range(1, order)
                for j in range(4)
            ]
        self.e_fused = _Fma(ops)
        self.e_zero = [self.ak_all, self.ga_all, self.g_k[: n - 1]]

    def _build_series(self) -> None:
        """D: the correlation of the series' linearisation."""
        order, n, b = self.order, self.n, self.p.b
        self.corr = self._buf(n, order, b)
        self.gq_hi = self.gq[1:].permute(1, 0, 2)  # (n, K, b) view of the output
        s_t, d_t, gs, gd, corr = self.s_t, self.d_t, self.gs, self.gd, self.corr
        self.corr_ops: list[tuple[Tensor, Tensor, Tensor, float]] = []
        for r in range(1, order):
            self.corr_ops.append((corr[:, : order - r], s_t[:, r - 1, None, :], gd[:, r:], 1.0))
            if r >= 2:  # d_1 = 0
                self.corr_ops.append(
                    (corr[:, : order - r], d_t[:, r - 1, None, :], gs[:, r:], -1.0)
                )
        self.corr_fused = _Fma(self.corr_ops)

    def _build_screws(self) -> None:
        """C: adjoints of the skew, outer and cross products of the current screws."""
        p, n, b = self.p, self.n, self.p.b
        buf = self._buf
        gj, gj2 = self.g_j, self.g_j2
        self.gv, self.gc, self.gwr = buf(n, 3, b), buf(n, 3, b), buf(n, 3, b)
        self.sym = buf(n, 3, 3, b)
        gwr = self.gwr
        # (w x) = [[0, -w2, w1], [w2, 0, -w0], [-w1, w0, 0]]
        self.skew_ops = [
            (gwr[:, 0], gj[:, 2, 1], gj[:, 1, 2]),
            (gwr[:, 1], gj[:, 0, 2], gj[:, 2, 0]),
            (gwr[:, 2], gj[:, 1, 0], gj[:, 0, 1]),
        ]
        wr, v, cp = p.wr, p.v, p.cp
        self.outer_ops = [(self.sym[:, :, l], wr[:, l, None, :]) for l in range(3)]
        gu = gj2[:, :, 3]
        self.cross_gv = _cross_ops(self.gv, gu, wr)  # from w x v
        self.cross_gw_u = _cross_ops(gwr, v, gu)
        self.cross_gc = _cross_ops(self.gc, wr, self.gv)  # from v = c x w
        self.cross_gw_v = _cross_ops(gwr, self.gv, cp)
        self.gw = gwr if p.cst.all_revolute else buf(n, 3, b)

    def _build_poses(self) -> None:
        """B: reverse-sweep views of the plain pose chain."""
        p, n = self.p, self.n
        self.b_ops = []
        for k in range(n, 1, -1):
            g, t, xk, gt = self.gprev[k], p.prev[k - 1], p.x[k - 1], self.gprev[k - 1]
            to_x = [(t[i, :3, None, :], g[i, None, :, :]) for i in range(3)]
            to_t = [(g[:, j, None, :], xk[None, :, j, :]) for j in range(4)]
            to_t_fma = _Fma([(gt[:, :3], x, y) for x, y in to_t])
            to_x_fma = _Fma([(self.gx[k - 1], x, y) for x, y in to_x[1:]])
            self.b_ops.append((self.gx[k - 1], to_x[0], to_x_fma, to_t_fma, gt[:, 3], g[:, 3]))

    def _build_fused_screws_poses(self) -> None:
        """C and B of a small chunk as one ordered call into zeroed destinations.

        The same terms as :meth:`_run_screws` and :meth:`_run_poses`, every set (``out=``,
        copy) written as an accumulation into a destination zeroed first.
        """
        cst, one = self.p.cst, self.p.one
        gj, gv, gc, gwr = self.g_j, self.gv, self.gc, self.gwr
        g_ww = self.g_j2[:, :, :3]
        ops: list[tuple[Any, ...]] = []
        for dst, a, b in self.skew_ops:
            ops += [(dst, a, one), (dst, b, one, -1.0)]
        ops += [(self.sym, g_ww, one), (self.sym, g_ww.transpose(1, 2), one)]
        ops += [(gwr, x, y) for x, y in self.outer_ops]
        ops.append((gv, gj[:, :, 3], one))
        for cross in (self.cross_gv, self.cross_gw_u, self.cross_gc, self.cross_gw_v):
            ops += [t for d, a1, b2, a2, b1 in cross for t in ((d, a1, b2), (d, a2, b1, -1.0))]
        zero = [gwr, self.sym, gv, gc, self.gprev[: self.n], self.gx]
        if not cst.all_revolute:
            revf = cst.revf[:, None, None]
            ops += [(self.gw, gwr, revf), (self.gw, gv, 1.0 - revf)]
            zero.append(self.gw)
        vec = cst.vec
        g_pk = self.gprev[: self.n]
        ops.append((g_pk, self.gw[:, :, None, :], vec[:, None, :, 0, None]))
        ops.append((g_pk, gc[:, :, None, :], vec[:, None, :, 1, None]))
        for gxk, to_x0, to_x, to_t, gt3, g3 in self.b_ops:
            ops += [(gxk, *to_x0), *to_x.ops, *to_t.ops, (gt3, g3, one)]
        ops.append((self.gx[0], self.gprev[1], one))
        self.cb_zero, self.cb_fused = zero, _Fma(ops)

    # -- the backward --------------------------------------------------------------------------

    def run(self) -> None:
        """Cotangent of ``plan.q`` into ``self.gq`` from ``self.g_h`` and ``self.g_pose``."""
        if self.order > 0:
            self._run_product()
            self._run_series()
            if self.p.fused:
                torch._foreach_zero_(self.cb_zero)
                self.cb_fused()
                self._run_local_factors()
                return
            self._run_screws()
        else:
            self.gprev[: self.n].zero_()
        self._run_poses()
        self._run_local_factors()

    def _run_product(self) -> None:
        for dst, src in self.sd_src:
            dst.copy_(src)
        batched, gjj = self.batched, self.gjj
        if batched:
            torch._foreach_zero_(self.e_zero)
            self.e_fused()
            self.ga_all.add_(self.g_k)
            torch.mul(*self.dot_args, out=self.tmp2)
            torch.sum(self.tmp2, dim=(3, 4), out=self.gsd)
            torch.mul(*self.gjj_first, out=gjj)
            self.gjj_ops()
            return
        if batched:
            (a0, s0, j0), (a1, d1, j1) = self.ak_ops
            torch.mul(s0, j0, out=a0)
            if self.order > 1:
                a1.addcmul_(d1, j1)
        for step in self.e_steps:
            k, _, (jm, j2), sk, dk, jk, sdk, ga, ak, to_a, to_g, more, rest, first = step
            more_a, more_g, more_gjj, dot0, more_dots, gjj0 = more
            if to_a:
                tgt, x, y = to_a[0]
                torch.addcmul(first[0], x, y, out=tgt)
                more_a()
            if to_g:
                if not batched:
                    torch.mul(sk[0], jm, out=sk[1])  # A_k = s J + d J^2
                    dk[1].addcmul_(dk[0], j2)
                tgt, x, y = to_g[0]
                torch.addcmul(first[1], x, y, out=tgt)
                more_g()
            for d, src in rest:
                d.copy_(src)
            if not batched:
                # [ds | dd]_r = <dA_r, [J | J^2]>, then [dJ | dJ^2] = sum_r [s_r | d_r] dA_r
                torch.mul(dot0[1], dot0[2], out=dot0[0])
                more_dots()
                if k > 0:  # the first screw is a constant (P_0 = I): its dJ stays zero
                    torch.mul(gjj0[1], gjj0[2], out=gjj0[0])
                    more_gjj()
        if batched:
            torch.mul(*self.dot_args, out=self.tmp2)
            torch.sum(self.tmp2, dim=(3, 4), out=self.gsd)
            torch.mul(*self.gjj_first, out=gjj)
            self.gjj_ops()

    def _run_series(self) -> None:
        p = self.p
        first = True
        if p.fused:  # one call into the zeroed correlation
            self.corr.zero_()
            self.corr_fused()
        for tgt, x, y, value in [] if p.fused else self.corr_ops:
            if first:  # the first op covers slots 0..K-2; slot K-1 stays zero
                torch.mul(x, y, out=tgt)
                first = False
            else:
                tgt.addcmul_(x, y, value=value)
        if not p.cst.all_revolute:
            self.corr.mul_(p.cst.revf[:, None, None])  # prismatic: dx = ds
        torch.add(self.gs, self.corr, out=self.gq_hi)

    def _run_screws(self) -> None:
        cst = self.p.cst
        for dst, a, b in self.skew_ops:
            torch.sub(a, b, out=dst)
        g_ww = self.g_j2[:, :, :3]
        torch.add(g_ww, g_ww.transpose(1, 2), out=self.sym)
        for x, y in self.outer_ops:
            self.gwr.addcmul_(x, y)
        self.gv.copy_(self.g_j[:, :, 3])
        _run_cross_add(self.cross_gv)
        _run_cross_add(self.cross_gw_u)
        _run_cross(self.cross_gc)
        _run_cross_add(self.cross_gw_v)
        if not cst.all_revolute:
            # wr = w revf and v += w (1 - revf): a prismatic joint's J = [0 | w]
            torch.mul(self.gwr, cst.revf[:, None, None], out=self.gw)
            self.gw.addcmul_(self.gv, (1.0 - cst.revf)[:, None, None])
        vec = cst.vec
        g_pk = self.gprev[: self.n]
        torch.mul(self.gw[:, :, None, :], vec[:, None, :, 0, None], out=g_pk)
        g_pk.addcmul_(self.gc[:, :, None, :], vec[:, None, :, 1, None])

    def _run_poses(self) -> None:
        for gxk, to_x0, to_x, to_t, gt3, g3 in self.b_ops:
            torch.mul(*to_x0, out=gxk)
            to_x()
            to_t()
            gt3.add_(g3)
        self.gx[0].copy_(self.gprev[1])

    def _run_local_factors(self) -> None:
        p, cst, e = self.p, self.p.cst, self.e
        gq0 = self.gq[0]
        torch.bmm(self.xs, self.gx_flat, out=self.e_all)
        if p.fused:  # omc0 holds cos q
            torch.mul(e[0], p.omc0, out=gq0)
        else:
            torch.addcmul(e[0], e[0], p.omc0, value=-1.0, out=gq0)  # cos q = 1 - (1 - cos q)
        gq0.addcmul_(e[1], p.sin0)
        if not cst.all_revolute:
            gq0.add_(e[2])


def adjoint_of(plan: _Plan) -> _Adjoint:
    """The backward workspace bound to ``plan``'s buffers (built on first use, kept on the plan)."""
    if plan._adjoint is None:
        root = None if plan.root is plan else adjoint_of(plan.root)
        with torch.inference_mode(False):
            plan._adjoint = _Adjoint(plan, root)
    return plan._adjoint
