"""Recursive Newton-Euler inverse dynamics on truncated Taylor series (plain coefficient stacks).

Given the normalised Taylor coefficients of a joint trajectory, ``q(t0 + e) = sum_j q_j e^j``
(order K), the joint torques along it are the series ``tau(t0 + e)`` of order K-2: coefficient j
is ``tau^(j)(t0) / j!``. Every quantity of the usual RNEA becomes a series and every product a
Cauchy product (:func:`torch_hyper._series.bilinear`); nothing is differentiated numerically.

Formulation (body coordinates, Featherstone's spatial notation split into 3-vectors):

1. Joint series: ``qd = D(q)`` (order K-1, ``D(x)_m = (m+1) x_(m+1)``); the joint rotation
   ``R_J = I + sin(q) A + (1 - cos q) A^2`` (``A = [a]x``) from the sine/cosine series of ``q``
   truncated to order K-1.
2. Forward pass, order K-1: body i with parent p, ``X = (R, r)`` the pose of body i in body p::

       w_i = R^T w_p + a qd          (revolute; prismatic: R^T w_p)
       v_i = R^T (v_p + w_p x r)     (prismatic: + a qd, and r = r_tree + R_tree a q)
       g_i = R^T g_p                 (gravity in body coordinates, g_base = the gravity vector)

   ``v_i`` is the velocity of the body frame's origin, in body coordinates.
3. Momentum, order K-1 (constant inertia in body coordinates): with mass ``m``, first moment
   ``h = m c`` and rotational inertia ``I_o`` about the body origin,
   ``L = I_o w + h x v`` (angular, about the origin), ``P = m v - h x w`` (linear).
4. Net force, order K-2. In body coordinates the derivative of the spatial velocity's
   coordinates *is* the spatial acceleration, and Newton-Euler reads
   ``f = D(momentum) + v x* momentum``::

       n_i = D(L) + w x L + v x P - h x g_i,      f_i = D(P) + w x P - m g_i

   (gravity enters as the base accelerating upwards, ``-g``).
5. Backward pass, order K-2: ``tau_i = a . n_i`` (revolute) or ``a . f_i`` (prismatic), then
   ``f_p += R f_i``, ``n_p += R n_i + r x (R f_i)``.

Layout: "batch last", every stack ``(order+1, ..., B)`` with the sample axis innermost (long
contiguous rows for the elementwise kernels; the 3-vectors and 3x3 blocks are far too small for
BLAS). Constant operands (tree transforms, inertias) multiply every coefficient alike, so only
products of two series go through the Cauchy kernel.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from .. import _series as S

__all__ = ["RneaConsts", "rnea_coeffs"]

# Samples per chunk: long enough that eager torch's per-op cost (~ 5-10 us, about 1100 ops for
# the iiwa 7 at K = 4) is amortised, short enough that a chunk's series stay in cache.
CHUNK = 4096


@dataclass(frozen=True)
class RneaConsts:
    """Model constants in one dtype / device (built by the model, see ``_model.py``).

    Attributes:
        parent: parent body of each body (-1: the fixed base), parents before children.
        revolute: joint type of each body's joint (False: prismatic).
        rot_tree: (n, 3, 3) rotation of each joint frame in its parent body frame.
        pos_tree: (n, 3) position of each joint frame in its parent body frame.
        axis: (n, 3) unit joint axes in the body (child) frame.
        rot_axis: (n, 3, 3) ``R_tree A`` with ``A = [axis]x``.
        rot_axis2: (n, 3, 3) ``R_tree A^2``.
        mass: (n,) body masses [kg].
        first_moment: (n, 3) ``m c`` [kg m] in the body frame.
        inertia: (n, 3, 3) rotational inertia about the body origin [kg m^2].
        gravity: (3,) gravity in the base frame [m/s^2].
        damping: (n,) viscous friction [N m s/rad or N s/m] (zeros if not used).
        armature: (n,) rotor inertia [kg m^2 or kg] (zeros if not used).
        use_damping: whether damping is non-zero anywhere.
        use_armature: whether armature is non-zero anywhere.
    """

    parent: tuple[int, ...]
    revolute: tuple[bool, ...]
    rot_tree: Tensor
    pos_tree: Tensor
    axis: Tensor
    rot_axis: Tensor
    rot_axis2: Tensor
    mass: Tensor
    first_moment: Tensor
    inertia: Tensor
    gravity: Tensor
    damping: Tensor
    armature: Tensor
    use_damping: bool
    use_armature: bool


# ---------------------------------------------------------------------------- small kernels
# Every vector is (..., 3, B) and every matrix (..., 3, 3, B) (batch last); the leading "..." is
# the series axis, or the pair axis inside a Cauchy product.


def _mtv(r: Tensor, x: Tensor) -> Tensor:
    """``R^T x``: r (..., 3, 3, B), x (..., 3, B) -> (..., 3, B)."""
    return (r * x.unsqueeze(-2)).sum(-3)


def _mv(r: Tensor, x: Tensor) -> Tensor:
    """``R x``: r (..., 3, 3, B), x (..., 3, B) -> (..., 3, B)."""
    return (r * x.unsqueeze(-3)).sum(-2)


def _mtm(r: Tensor, x: Tensor) -> Tensor:
    """``R^T X`` column by column: r (..., 3, 3, B), x (..., 3, k, B) -> (..., 3, k, B)."""
    return (r.unsqueeze(-2) * x.unsqueeze(-3)).sum(-4)


def _mm(r: Tensor, x: Tensor) -> Tensor:
    """``R X``: r (..., 3, 3, B), x (..., 3, k, B) -> (..., 3, k, B)."""
    return (r.unsqueeze(-2) * x.unsqueeze(-4)).sum(-3)


def _cross(a: Tensor, b: Tensor) -> Tensor:
    """Cross product over axis -2 (the 3-vector axis of the batch-last layout)."""
    return torch.linalg.cross(a, b, dim=-2)


def _cmv(m: Tensor, x: Tensor) -> Tensor:
    """Constant matrix times series of vectors: m (3, 3), x (K+1, 3, B) -> (K+1, 3, B)."""
    return (m.unsqueeze(-1) * x.unsqueeze(-3)).sum(-2)


def _ccross(c: Tensor, x: Tensor) -> Tensor:
    """Constant vector cross series: c (3,), x (..., 3, B) -> (..., 3, B)."""
    return _cross(torch.broadcast_to(c.unsqueeze(-1), x.shape), x)


def _joint_rotation(qk: Tensor, cst: RneaConsts, i: int) -> Tensor:
    """Series of ``R = R_tree R_J(q)``: qk (L+1, B) joint series -> (L+1, 3, 3, B)."""
    if not cst.revolute[i]:
        out = torch.zeros((qk.shape[0], 3, 3, qk.shape[1]), dtype=qk.dtype, device=qk.device)
        out[0] = cst.rot_tree[i].unsqueeze(-1)
        return out
    s, c = S.sin_cos(qk)
    omc = -c
    omc = torch.cat([(1.0 - c[:1]), omc[1:]], 0)
    r = s[:, None, None, :] * cst.rot_axis[i][None, :, :, None]
    r = r + omc[:, None, None, :] * cst.rot_axis2[i][None, :, :, None]
    return torch.cat([r[:1] + cst.rot_tree[i][None, :, :, None], r[1:]], 0)


# ---------------------------------------------------------------------------------- kernel
def _rnea_chunk(qc: Tensor, cst: RneaConsts, gravity: bool) -> Tensor:
    """RNEA on one chunk: qc (K+1, n, B) -> (K-1, n, B) torque coefficients."""
    order = qc.shape[0] - 1
    lo = order - 1  # order of velocities
    fo = order - 2  # order of forces and torques
    n, b = qc.shape[1], qc.shape[2]
    dtype, device = qc.dtype, qc.device
    qd = S.derivative_series(qc)  # (K, n, B): order K-1
    qpos = qc[:order]  # position series to order K-1
    zeros3 = torch.zeros((lo + 1, 3, b), dtype=dtype, device=device)

    rots: list[Tensor] = []
    poss: list[Tensor | None] = []  # series of r for prismatic joints, None for revolute
    ws: list[Tensor] = []
    vs: list[Tensor] = []
    gs: list[Tensor] = []
    nf: list[list[Tensor]] = []  # [n_i, f_i] accumulators, order K-2
    g_base = cst.gravity if gravity else torch.zeros_like(cst.gravity)
    for i in range(n):
        p = cst.parent[i]
        rot = _joint_rotation(qpos[:, i], cst, i)
        a = cst.axis[i]
        if cst.revolute[i]:
            r_series = None
        else:
            shift = cst.rot_tree[i] @ a
            r_series = qpos[:, i, None, :] * shift[None, :, None]
            r_series = torch.cat([r_series[:1] + cst.pos_tree[i][None, :, None], r_series[1:]], 0)
        if p < 0:
            # the fixed base: no motion, gravity constant
            w = zeros3
            v = zeros3
            g = _mtv(rot, g_base[:, None])  # constant g: R_j^T g for every coefficient j
        else:
            wp, vp, gp = ws[p], vs[p], gs[p]
            if r_series is None:
                vr = vp + _ccross(-cst.pos_tree[i], wp)  # v_p + w_p x r
            else:
                vr = vp + S.bilinear(_cross, wp, r_series)
            x = S.bilinear(_mtm, rot, torch.stack([wp, vr, gp], -2))
            w, v, g = x[..., 0, :], x[..., 1, :], x[..., 2, :]
        axis_qd = a[None, :, None] * qd[:, i, None, :]
        if cst.revolute[i]:
            w = w + axis_qd
        else:
            v = v + axis_qd
        rots.append(rot)
        poss.append(r_series)
        ws.append(w)
        vs.append(v)
        gs.append(g)
        # momentum (order K-1) and net force (order K-2)
        m, h, inertia = cst.mass[i], cst.first_moment[i], cst.inertia[i]
        ang = _cmv(inertia, w) + _ccross(h, v)
        lin = m * v - _ccross(h, w)
        tr = slice(0, fo + 1)
        prods = S.bilinear(
            _cross,
            torch.stack([w[tr], v[tr], w[tr]], 1),
            torch.stack([ang[tr], lin[tr], lin[tr]], 1),
        )
        n_i = S.derivative_series(ang) + prods[:, 0] + prods[:, 1] - _ccross(h, g[tr])
        f_i = S.derivative_series(lin) + prods[:, 2] - m * g[tr]
        nf.append([n_i, f_i])

    taus: list[Tensor] = [zeros3[: fo + 1, 0]] * n
    for i in range(n - 1, -1, -1):
        n_i, f_i = nf[i]
        a = cst.axis[i]
        if cst.revolute[i]:
            tau = (n_i * a[None, :, None]).sum(1)
        else:
            tau = (f_i * a[None, :, None]).sum(1)
        if cst.use_damping:
            tau = tau + cst.damping[i] * qd[: fo + 1, i]
        if cst.use_armature:
            tau = tau + cst.armature[i] * S.derivative_series(qd[: fo + 2, i])
        taus[i] = tau
        p = cst.parent[i]
        if p < 0:
            continue
        rot = rots[i][: fo + 1]
        rr = S.bilinear(_mm, rot, torch.stack([f_i, n_i], -2))
        rf, rn = rr[..., 0, :], rr[..., 1, :]
        r_series = poss[i]
        if r_series is None:
            rn = rn + _ccross(cst.pos_tree[i], rf)
        else:
            rn = rn + S.bilinear(_cross, r_series[: fo + 1], rf)
        nf[p][0] = nf[p][0] + rn
        nf[p][1] = nf[p][1] + rf
    return torch.stack(taus, 1)


def rnea_coeffs(qc: Tensor, cst: RneaConsts, *, gravity: bool = True) -> Tensor:
    """Joint torque series from joint trajectory coefficients (the module docstring's steps).

    Args:
        qc: (K+1, B, n) normalised Taylor coefficients of the joint values, K >= 2
            (coefficient j is ``q^(j)/j!``, eq. (32)).
        cst: model constants in ``qc``'s dtype and device.
        gravity: include the gravity vector (False: e.g. for mass-matrix columns).

    Returns:
        (K-1, B, n) normalised Taylor coefficients of the joint torques: slot j is
        ``tau^(j)/j!`` [N m / s^j for revolute joints, N / s^j for prismatic ones].
    """
    bsz = qc.shape[1]
    x = qc.permute(0, 2, 1)  # (K+1, n, B): batch last
    outs = []
    for start in range(0, max(bsz, 1), CHUNK):
        chunk = x[:, :, start : start + CHUNK].contiguous()
        outs.append(_rnea_chunk(chunk, cst, gravity))
    out = outs[0] if len(outs) == 1 else torch.cat(outs, -1)
    return out.permute(0, 2, 1)
