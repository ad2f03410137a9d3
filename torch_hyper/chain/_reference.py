"""Reference routes: the out-of-place autograd twin of the Theorem-2 plan and the hyper POE.

* :func:`_theorem2_block` computes what :class:`._plan._Plan` computes, with out-of-place
  torch ops only, so that every AD mode follows it: reverse-mode autograd when the chain
  geometry requires grad, forward-mode duals, ``torch.func`` transforms (``grad``, ``vmap``,
  ``jvp``, ``hessian``) and double backward (the fast backward of :mod:`._backward` runs it to
  build a differentiable gradient when ``create_graph=True``).
* :func:`poe_transform` is the ordinary product of exponentials evaluated with
  :class:`~torch_hyper.HyperTensor` arithmetic on hyper joint values (eq. (52)).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import torch
from torch import Tensor

from .._series import sin_1mcos_nilpotent
from .._tensor import HyperTensor
from ._plan import _ChainConsts, _skew


def _screw_blocks(q0: Tensor, cst: _ChainConsts) -> tuple[Tensor, Tensor]:
    """Plain poses and current screws, out of place (the differentiable twin of :class:`_Plan`).

    Args:
        q0: (n, b) plain joint values.
        cst: chain constants.

    Returns:
        ``(jj, pose)``: jj (n, 3, 8, b) top rows ``[J_k | J_k^2]`` of the current screws
        (eqs. (49)-(50)); pose (3, 4, b) top rows of ``P_n``.
    """
    n = cst.n
    b = q0.shape[-1]
    # local plain factors exp(S_k q_k) for all joints at once, (n, 3, 4, b)
    x = cst.base[None, :, :, None].expand(n, 3, 4, b)
    if cst.any_revolute:
        x = x + cst.x1[..., None] * torch.sin(q0)[:, None, None, :]
        x = x.addcmul(cst.x2[..., None], (1.0 - torch.cos(q0))[:, None, None, :])
    if not cst.all_revolute:
        x = x.addcmul(cst.x3[..., None], q0[:, None, None, :])
    # plain poses by affine composition: prev[k] = P_(k-1), prev[0] = I
    plist = [cst.base[:, :, None].expand(3, 4, b), x[0]]
    for k in range(1, n):
        t = plist[-1]
        xk = x[k]
        new = t[:, 0, None, :] * xk[0] + t[:, 1, None, :] * xk[1] + t[:, 2, None, :] * xk[2]
        plist.append(new + torch.cat([torch.zeros_like(t[:, :3]), t[:, 3:]], 1))
    prev = torch.stack(plist, 0)
    # current screw of joint k moved by P_(k-1): direction w, axis point c, moment v = c x w
    pk = prev[:n]
    wc = pk[:, :, 0, None, :] * cst.vec[:, None, 0, :, None]
    for j in range(1, 4):
        wc = wc.addcmul(pk[:, :, j, None, :], cst.vec[:, None, j, :, None])
    w = wc[:, :, 0]  # (n, 3, b)
    v = torch.linalg.cross(wc[:, :, 1], w, dim=1)
    if not cst.all_revolute:
        # prismatic screw (0, w): J = [0 | w], J^2 = 0 (its 1 - cos series is zero anyway)
        v = torch.where(cst.rev[:, None, None], v, w)
        w = w * cst.revf[:, None, None]
    ww = w.unsqueeze(2) * w.unsqueeze(1) - cst.eye3[:, :, None]  # (w x)^2 = w w^T - I, unit w
    wv = torch.linalg.cross(w, v, dim=1)
    jj = torch.cat([_skew(w, 1), v.unsqueeze(2), ww, wv.unsqueeze(2)], 2)
    return jj, prev[n]


def _increment_series(dq: Tensor, cst: _ChainConsts) -> tuple[Tensor, Tensor]:
    """Scalar series ``s``, ``c`` with ``exp(J dq) - I = s J + c J^2``, (K, n, b) each."""
    s, c = sin_1mcos_nilpotent(dq)
    if not cst.all_revolute:
        rev = cst.rev[None, :, None]
        s = torch.where(rev, s, dq)
        c = torch.where(rev, c, 0.0)
    return s, c


def _theorem2_block(q: Tensor, cst: _ChainConsts) -> tuple[Tensor, Tensor]:
    """Theorem 2 on one chunk, out of place (differentiable by autograd).

    Returns:
        ``(H, pose)``: H (K, 3, 4, b) coefficients 1..K of the top rows of ``h``, pose (3, 4, b).
    """
    order = q.shape[0] - 1
    jj, pose = _screw_blocks(q[0], cst)
    if order == 0:
        return q.new_zeros((0, 3, 4, q.shape[-1])), pose
    s, c = _increment_series(q[1:], cst)
    a = s[:, :, None, None, :] * jj[None, :, :, :4]
    if order > 1:
        a = a + c[:, :, None, None, :] * jj[None, :, :, 4:]
    h = a[:, 0]
    for k in range(1, cst.n):
        ak = a[:, k]
        new = h + ak
        for p in range(order - 1, 0, -1):
            inc = h[p - 1, :, 0, None, :] * ak[: order - p, 0, None]
            for j in range(1, 3):
                inc = inc + h[p - 1, :, j, None, :] * ak[: order - p, j, None]
            new = new + torch.cat([inc.new_zeros((p,) + inc.shape[1:]), inc], 0)
        h = new
    return h, pose


def poe_transform(
    q: HyperTensor, axes: Tensor, points: Tensor, revolute: Sequence[bool], home: Tensor
) -> HyperTensor:
    """Hyper pose ``g~`` by the ordinary POE on hyper joint values (eq. (52)), home included.

    Each factor is ``exp(S q~) = I + sin(q~) S + (1 - cos q~) S^2`` (revolute) or ``I + q~ S``
    (prismatic) in 4x4 form, built and multiplied with HyperTensor arithmetic.

    Args:
        q: HyperTensor (..., n) joint values.
        axes: (n, 3) unit directions. points: (n, 3) points on the axes.
        revolute: n flags. home: (4, 4) home pose.

    Returns:
        HyperTensor (..., 4, 4).
    """
    eye4 = torch.eye(4, dtype=q.dtype, device=q.device)
    g: Tensor | None = None
    for k in range(len(revolute)):
        qk = q[..., k, None, None]
        s_hat = torch.zeros(4, 4, dtype=q.dtype, device=q.device)
        if revolute[k]:
            s_hat[:3, :3] = _skew(axes[k])
            s_hat[:3, 3] = torch.linalg.cross(points[k], axes[k], dim=0)
            factor = eye4 + torch.sin(qk) * s_hat + (1.0 - torch.cos(qk)) * (s_hat @ s_hat)
        else:
            s_hat[:3, 3] = axes[k]
            factor = eye4 + qk * s_hat
        g = factor if g is None else torch.matmul(g, factor)
    if g is None:
        raise ValueError("a chain needs at least one joint")
    return cast(HyperTensor, torch.matmul(g, home))
