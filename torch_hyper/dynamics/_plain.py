"""Plain inverse dynamics ``tau = RNEA(q, qd, qdd)``: a dedicated batched kernel (no series).

The hyper kernel (``_rnea.py``) carries every quantity as a Taylor series; for plain torques
(order 0) that costs 3x more than needed. This module runs the same recursive Newton-Euler
algorithm (Featherstone's spatial form, body coordinates) on plain values, arranged so that a
batch of B samples costs few, large, elementwise passes:

* Joint-aligned frames: every body frame is turned by a constant rotation ``Q`` with
  ``Q e_z = a`` (a: the joint axis), so each joint rotates about its own z axis. The joint
  rotation then acts on the x and y components only, ``(c x + s y, -s x + c y)``, by
  elementwise products with ``cos q`` and ``sin q`` (no per-sample 3x3 matrices). Inertias,
  tree transforms and gravity are turned once, in float64; the torque is the z component of the
  body's moment (``a . n = e_z . Q^T n``).
* Planar layout: a spatial 6-vector is stored component-major, ``[u_x, w_x, u_y, w_y, u_z,
  w_z]`` for its two 3-vectors (u, w), batch axis last (contiguous rows of B). The joint
  rotation's x and y rows are then contiguous blocks. Velocity ``V = (w, v)`` and
  acceleration ``A = (dw, a)`` of a body are one (2, 6, B) stack.
* Constant linear maps (tree transforms at q = 0, spatial inertias, the signed and permuted
  momentum rows that the cross products need) are folded into small constant matrices applied
  by one GEMM each; only products of two per-sample quantities are elementwise.

Per body i with parent p (``X`` the tree transform at q = 0, ``S`` the joint's motion axis)::

    V_i = R_J^T (X V_p) + S qd,    A_i = R_J^T (X A_p) + S qdd + V_i x S qd
    W_i = I_i A_i + V_i x* (I_i V_i)                      (net wrench [n; f] at the origin)
    tau_i = S . (W_i + sum over children c of X_c^* R_Jc W_c)

(Featherstone, Rigid Body Dynamics Algorithms, 2008, Table 5.1; gravity enters as the base
accelerating by ``-g``). A prismatic joint has ``R_J = I`` and moves the origin by ``q`` along
z, which adds ``q (w x e_z)`` terms. Everything is plain torch, so autograd differentiates it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["PlainConsts", "plain_constants", "plain_rnea"]

# Samples per chunk: a chunk's states (about 30 rows of B per joint) stay in the L2 cache, and
# the ~25 torch ops per joint are amortised over many samples.
CHUNK = 2048

# planar order of a standard 6-vector [u_x, u_y, u_z, w_x, w_y, w_z]
_PLANAR = [0, 3, 1, 4, 2, 5]
# planar rows of V = (w, v) that multiply the momentum rows, per cross-product term (see
# ``_cross_rows``): (w_y, w_z, w_x), (w_z, w_x, w_y), (v_y, v_z, v_x), (v_z, v_x, v_y)
_GATHER = [2, 4, 0, 4, 0, 2, 3, 5, 1, 5, 1, 3]


@dataclass(frozen=True)
class PlainConsts:
    """Constants of the plain kernel in one dtype / device (joint-aligned, planar layout).

    Attributes:
        parent: parent body of each body (-1: the fixed base), parents before children.
        revolute: joint type of each body (False: prismatic).
        motion: (n, 6, 6) motion transform from the parent frame to the joint frame at q = 0.
        force: (n, 6, 6) force transform from the joint frame at q = 0 to the parent frame.
        inertia: (n, 6, 6) spatial inertia: planar ``A`` -> planar wrench ``[n; f]``.
        cross: (n, 24, 6) rows ``(4 terms, 3 components, [n; f])`` of the signed, permuted
            momentum ``I V`` whose products with the gathered rows of V sum to ``V x* I V``.
        gather: (12,) the rows of planar V for the four terms.
        base: (2, 2, 6, 1) the base's ``[V; A] = [0; -g]`` (index 0) and ``[0; 0]`` (index
            1: no gravity), in the base frame.
        unit: (n, 2, 2, 1) where ``qd`` and ``qdd`` enter the z rows of ``V`` and ``A``.
    """

    parent: tuple[int, ...]
    revolute: tuple[bool, ...]
    motion: Tensor
    force: Tensor
    inertia: Tensor
    cross: Tensor
    gather: Tensor
    base: Tensor
    unit: Tensor

    def to(self, dtype: torch.dtype, device: torch.device) -> PlainConsts:
        """A copy in ``dtype`` on ``device`` (indices stay integer)."""
        kw = {
            k: getattr(self, k).to(dtype=dtype, device=device)
            for k in ("motion", "force", "inertia", "cross", "base", "unit")
        }
        return PlainConsts(
            parent=self.parent,
            revolute=self.revolute,
            gather=self.gather.to(device),
            **kw,
        )


def _skew(v: Tensor) -> Tensor:
    x, y, z = v.tolist()
    return torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=v.dtype)


def _align(a: Tensor) -> Tensor:
    """A rotation ``Q`` (3, 3) with ``Q e_z = a`` for a unit axis a (columns u, a x u, a)."""
    a = a / a.norm()
    e = torch.zeros(3, dtype=a.dtype)
    e[int(a.abs().argmin())] = 1.0
    u = torch.linalg.cross(a, e)
    u = u / u.norm()
    return torch.stack([u, torch.linalg.cross(a, u), a], 1)


def _planar(m: Tensor) -> Tensor:
    """A standard-order (6, 6) map as a map between planar 6-vectors."""
    return m[_PLANAR][:, _PLANAR]


def _cross_rows() -> Tensor:
    """(24, 6) selection: planar momentum ``H = [L_x, P_x, L_y, P_y, L_z, P_z]`` -> the
    signed rows ``(term, component, [n; f])`` of ``V x* H = (w x L + v x P, w x P)``."""
    sel = torch.zeros(4, 3, 2, 6, dtype=torch.float64)
    for comp in range(3):
        nxt, prv = (comp + 2) % 3, (comp + 1) % 3  # (a x b)_c = a_{c+1} b_{c+2} - a_{c+2} b_{c+1}
        ln, pn = 2 * nxt, 2 * nxt + 1  # rows of L, P in component c+2
        lp, pp = 2 * prv, 2 * prv + 1  # rows in component c+1
        sel[0, comp, 0, ln], sel[0, comp, 1, pn] = 1.0, 1.0  # w_{c+1} (L, P)_{c+2}
        sel[1, comp, 0, lp], sel[1, comp, 1, pp] = -1.0, -1.0  # -w_{c+2} (L, P)_{c+1}
        sel[2, comp, 0, pn] = 1.0  # v_{c+1} P_{c+2}
        sel[3, comp, 0, pp] = -1.0  # -v_{c+2} P_{c+1}
    return sel.reshape(24, 6)


def plain_constants(
    parent: tuple[int, ...],
    revolute: tuple[bool, ...],
    rot_tree: Tensor,
    pos_tree: Tensor,
    axis: Tensor,
    mass: Tensor,
    first_moment: Tensor,
    inertia: Tensor,
    gravity: Tensor,
) -> PlainConsts:
    """The kernel's constants in float64 from the model's tree (see ``RneaConsts``).

    Args:
        parent, revolute: the tree and its joint types.
        rot_tree, pos_tree: (n, 3, 3), (n, 3) joint frames in their parent body frames.
        axis: (n, 3) joint axes in the body frames.
        mass, first_moment, inertia: (n,), (n, 3), (n, 3, 3) about the body origins.
        gravity: (3,) in the base frame.
    """
    n = len(parent)
    f64 = torch.float64
    align = [_align(axis[i].to(f64)) for i in range(n)]
    sel = _cross_rows()
    eye = torch.eye(3, dtype=f64)
    motion, force, spatial, cross, unit = [], [], [], [], []
    for i in range(n):
        qp = align[parent[i]] if parent[i] >= 0 else eye
        qi = align[i]
        rt = qp.T @ rot_tree[i].to(f64) @ qi  # joint frame at q = 0 in the parent's turned frame
        sr = _skew(qp.T @ pos_tree[i].to(f64))
        z3 = torch.zeros(3, 3, dtype=f64)
        mt = torch.cat([torch.cat([rt.T, z3], 1), torch.cat([-rt.T @ sr, rt.T], 1)], 0)
        ft = torch.cat([torch.cat([rt, sr @ rt], 1), torch.cat([z3, rt], 1)], 0)
        io = qi.T @ inertia[i].to(f64) @ qi
        sh = _skew(qi.T @ first_moment[i].to(f64))
        m = float(mass[i]) * eye
        si = torch.cat([torch.cat([io, sh], 1), torch.cat([-sh, m], 1)], 0)  # [w; v] -> [L; P]
        motion.append(_planar(mt))
        force.append(_planar(ft))
        spatial.append(_planar(si))
        cross.append(sel @ _planar(si))
        k = 0 if revolute[i] else 1  # qd enters w_z (revolute) or v_z (prismatic)
        u = torch.zeros(2, 2, 1, dtype=f64)
        u[0, k], u[1, k] = 1.0, 1.0
        unit.append(u)
    base = torch.zeros(2, 2, 6, 1, dtype=f64)
    base[0, 1, 1::2, 0] = -gravity.to(f64)  # linear rows of A: the base accelerates by -g
    return PlainConsts(
        parent=tuple(parent),
        revolute=tuple(revolute),
        motion=torch.stack(motion),
        force=torch.stack(force),
        inertia=torch.stack(spatial),
        cross=torch.stack(cross),
        gather=torch.tensor(_GATHER),
        base=base,
        unit=torch.stack(unit),
    )


def _chunk(q: Tensor, qd: Tensor, qdd: Tensor, cst: PlainConsts, gravity: bool) -> Tensor:
    """RNEA on one chunk: q, qd, qdd (n, B) -> tau (B, n)."""
    n, b = q.shape
    sin, cos = torch.sin(q), torch.cos(q)
    msin, mqd = -sin, -qd
    qq = torch.stack([qd, qdd], 1)[:, :, None]  # (n, 2, 1, B)
    base = cst.base[0 if gravity else 1]
    states: list[Tensor] = []
    wrenches: list[Tensor] = []
    for i in range(n):
        p = cst.parent[i]
        if p < 0:
            y = torch.matmul(cst.motion[i], base).expand(2, 6, b)
        else:
            y = torch.matmul(cst.motion[i], states[p])
        x, yy, z = y.view(2, 3, 2, b).unbind(1)  # x, y, z rows of [V; A], each (2, [w, v], B)
        z = torch.addcmul(z, cst.unit[i], qq[i])  # + S qd, + S qdd
        if cst.revolute[i]:
            c, s = cos[i], sin[i]
            ox = torch.addcmul(c * x, s, yy)  # R_J^T: (c x + s y, -s x + c y)
            oy = torch.addcmul(c * yy, msin[i], x)
            # + V x S qd = qd (w_y, -w_x, 0) on dw and qd (v_y, -v_x, 0) on a
            oxa = torch.addcmul(ox[1], qd[i], oy[0])
            oya = torch.addcmul(oy[1], mqd[i], ox[0])
            st = torch.stack([ox[0], oy[0], z[0], oxa, oya, z[1]]).view(2, 6, b)
        else:
            qi = q[i]
            # the origin moves by q e_z: + q (w x e_z) on v and q (dw x e_z) on a
            xv = torch.addcmul(x[:, 1], qi, yy[:, 0])
            yv = torch.addcmul(yy[:, 1], -qi, x[:, 0])
            ax = torch.addcmul(xv[1], qd[i], yy[0, 0])  # + V x S qd = qd (w x e_z) on a
            ay = torch.addcmul(yv[1], mqd[i], x[0, 0])
            rows = [x[0, 0], xv[0], yy[0, 0], yv[0], z[0, 0], z[0, 1]]
            rows += [x[1, 0], ax, yy[1, 0], ay, z[1, 0], z[1, 1]]
            st = torch.stack(rows).view(2, 6, b)
        states.append(st)
        vel, acc = st.unbind(0)
        w = torch.matmul(cst.inertia[i], acc).view(3, 2, b)  # I A
        hg = torch.matmul(cst.cross[i], vel).view(4, 3, 2, b)
        vg = vel.index_select(0, cst.gather).view(4, 3, 1, b)
        for k in range(4):  # + V x* (I V)
            w = torch.addcmul(w, vg[k], hg[k])
        wrenches.append(w.view(6, b))
    taus: list[Tensor] = [q[0]] * n
    for i in range(n - 1, -1, -1):
        w = wrenches[i]
        taus[i] = w[4] if cst.revolute[i] else w[5]  # n_z or f_z
        p = cst.parent[i]
        if p < 0:
            continue
        if cst.revolute[i]:
            c, s = cos[i], sin[i]
            x, yy = w[0:2], w[2:4]
            t = torch.cat([torch.addcmul(c * x, msin[i], yy), torch.addcmul(c * yy, s, x), w[4:]])
        else:
            qi = q[i]  # moment of the moved origin: + q e_z x f = q (-f_y, f_x, 0)
            nx, ny = torch.addcmul(w[0], -qi, w[3]), torch.addcmul(w[2], qi, w[1])
            t = torch.stack([nx, w[1], ny, w[3], w[4], w[5]])
        wrenches[p] = torch.addmm(wrenches[p], cst.force[i], t)
    return torch.stack(taus, -1)


def plain_rnea(
    q: Tensor, qd: Tensor, qdd: Tensor, cst: PlainConsts, *, gravity: bool = True
) -> Tensor:
    """Rigid-body joint torques ``tau = M(q) qdd + C(q, qd) qd + g(q)`` for a batch.

    Args:
        q, qd, qdd: (B, n) joint values, velocities, accelerations (one dtype and device).
        cst: :class:`PlainConsts` in that dtype and device.
        gravity: include gravity.

    Returns:
        (B, n) torques [N m; N for prismatic joints], without damping or armature terms.
    """
    bsz, n = q.shape
    if bsz == 0:
        return q.new_zeros(0, n)
    qt, qdt, qddt = (x.T.contiguous() for x in (q, qd, qdd))  # (n, B): batch last
    outs = [
        _chunk(qt[:, s : s + CHUNK], qdt[:, s : s + CHUNK], qddt[:, s : s + CHUNK], cst, gravity)
        for s in range(0, bsz, CHUNK)
    ]
    return outs[0] if len(outs) == 1 else torch.cat(outs, 0)
