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
* Layout: a body's velocity ``V = [w; v]`` and acceleration ``A = [dw; a]`` sit side by side
  in one (6, 2, B) stack (batch axis last: contiguous rows of B), so that one GEMM moves both
  to the child and the x, y, z rows of all four 3-vectors are strided views of one tensor.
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
# the ~25 torch ops per joint are amortised over many samples (2048-8192 time alike).
CHUNK = 4096

# rows of ``[V, A]`` viewed as (12, B) (V's standard row r is row 2 r) that multiply the momentum
# rows, per cross-product term (see ``_cross_rows``): (w_y, w_z, w_x), (w_z, w_x, w_y),
# (v_y, v_z, v_x), (v_z, v_x, v_y)
_GATHER = [2, 4, 0, 4, 0, 2, 8, 10, 6, 10, 6, 8]


@dataclass(frozen=True)
class PlainConsts:
    """Constants of the plain kernel in one dtype / device (joint-aligned body frames).

    Spatial 6-vectors are ``[angular; linear]`` in the joint-aligned frames.

    Attributes:
        parent: parent body of each body (-1: the fixed base), parents before children.
        revolute: joint type of each body (False: prismatic).
        motion: per body (6, 6) motion transform from the parent frame to the joint frame at
            q = 0.
        force: per body (6, 6) force transform from the joint frame at q = 0 to the parent.
        inertia: per body (6, 6) spatial inertia at the origin: ``A`` -> wrench ``[n; f]``.
        cross: per body (24, 6) rows ``(4 terms, [n; f], 3 components)`` of the signed,
            permuted momentum ``I V`` whose products with the gathered rows of V (``gather``)
            sum to ``V x* I V``.
        gather: (12,) rows of the state ``[V, A]`` viewed as (12, B) for the four terms.
        base: (2, 6, 2) the base's ``[V, A]`` side by side: ``[0, -g]`` (index 0) and zeros
            (index 1: no gravity).
        unit: per body (2 [w, v], 2 [V, A], 1): where ``qd`` and ``qdd`` enter the z rows.
    """

    parent: tuple[int, ...]
    revolute: tuple[bool, ...]
    motion: tuple[Tensor, ...]
    force: tuple[Tensor, ...]
    inertia: tuple[Tensor, ...]
    cross: tuple[Tensor, ...]
    gather: Tensor
    base: Tensor
    unit: tuple[Tensor, ...]

    def joint_mats(
        self,
    ) -> tuple[tuple[Tensor, ...], tuple[Tensor, ...], tuple[Tensor, ...], tuple[Tensor, ...]]:
        """``(motion, inertia, cross, force)``."""
        return self.motion, self.inertia, self.cross, self.force

    def to(self, dtype: torch.dtype, device: torch.device) -> PlainConsts:
        """A copy in ``dtype`` on ``device`` (indices stay integer)."""

        def conv(ts: tuple[Tensor, ...]) -> tuple[Tensor, ...]:
            return tuple(t.to(dtype=dtype, device=device) for t in ts)

        return PlainConsts(
            parent=self.parent,
            revolute=self.revolute,
            motion=conv(self.motion),
            force=conv(self.force),
            inertia=conv(self.inertia),
            cross=conv(self.cross),
            gather=self.gather.to(device),
            base=self.base.to(dtype=dtype, device=device),
            unit=conv(self.unit),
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


def _cross_rows() -> Tensor:
    """(24, 6) selection: momentum ``H = [L; P]`` -> the signed rows ``(term, [n; f],
    component)`` of ``V x* H = (w x L + v x P, w x P)``."""
    sel = torch.zeros(4, 2, 3, 6, dtype=torch.float64)
    for comp in range(3):
        nxt, prv = (comp + 2) % 3, (comp + 1) % 3  # (a x b)_c = a_{c+1} b_{c+2} - a_{c+2} b_{c+1}
        sel[0, 0, comp, nxt], sel[0, 1, comp, 3 + nxt] = 1.0, 1.0  # w_{c+1} (L, P)_{c+2}
        sel[1, 0, comp, prv], sel[1, 1, comp, 3 + prv] = -1.0, -1.0  # -w_{c+2} (L, P)_{c+1}
        sel[2, 0, comp, 3 + nxt] = 1.0  # v_{c+1} P_{c+2}
        sel[3, 0, comp, 3 + prv] = -1.0  # -v_{c+2} P_{c+1}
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
        motion.append(mt)
        force.append(ft)
        spatial.append(si)
        cross.append(sel @ si)
        u = torch.zeros(2, 2, 1, dtype=f64)
        u[0 if revolute[i] else 1] = 1.0  # qd, qdd enter w_z (revolute) or v_z (prismatic)
        unit.append(u)
    base = torch.zeros(2, 6, 2, dtype=f64)
    base[0, 3:, 1] = -gravity.to(f64)  # linear rows of A: the base accelerates by -g
    return PlainConsts(
        parent=tuple(parent),
        revolute=tuple(revolute),
        motion=tuple(motion),
        force=tuple(force),
        inertia=tuple(spatial),
        cross=tuple(cross),
        gather=torch.tensor(_GATHER),
        base=base,
        unit=tuple(unit),
    )


def _chunk(q: Tensor, qd: Tensor, qdd: Tensor, cst: PlainConsts, gravity: bool) -> Tensor:
    """RNEA on one chunk: q, qd, qdd (n, B) -> tau (B, n)."""
    n, b = q.shape
    sin, cos = torch.sin(q), torch.cos(q)
    msin, mqd = -sin, -qd
    qq = torch.stack([qd, qdd], 1).unbind(0)  # per joint (2 [V, A], B)
    base = cst.base[0 if gravity else 1]
    states: list[Tensor] = []  # (6, 2 [V, A], B): [w; v] and [dw; a] side by side
    wrenches: list[Tensor] = []  # (6, B): [n; f]
    motion, inertia, cross, force = cst.joint_mats()
    for i in range(n):
        p = cst.parent[i]
        src = base if p < 0 else states[p].view(6, -1)
        y = torch.mm(motion[i], src).view(2, 3, 2, -1)
        if p < 0:
            y = y.expand(2, 3, 2, b)
        x, yy, z = y.unbind(1)  # x, y, z rows: each (2 [w, v], 2 [V, A], B)
        z = torch.addcmul(z, cst.unit[i], qq[i])  # + S qd, + S qdd
        if cst.revolute[i]:
            c, s = cos[i], sin[i]
            ox = torch.addcmul(c * x, s, yy)  # R_J^T: (c x + s y, -s x + c y)
            oy = torch.addcmul(c * yy, msin[i], x)
            (oxv, oxa), (oyv, oya) = ox.unbind(1), oy.unbind(1)
            # + V x S qd = qd (w_y, -w_x, 0) on dw and qd (v_y, -v_x, 0) on a
            oxa = torch.addcmul(oxa, qd[i], oyv)
            oya = torch.addcmul(oya, mqd[i], oxv)
            zv, za = z.unbind(1)
            st = torch.stack([oxv, oxa, oyv, oya, zv, za], 1)
        else:
            qi = q[i]
            (wx, vx), (wy, vy) = x.unbind(0), yy.unbind(0)  # each (2 [V, A], B)
            # the origin moves by q e_z: + q (w x e_z) on v and q (dw x e_z) on a
            vx = torch.addcmul(vx, qi, wy)
            vy = torch.addcmul(vy, -qi, wx)
            (wxv, wxa), (wyv, wya) = wx.unbind(0), wy.unbind(0)
            (vxv, vxa), (vyv, vya) = vx.unbind(0), vy.unbind(0)
            vxa = torch.addcmul(vxa, qd[i], wyv)  # + V x S qd = qd (w x e_z) on a
            vya = torch.addcmul(vya, mqd[i], wxv)
            (zwv, zwa), (zvv, zva) = z.unbind(0)
            rows = [wxv, wxa, wyv, wya, zwv, zwa, vxv, vxa, vyv, vya, zvv, zva]
            st = torch.stack(rows).view(2, 6, b)
        st = st.view(6, 2, b)
        states.append(st)
        vel, acc = st.unbind(1)
        w = torch.mm(inertia[i], acc).view(2, 3, b)  # I A
        hg = torch.mm(cross[i], vel).view(4, 2, 3, b)
        vg = st.view(12, b).index_select(0, cst.gather).view(4, 1, 3, b)
        for k in range(4):  # + V x* (I V)
            w = torch.addcmul(w, vg[k], hg[k])
        wrenches.append(w)
    taus: list[Tensor] = [q[0]] * n
    for i in range(n - 1, -1, -1):
        w = wrenches[i]  # (2 [n, f], 3, B)
        taus[i] = w[0, 2] if cst.revolute[i] else w[1, 2]  # n_z or f_z
        p = cst.parent[i]
        if p < 0:
            continue
        x, yy, z = w.unbind(1)  # (2 [n, f], B) each
        if cst.revolute[i]:
            c, s = cos[i], sin[i]
            t = torch.stack([torch.addcmul(c * x, msin[i], yy), torch.addcmul(c * yy, s, x), z], 1)
        else:
            qi = q[i]  # moment of the moved origin: + q e_z x f = q (-f_y, f_x, 0)
            (nx, fx), (ny, fy) = x.unbind(0), yy.unbind(0)
            t = torch.stack([torch.addcmul(nx, -qi, fy), torch.addcmul(ny, qi, fx), z[0]])
            t = torch.cat([t, w[1]])
        wrenches[p] = torch.addmm(wrenches[p].view(6, b), force[i], t.view(6, b)).view(2, 3, b)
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
