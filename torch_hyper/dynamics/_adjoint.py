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

from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from .._series import _pair_index

if TYPE_CHECKING:
    from ._consts import RneaConsts

__all__ = ["rnea_adjoint"]


# Operands with at most this many elements per coefficient take the gathered form of each
# correlation (all coefficient pairs in one batched op; op count dominates there), longer ones
# a loop over the pairs with in-place accumulation (memory traffic dominates).
SMALL = 4096


def _rotation_adjoint(hm: Tensor, x: Tensor, trig: Tensor) -> tuple[Tensor, Tensor]:
    """Adjoint of a joint rotation ``y = m x + sum_k trig_k (M_k x)`` (``_cauchy._rotate``).

    Args:
        hm: (L+1, 3, R, 3, B) the images of the output gradient g on axis 1 (any strides):
            ``[m^T g; M_0^T g; M_1^T g]``; its first image is overwritten (it holds the result).
        x: (L+1, R, 3, B) the rotation's input series.
        trig: (L+1, 2, B) the two scalar series.

    Returns:
        (gx, gt): (L+1, R, 3, B) ``gx_q = m^T g_q + sum_p sum_k trig_p[k] M_k^T g_(p+q)`` and
        (L+1, 2, B) ``gt_p[k] = sum_q <M_k^T g_(p+q), x_q>`` (sum over R and components).
    """
    order = hm.shape[0] - 1
    gx = hm[:, 0]
    h = hm[:, 1:]  # (L+1, 2, R, 3, B)
    if x[0].numel() <= SMALL:
        pi, qi, si = _pair_index(order, hm.device)
        hs = h.index_select(0, si)
        prod = (hs * x.index_select(0, qi).unsqueeze(1)).flatten(2, 3).sum(2)  # (pairs, 2, B)
        gt = prod.new_zeros((order + 1,) + prod.shape[1:]).index_add_(0, pi, prod)
        tp = trig.index_select(0, pi)[:, :, None, None, :]
        terms = torch.addcmul(hs[:, 0] * tp[:, 0], hs[:, 1], tp[:, 1])
        return gx.index_add(0, qi, terms), gt
    gt = hm.new_empty((order + 1, 2, hm.shape[-1]))
    for p in range(order + 1):
        for k in range(2):
            buf = h[p, k] * x[0]
            for q in range(1, order + 1 - p):
                buf.addcmul_(h[p + q, k], x[q])
            torch.sum(buf, (0, 1), out=gt[p, k])
    t0, t1 = trig.unbind(1)
    for q in range(order + 1):
        acc = gx[q]
        for p in range(order + 1 - q):
            acc.addcmul_(h[p + q, 0], t0[p])
            acc.addcmul_(h[p + q, 1], t1[p])
    return gx, gt


def _cross_corr(
    out: Tensor,
    x: tuple[Tensor, Tensor],
    g: tuple[Tensor, Tensor],
    signs: tuple[float, float],
) -> None:
    """``out_p += s_1 sum_q x1_q g2_(p+q) + s_2 sum_q x2_q g1_(p+q)``, p = 0..len(out)-1.

    With ``x = (x_(c+1), x_(c+2))`` and ``g = (g_(c+1), g_(c+2))`` (cyclic component shifts on
    axis -2) and signs ``(s, -s)`` this is ``s sum_q x_q x g_(p+q)`` (cross products:
    ``(x x g)_c = x_(c+1) g_(c+2) - x_(c+2) g_(c+1)``). Both operands have at least len(out)
    coefficients.
    """
    x1, x2 = x
    g1, g2 = g
    top = out.shape[0] - 1
    for p in range(top + 1):
        acc = out[p]
        for q in range(top - p + 1):
            acc.addcmul_(x1[q], g2[p + q], value=signs[0])
            acc.addcmul_(x2[q], g1[p + q], value=signs[1])


def net_wrench_adjoint(gnf: Tensor, kept: list[Tensor], adj_wrench: Tensor) -> Tensor:
    """Adjoint of ``_rnea._net_wrench`` w.r.t. (w, v, g).

    Args:
        gnf: (fo+1, *J, 2, 3, B) gradient of the net wrench ``[f; n]``.
        kept: ``[w, v]``, (lo+1, *J, 3, B) each: the body velocity series (lo = fo + 1).
        adj_wrench: (*J, 9, 12) (``RneaConsts.adj_wrench``).

    Returns:
        (lo+1, *J, 3, 3, B): ``[gw, gv, gg]`` on axis -3.
    """
    fo = gnf.shape[0] - 1
    gf, gn = gnf.unbind(-3)
    # one operand for the final GEMM: [gradient of the momentum; of its derivative (slots
    # 0..fo; the top slot zero)]
    gin = gnf.new_empty((fo + 2,) + gnf.shape[1:-3] + (12, gnf.shape[-1]))
    gmom, gdmom = gin[..., :6, :], gin[..., 6:, :]
    gdmom[: fo + 1, ..., :3, :] = gn
    gdmom[: fo + 1, ..., 3:, :] = gf
    gdmom[fo + 1 :].zero_()
    # D's adjoint: slot m+1 of the momentum gets (m+1) times slot m of its derivative
    scale = torch.arange(1, fo + 2, dtype=gnf.dtype, device=gnf.device)
    gmom[0].zero_()
    torch.mul(gdmom[: fo + 1], scale.reshape((-1,) + (1,) * (gdmom.ndim - 1)), out=gmom[1:])
    g_ang, g_lin = gmom[: fo + 1].split(3, -2)
    # the momentum's first fo+1 slots (the cross products are truncated there), recomputed
    # rather than kept: keeping it and the shifted operands doubled the memory the forward
    # holds, for no gain in time (iiwa 7, B = 1e4 and 1e5)
    w, v = (x[: fo + 1] for x in kept)
    spatial = adj_wrench[..., :6, :6].mT
    ang, lin = (torch.matmul(spatial[..., :3], w) + torch.matmul(spatial[..., 3:], v)).split(3, -2)
    r_w, r_v, r_ang, r_lin, r_gn, r_gf = (
        (x.roll(-1, -2), x.roll(1, -2)) for x in (w, v, ang, lin, gn, gf)
    )
    # n = ... + w x L + v x P, f = ... + w x P
    _cross_corr(g_ang, r_w, r_gn, (-1.0, 1.0))
    _cross_corr(g_lin, r_v, r_gn, (-1.0, 1.0))
    _cross_corr(g_lin, r_w, r_gf, (-1.0, 1.0))
    out = torch.matmul(adj_wrench, gin).unflatten(-2, (3, 3))
    gw, gv = out[..., 0, :, :], out[..., 1, :, :]
    _cross_corr(gw[: fo + 1], r_ang, r_gn, (1.0, -1.0))
    _cross_corr(gw[: fo + 1], r_lin, r_gf, (1.0, -1.0))
    _cross_corr(gv[: fo + 1], r_lin, r_gn, (1.0, -1.0))
    return out


def rnea_adjoint(
    gtau: Tensor, trig_all: Tensor, saved: dict[str, Any], cst: RneaConsts, gravity: bool
) -> tuple[Tensor, Tensor]:
    """Gradients of a revolute series-RNEA chunk w.r.t. its joint-rate and rotation series.

    Args:
        gtau: (fo+1, n, B) gradient of the torque series.
        trig_all: (lo+1, 2, n, B) the rotation series (``-sin q``, ``1 - cos q``), lo = fo+1.
        saved: the forward's operands (``_rnea._rnea_series(save=...)``): per body ``x`` the
            rotation input (lo+1, 3 or 1, 3, B) and ``nf`` the final net wrench
            (fo+1, 2, 3, B); ``wrench_in`` the ``[w, v]`` of each net-wrench call,
            one per body or (``batched``) one for all bodies stacked on axis 1.
        cst: model constants (every joint revolute).
        gravity: whether the forward included gravity.

    Returns:
        (gqd, gtrig): (lo+1, n, B) w.r.t. ``qd = D(q)`` and (lo+1, 2, n, B) w.r.t. ``trig_all``.
    """
    fo = gtau.shape[0] - 1
    lo = fo + 1
    n, b = gtau.shape[1], gtau.shape[2]
    gtau = gtau.contiguous()
    gtrig = gtau.new_zeros((lo + 1, 2, n, b))
    xs, nfs = saved["x"], saved["nf"]

    # 1. the backward pass, parents first (a parent's wrench gradient is complete before its
    # children read it): tau_i = a_i . n_i, then the transposed push to the parent
    gnf = gtau.new_zeros((fo + 1, n, 2, 3, b))
    gnf[:, :, 1] = cst.axis[None, :, :, None] * gtau[:, :, None, :]
    for i in range(n):
        p = cst.parent[i]
        if p < 0:
            continue
        hm = torch.matmul(cst.adj_bwd[i], gnf[:, p].flatten(1, 2))  # (fo+1, 18, B)
        gx, gt = _rotation_adjoint(hm.unflatten(1, (3, 2, 3)), nfs[i], trig_all[: fo + 1, :, i])
        gnf[:, i] += gx
        gtrig[: fo + 1, :, i] += gt

    # 2. the net wrenches
    wrench_in = saved["wrench_in"]
    if saved["batched"]:  # the forward's wrenches batched over the bodies
        gvel = list(net_wrench_adjoint(gnf, wrench_in[0], cst.adj_wrench).unbind(1))
    else:
        gvel = [net_wrench_adjoint(gnf[:, i], wrench_in[i], cst.adj_wrench[i]) for i in range(n)]

    # 3. the forward pass, children first
    g_base = cst.gravity if gravity else torch.zeros_like(cst.gravity)
    for i in range(n - 1, -1, -1):
        p = cst.parent[i]
        trig = trig_all[:, :, i]
        gi = gvel[i]  # [gw, gv, gg] (lo+1, 3, 3, B)
        if p < 0:  # the base: w = v = 0 and a constant gravity, gt_k = <M_k^T gg, g_base>
            u = torch.matmul(cst.fwd[i, 3:], g_base).reshape(2, 3)
            gtrig[:, :, i] += torch.matmul(u, gi[:, 2])
            continue
        # (lo+1, 3 images, 3, 3, B) as a view of one (9, 3) GEMM's output (a broadcast
        # batched matmul straight into this layout is ~1.7x slower)
        hm = torch.matmul(cst.adj_fwd[i], gi).unflatten(2, (3, 3)).transpose(1, 2)
        gx, gt = _rotation_adjoint(hm, xs[i], trig)
        gtrig[:, :, i] += gt
        gp = gvel[p]
        gp += gx
        gp[:, 0] += torch.matmul(cst.neg_skew_r[i].mT, gx[:, 1])  # v_p + w_p x r
    gw_all = torch.stack([x[:, 0] for x in gvel], 1)  # (lo+1, n, 3, B)
    gqd = torch.matmul(cst.axis[:, None, :], gw_all).squeeze(-2)  # w_i += a_i qd_i
    if cst.use_damping:
        gqd[: fo + 1] += gtau * cst.damping[:, None]
    if cst.use_armature:
        k = torch.arange(1, fo + 2, dtype=gtau.dtype, device=gtau.device)[:, None, None]
        gqd[1 : fo + 2] += gtau * k * cst.armature[:, None]
    return gqd, gtrig
