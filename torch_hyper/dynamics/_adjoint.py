"""Hand-written adjoint of one series-RNEA chunk (revolute chains and trees).

The forward is ``_rnea._rnea_series`` run once without autograd recording; it hands over the
operands of its bilinear steps (the rotation inputs ``x_i``, the body velocities ``w_i, v_i``
and the final net wrenches ``nf_i``). This module runs the reverse sweep on plain tensors, with
every gradient accumulated in place and no autograd graph: no node, no zero-filled slice
backward, no stack/unbind or roll copies per op, which were most of the recorded backward's
cost (issue 11's fast-backward standard).

With ``g`` the gradient of the torque series, in the order reverse to the forward:

1. The backward pass (wrenches to torques and to the parent), parents first:
   ``bar nf_i = a_i (x) bar tau_i`` on the moment part, plus the transposed push to the parent,
   ``bar y_f = R_tree^T bar f_p + ([r]x R_tree)^T bar n_p``, ``bar y_n = R_tree^T bar n_p``,
   through the joint rotation ``y = R_J nf_i`` (its adjoint: ``_cauchy._rotate_adjoint``).
2. The net wrench ``[f; n]`` (``_rnea._net_wrench``): with momenta ``L, P`` and the truncated
   cross-product series, ``c = a x b`` has the correlation adjoints
   ``bar a_p = sum_q b_q x g_(p+q)``, ``bar b_q = sum_p g_(p+q) x a_p`` (``_cross_corr``);
   ``D(x)_m = (m+1) x_(m+1)`` has the adjoint ``bar x_(m+1) = (m+1) bar y_m``.
3. The forward pass (velocities and gravity from the parent), children first: through the
   rotation ``R^T [w_p; v_p + w_p x r; g_p]`` and ``w += a qd``.

The gradients w.r.t. the joint series enter only through ``qd`` (the axis term, damping,
armature) and the sine/cosine series ``trig`` of every rotation; the caller differentiates
``qd = D(q)`` and ``trig = (-sin q, 1 - cos q)`` by autograd (a handful of batched ops).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor

from ._cauchy import _rotate_adjoint

if TYPE_CHECKING:
    from ._rnea import RneaConsts

__all__ = ["rnea_adjoint"]


def _rolls(x: Tensor) -> tuple[Tensor, Tensor]:
    """Cyclic component shifts over axis -2: ``(x_(c+1), x_(c+2))`` for ``c`` = 0, 1, 2."""
    return x.roll(-1, -2), x.roll(1, -2)


def _cross_corr(out: Tensor, x: tuple[Tensor, Tensor], g: tuple[Tensor, Tensor], sign: float):
    """``out_p += sign * sum_q x_q x g_(p+q)`` (cross products over axis -2), p = 0..len(out)-1.

    ``x``, ``g``: the two cyclic shifts of the series (``_rolls``), at least len(out)
    coefficients each; ``(x x g)_c = x_(c+1) g_(c+2) - x_(c+2) g_(c+1)``.
    """
    x1, x2 = x
    g1, g2 = g
    top = out.shape[0] - 1
    for p in range(top + 1):
        acc = out[p]
        for q in range(top - p + 1):
            acc.addcmul_(x1[q], g2[p + q], value=sign)
            acc.addcmul_(x2[q], g1[p + q], value=-sign)


def net_wrench_adjoint(
    gnf: Tensor, w: Tensor, v: Tensor, spatial: Tensor, gravity_wrench: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """Adjoint of ``_rnea._net_wrench`` w.r.t. (w, v, g).

    Args:
        gnf: (fo+1, *J, 2, 3, B) gradient of the net wrench ``[f; n]``.
        w, v: (lo+1, *J, 3, B) the body velocity series (lo = fo + 1).
        spatial: (*J, 6, 6); gravity_wrench: (*J, 6, 3).

    Returns:
        (gw, gv, gg), each (lo+1, *J, 3, B).
    """
    fo = gnf.shape[0] - 1
    gf, gn = gnf.unbind(-3)
    gdmom = torch.cat([gn, gf], -2)  # the gradient of D(momentum) - gravity_wrench g
    mom = torch.matmul(spatial[..., :3], w) + torch.matmul(spatial[..., 3:], v)
    ang, lin = mom[: fo + 1].split(3, -2)
    # D's adjoint: slot m+1 of the momentum gets (m+1) times slot m of its derivative
    scale = torch.arange(1, fo + 2, dtype=gnf.dtype, device=gnf.device)
    gmom = torch.empty_like(mom)
    gmom[0].zero_()
    torch.mul(gdmom, scale.reshape((-1,) + (1,) * (gdmom.ndim - 1)), out=gmom[1:])
    g_ang, g_lin = gmom[: fo + 1].split(3, -2)
    r_w, r_v, r_ang, r_lin = (_rolls(x[: fo + 1]) for x in (w, v, ang, lin))
    r_gn, r_gf = _rolls(gn), _rolls(gf)
    # n = ... + w x L + v x P, f = ... + w x P
    _cross_corr(g_ang, r_w, r_gn, -1.0)
    _cross_corr(g_lin, r_v, r_gn, -1.0)
    _cross_corr(g_lin, r_w, r_gf, -1.0)
    gw = torch.matmul(spatial[..., :3].mT, gmom)
    gv = torch.matmul(spatial[..., 3:].mT, gmom)
    _cross_corr(gw[: fo + 1], r_ang, r_gn, 1.0)
    _cross_corr(gw[: fo + 1], r_lin, r_gf, 1.0)
    _cross_corr(gv[: fo + 1], r_lin, r_gn, 1.0)
    gg = torch.zeros_like(w)
    torch.matmul(-gravity_wrench.mT, gdmom, out=gg[: fo + 1])
    return gw, gv, gg


def rnea_adjoint(
    gtau: Tensor,
    trig_all: Tensor,
    saved: dict[str, list[Tensor]],
    cst: RneaConsts,
    batch_bodies: bool,
) -> tuple[Tensor, Tensor]:
    """Gradients of a revolute series-RNEA chunk w.r.t. its joint-rate and rotation series.

    Args:
        gtau: (fo+1, n, B) gradient of the torque series.
        trig_all: (lo+1, 2, n, B) the rotation series (``-sin q``, ``1 - cos q``), lo = fo+1.
        saved: the forward's operands (``_rnea._rnea_series(save=...)``): per body ``x`` the
            rotation input (lo+1, 3 or 1, 3, B), ``w``, ``v`` (lo+1, 3, B), ``nf`` the final
            net wrench (fo+1, 2, 3, B).
        cst: model constants (every joint revolute).
        batch_bodies: whether the net wrenches were computed batched over the bodies.

    Returns:
        (gqd, gtrig): (lo+1, n, B) w.r.t. ``qd = D(q)`` and (lo+1, 2, n, B) w.r.t. ``trig_all``.
    """
    fo = gtau.shape[0] - 1
    lo = fo + 1
    n, b = gtau.shape[1], gtau.shape[2]
    gtau = gtau.contiguous()
    gqd = gtau.new_zeros((lo + 1, n, b))
    gtrig = gtau.new_zeros((lo + 1, 2, n, b))
    xs, nfs = saved["x"], saved["nf"]

    # 1. the backward pass, parents first (a parent's wrench gradient is complete before its
    # children read it)
    gnf: list[Tensor] = []
    for i in range(n):
        a = cst.axis[i]
        gn = gtau.new_zeros((fo + 1, 2, 3, b))
        gn[:, 1] = a[None, :, None] * gtau[:, i, None, :]  # tau_i = a . n_i
        if cst.use_damping:
            gqd[: fo + 1, i].add_(gtau[:, i], alpha=float(cst.damping[i]))
        if cst.use_armature:
            k = torch.arange(1, fo + 2, dtype=gtau.dtype, device=gtau.device)[:, None]
            gqd[1 : fo + 2, i].addcmul_(gtau[:, i], k, value=float(cst.armature[i]))
        p = cst.parent[i]
        if p >= 0:
            grf, grn = gnf[p].unbind(1)
            t0, t1 = cst.bwd_tree[i, :3], cst.bwd_tree[i, 3:]
            gy = torch.stack(
                [torch.matmul(t0.mT, grf) + torch.matmul(t1.mT, grn), torch.matmul(t0.mT, grn)],
                1,
            )
            m_uu = torch.cat([-cst.bwd_axis[i, :3], cst.bwd_axis[i, 3:]])
            gx, gt = _rotate_adjoint(gy, nfs[i], trig_all[: fo + 1, :, i], None, m_uu, (True, True))
            assert gx is not None and gt is not None
            gn += gx
            gtrig[: fo + 1, :, i] += gt
        gnf.append(gn)

    # 2. the net wrenches
    ws, vs = saved["w"], saved["v"]
    if batch_bodies:
        gw_all, gv_all, gg_all = net_wrench_adjoint(
            torch.stack(gnf, 1), torch.stack(ws, 1), torch.stack(vs, 1), cst.spatial,
            cst.gravity_wrench,
        )
        gws, gvs, ggs = list(gw_all.unbind(1)), list(gv_all.unbind(1)), list(gg_all.unbind(1))
    else:
        gws, gvs, ggs = [], [], []
        for i in range(n):
            gw, gv, gg = net_wrench_adjoint(
                gnf[i], ws[i], vs[i], cst.spatial[i], cst.gravity_wrench[i]
            )
            gws.append(gw)
            gvs.append(gv)
            ggs.append(gg)

    # 3. the forward pass, children first
    for i in range(n - 1, -1, -1):
        a = cst.axis[i]
        gw, gv, gg = gws[i], gvs[i], ggs[i]
        gqd[:, i] += (gw * a[None, :, None]).sum(1)  # w_i += a qd_i
        p = cst.parent[i]
        trig = trig_all[:, :, i]
        m_y, m_uu = cst.fwd[i, :3], cst.fwd[i, 3:]
        if p < 0:  # the base: w = v = 0, only gravity is rotated
            _, gt = _rotate_adjoint(gg[:, None], xs[i], trig, m_y, m_uu, (False, True))
        else:
            gy = torch.stack([gw, gv, gg], 1)
            gx, gt = _rotate_adjoint(gy, xs[i], trig, m_y, m_uu, (True, True))
            assert gx is not None
            gwp, gvr, ggp = gx.unbind(1)
            gws[p] = gws[p] + gwp + torch.matmul(cst.neg_skew_r[i].mT, gvr)  # v_p + w_p x r
            gvs[p] = gvs[p] + gvr
            ggs[p] = ggs[p] + ggp
        assert gt is not None
        gtrig[:, :, i] += gt
    return gqd, gtrig
