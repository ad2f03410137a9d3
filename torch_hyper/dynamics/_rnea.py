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
contiguous rows for the elementwise kernels). Constant operands (tree transforms, inertias, the
axis products ``A``, ``A^2``) act on every coefficient alike by one small-by-long GEMM, so only
products of two series go through the Cauchy kernel: the rotation enters as the scalar series
``sin q`` and ``1 - cos q`` times constant-matrix images (``R^T x = R_J^T R_tree^T x`` with
``R_J^T = I - sin(q) A + (1 - cos q) A^2``), and the cross products ``w x L``, ``v x P``,
``w x P`` (and ``w_p x r``, ``r x R f`` for prismatic joints).

Gradients (issue 11's fast-backward standard, fwd+bwd <= 3x the no-grad forward): for revolute
joints (chains and trees) every chunk is one autograd node, :class:`_RneaAdjointed`: its
forward is the no-grad forward above, keeping the operands of the bilinear steps, and its
backward the hand-written adjoint of ``_adjoint.py`` on plain tensors (no graph of ~1000 nodes,
no zero-filled slice backwards, no copies for stack/unbind/roll); ``qd = D(q)`` and the
sine/cosine series stay outside it, differentiated by autograd. Under ``create_graph`` that
node's backward records the plain ops (second derivatives exact). Models with a prismatic joint,
constants that need gradients and torch.func transforms take the recorded path: the Cauchy
products of long operands are one autograd node each with a hand-written correlation backward
(``_cauchy.py``; a joint rotation is one node that recomputes its images in the backward
instead of keeping them), per-joint and per-block parts are taken by ``unbind``/``split`` (never
by indexing, whose backward writes a zero tensor of the whole stack), the sine/cosine series of
all joints are one set of ops, short chunks compute the bodies' wrenches batched over the joints
(``BATCH_BODIES``), and when autograd records the batch runs in larger chunks (``GRAD_CHUNK``).
The values are the same on every path (to rounding).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from ._adjoint import rnea_adjoint
from ._cauchy import _wrapped, cauchy_pair_dot, rotate_series
from ._consts import RneaConsts as RneaConsts
from ._consts import derived_constants as derived_constants
from ._consts import skew as skew

__all__ = ["RneaConsts", "rnea_coeffs", "mass_matrix_coeffs"]

# Samples per chunk: long enough that eager torch's per-op cost (~ 5-10 us, about 1100 ops for
# the iiwa 7 at K = 4) is amortised, short enough that a chunk's series stay in cache.
CHUNK = 4096
# Samples per chunk when autograd records: the graph keeps every chunk's intermediates until the
# backward anyway, so small chunks save no memory there and only multiply the per-node cost of
# the backward (at B = 1e4 one chunk instead of three: fwd+bwd ~10% faster).
GRAD_CHUNK = 16384
# Chunks with at most this many (joint, sample) pairs compute the bodies' momenta and wrenches
# in one batch over the joints (op count dominates there); longer chunks per body (memory
# traffic dominates). iiwa 7 at B = 101: fwd+bwd ~35% faster; at B = 1e4 batched is slower.
BATCH_BODIES = 8192
# Samples per chunk of the hand-written adjoint (``_RneaAdjointed``) in float64 (float32: twice
# as many, the same bytes), split into equal chunks: it keeps only the operands of the bilinear
# steps, so cache-sized chunks as in the plain forward (iiwa 7, B = 1e4: 4096 / 8192 best).
ADJOINT_CHUNK = 4096
# The hand-written adjoint of a whole chunk for revolute chains (False: autograd of the ops).
USE_ADJOINT = True


# ---------------------------------------------------------------------------- small kernels
# Vectors are (..., 3, B) (batch last). Constant matrices act by ``torch.matmul``: a (r, 3)
# constant times (..., 3, B) is one small-by-long GEMM per leading index, which BLAS runs at
# full speed. Only products of two series go through the Cauchy kernel ``S.bilinear``.

# cyclic index shifts: a x b = a[1,2,0] * b[2,0,1] - a[2,0,1] * b[1,2,0]


def _cross_series(a: Tensor, b: Tensor) -> Tensor:
    """Cauchy product of cross products over axis -2: a, b (K+1, ..., 3, B) series."""
    # cyclic shifts by roll (its backward is a roll; index_select's scatters into zeros):
    # roll(-1) gives the components (y, z, x), roll(1) gives (z, x, y)
    ab = torch.stack([a.roll(-1, -2), a.roll(1, -2)], 1)
    ba = torch.stack([b.roll(1, -2), -b.roll(-1, -2)], 1)
    return cauchy_pair_dot(ab, ba, 1)


def _sin_omc(qk: Tensor) -> Tensor:
    """(L+1, ...) joint series -> (L+1, 2, ...): the series of ``-sin q`` and ``1 - cos q``."""
    s, c = S.sin_cos(qk)
    omc = torch.cat([1.0 - c[:1], -c[1:]], 0)
    return torch.stack([-s, omc], 1)


def _rot_t_apply(x: Tensor, trig: Tensor | None, cst: RneaConsts, i: int) -> Tensor:
    """Series of ``R^T x`` for the joint of body i: x (L+1, ..., 3, B) -> (L+1, ..., 3, B).

    ``trig``: the (L+1, 2, B) series of ``_sin_omc`` (revolute), None for prismatic joints.
    """
    if trig is None:
        return torch.matmul(cst.fwd[i, :3], x)
    # y - sin(q) u + (1 - cos q) u2, as one Cauchy product summed over the (u, u2) pair
    return rotate_series(x, trig, cst.fwd[i, :3], cst.fwd[i, 3:])


def _rot_apply(x: Tensor, trig: Tensor | None, cst: RneaConsts, i: int) -> tuple[Tensor, Tensor]:
    """``(R x_f, R x_n + r x R x_f)`` for x (M+1, 2, ..., 3, B) = [f; n] (r: ``pos_tree``)."""
    if trig is not None:
        # R_J x = x + sin(q) A x + (1 - cos q) A^2 x  (trig holds -sin q)
        m_uu = torch.cat([-cst.bwd_axis[i, :3], cst.bwd_axis[i, 3:]])  # (-A, A^2)
        x = rotate_series(x, trig, None, m_uu)
    xf, xn = x.unbind(1)
    rf = torch.matmul(cst.bwd_tree[i, :3], xf)  # R f
    rn = torch.matmul(cst.bwd_tree[i, :3], xn) + torch.matmul(cst.bwd_tree[i, 3:], xf)
    return rf, rn


def _net_wrench(
    w: Tensor,
    v: Tensor,
    g: Tensor,
    spatial: Tensor,
    gravity_wrench: Tensor,
    fo: int,
    save: list[list[Tensor]] | None = None,
) -> Tensor:
    """Step 3-4: the net wrench ``[f; n]`` of bodies from their velocity and gravity series.

    w, v, g: (L+1, *J, 3, B) (``*J``: no axis, or a joint axis); spatial (*J, 6, 6);
    gravity_wrench (*J, 6, 3). Returns (fo+1, *J, 2, 3, B), fo = L-1. ``save`` receives
    ``[w, v]`` for the hand-written adjoint.
    """
    mom = torch.matmul(spatial[..., :3], w) + torch.matmul(spatial[..., 3:], v)  # [L; P]
    if save is not None:
        save.append([w, v])
    ang, lin = mom.split(3, -2)
    tr = slice(0, fo + 1)
    wt, vt = w[tr], v[tr]
    prods = _cross_series(torch.stack([wt, vt, wt], 1), torch.stack([ang[tr], lin[tr], lin[tr]], 1))
    dmom = S.derivative_series(mom) - torch.matmul(gravity_wrench, g[tr])
    dn, df = dmom.split(3, -2)
    p0, p1, p2 = prods.unbind(1)
    return torch.stack([df + p2, dn + p0 + p1], -3)


# ---------------------------------------------------------------------------------- kernel
def _const_tensors(cst: RneaConsts) -> list[Tensor]:
    return [x for x in vars(cst).values() if isinstance(x, Tensor)]


def _adjoint_applies(qc: Tensor, cst: RneaConsts) -> bool:
    """Whether autograd records ``qc`` and the hand-written chunk adjoint can replace it:
    revolute joints only, constants that need no gradient, no torch.func transform."""
    return (
        USE_ADJOINT
        and torch.is_grad_enabled()
        and qc.requires_grad
        and all(cst.revolute)
        and not _wrapped(qc)
        and not any(x.requires_grad for x in _const_tensors(cst))
    )


def _batched(g: Tensor) -> bool:
    """Whether ``g`` is a vmap wrapper (torch.func, or autograd's batched gradients)."""
    legacy = getattr(torch._C._functorch, "is_legacy_batchedtensor", None)
    return _wrapped(g) or (legacy is not None and bool(legacy(g)))


class _RneaAdjointed(torch.autograd.Function):
    """Steps 2-5 of one revolute chunk as one node: (qd, trig) -> torques, with the adjoint of
    ``_adjoint.py``. Under ``create_graph`` (and for batched gradients) the backward records the
    plain ops instead (the same formulation by autograd: double backward is exact)."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx: Any, qd: Tensor, trig: Tensor, cst: RneaConsts, gravity: bool
    ) -> Tensor:
        save: dict[str, Any] = {"x": []}
        tau = _rnea_series(qd, None, trig, cst, gravity, save)
        ctx.save_for_backward(qd, trig)
        ctx.operands = save
        ctx.cst, ctx.gravity = cst, gravity
        return tau

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, Tensor | None, None, None]:  # type: ignore[override]
        qd, trig = ctx.saved_tensors
        create = torch.is_grad_enabled()
        if create or _batched(g):
            # create_graph (a differentiable backward: through the original inputs) or batched
            # gradients (vmap over the backward, e.g. jacobian(vectorize=True)): autograd of
            # the recorded ops instead of the plain-tensor adjoint
            xs = (qd, trig) if create else (qd.detach(), trig.detach())
            with torch.enable_grad():
                if not create:
                    xs = tuple(x.requires_grad_() for x in xs)
                tau = _rnea_series(xs[0], None, xs[1], ctx.cst, ctx.gravity)
            need = [x for x, nd in zip(xs, ctx.needs_input_grad[:2]) if nd]
            grads = iter(torch.autograd.grad(tau, need, g, create_graph=create))
            gq, gt = (next(grads) if nd else None for nd in ctx.needs_input_grad[:2])
            return gq, gt, None, None
        # (the operands stay on ctx: a retained graph may run this backward again)
        gq, gt = rnea_adjoint(g, trig, ctx.operands, ctx.cst, ctx.gravity)
        return gq, gt, None, None


def _rnea_chunk(qc: Tensor, cst: RneaConsts, gravity: bool, adjoint: bool = False) -> Tensor:
    """RNEA on one chunk: qc (K+1, n, B) -> (K-1, n, B) torque coefficients (``adjoint``:
    through :class:`_RneaAdjointed`, see :func:`_adjoint_applies`)."""
    order = qc.shape[0] - 1
    qd = S.derivative_series(qc)  # (K, n, B): order K-1
    qpos = qc[:order]  # position series to order K-1
    # the sine / cosine series of all joints at once (one set of series ops instead of n)
    trig = _sin_omc(qpos) if any(cst.revolute) else None
    if adjoint and trig is not None:
        out: Tensor = _RneaAdjointed.apply(qd, trig, cst, gravity)
        return out
    return _rnea_series(qd, qpos, trig, cst, gravity)


def _rnea_series(
    qd: Tensor,
    qpos: Tensor | None,
    trig_all: Tensor | None,
    cst: RneaConsts,
    gravity: bool,
    save: dict[str, Any] | None = None,
) -> Tensor:
    """Steps 2-5 on one chunk: qd, qpos (L+1, n, B), trig_all (L+1, 2, n, B) or None.

    Returns (L, n, B) torque coefficients. ``save``: lists that receive, per body, the
    operands the hand-written adjoint (``_adjoint.py``) needs (revolute chains only).
    """
    lo = qd.shape[0] - 1  # order of velocities
    fo = lo - 1  # order of forces and torques
    n, b = qd.shape[1], qd.shape[2]
    dtype, device = qd.dtype, qd.device
    # per-joint series by unbind (its backward is one stack; indexing qd[:, i] costs a zero
    # tensor of the whole stack per joint)
    qd_j = qd.unbind(1)
    qpos_j = qpos.unbind(1) if qpos is not None else ()  # needed for prismatic joints only
    trig_j = trig_all.unbind(2) if trig_all is not None else ()
    zeros3 = torch.zeros((lo + 1, 3, b), dtype=dtype, device=device)
    g_base = cst.gravity if gravity else torch.zeros_like(cst.gravity)
    g_const = S.constant(g_base[:, None].expand(3, b), lo)

    trigs: list[Tensor | None] = []
    poss: list[Tensor | None] = []  # series of r for prismatic joints, None for revolute
    ws: list[Tensor] = []
    vs: list[Tensor] = []
    gs: list[Tensor] = []
    for i in range(n):
        p = cst.parent[i]
        a = cst.axis[i]
        trig = trig_j[i] if cst.revolute[i] else None
        if cst.revolute[i]:
            r_series = None
        else:
            shift = cst.rot_tree[i] @ a
            r_series = qpos_j[i][:, None, :] * shift[None, :, None]
            r_series = torch.cat([r_series[:1] + cst.pos_tree[i][None, :, None], r_series[1:]], 0)
        if p < 0:
            # the fixed base: no motion, constant gravity
            w = zeros3
            v = zeros3
            x_in = g_const[:, None]
            g = _rot_t_apply(x_in, trig, cst, i)[:, 0]
        else:
            wp, vp, gp = ws[p], vs[p], gs[p]
            if r_series is None:
                vr = vp + torch.matmul(cst.neg_skew_r[i], wp)  # v_p + w_p x r
            else:
                vr = vp + _cross_series(wp, r_series)
            x_in = torch.stack([wp, vr, gp], 1)
            w, v, g = _rot_t_apply(x_in, trig, cst, i).unbind(1)
        axis_qd = a[None, :, None] * qd_j[i][:, None, :]
        if cst.revolute[i]:
            w = w + axis_qd
        else:
            v = v + axis_qd
        if save is not None:
            save["x"].append(x_in)
        trigs.append(trig)
        poss.append(r_series)
        ws.append(w)
        vs.append(v)
        gs.append(g)

    # spatial momentum and net wrench [f_i; n_i] (M+1, 2, 3, B) per body, accumulated in the
    # backward pass; for short chunks all bodies at once (the joint axis a batch axis of every
    # op: n times fewer ops and autograd nodes), for long ones per body (cache-sized operands)
    wrench_in = None if save is None else save.setdefault("wrench_in", [])
    batched = n * b <= BATCH_BODIES
    if save is not None:
        save["batched"] = batched
    if batched:
        w_all, v_all, g_all = (torch.stack(x, 1) for x in (ws, vs, gs))  # (L+1, n, 3, B)
        wrench = _net_wrench(w_all, v_all, g_all, cst.spatial, cst.gravity_wrench, fo, wrench_in)
        nf = list(wrench.unbind(1))
    else:
        nf = [
            _net_wrench(ws[i], vs[i], gs[i], cst.spatial[i], cst.gravity_wrench[i], fo, wrench_in)
            for i in range(n)
        ]

    if save is not None:
        save["nf"] = nf  # final once the loop below has run
    taus: list[Tensor] = [zeros3[: fo + 1, 0]] * n
    for i in range(n - 1, -1, -1):
        fn = nf[i]
        a = cst.axis[i]
        sel = fn.unbind(1)[1 if cst.revolute[i] else 0]
        tau = (sel * a[None, :, None]).sum(1)
        if cst.use_damping:
            tau = tau + cst.damping[i] * qd_j[i][: fo + 1]
        if cst.use_armature:
            tau = tau + cst.armature[i] * S.derivative_series(qd_j[i][: fo + 2])
        taus[i] = tau
        p = cst.parent[i]
        if p < 0:
            continue
        trig = trigs[i]
        rf, rn = _rot_apply(fn, None if trig is None else trig[: fo + 1], cst, i)
        r_series = poss[i]
        if r_series is not None:
            # prismatic: bwd_tree's moment used the constant r_tree; add the moving part
            moving = qpos_j[i][: fo + 1, None, :] * (cst.rot_tree[i] @ cst.axis[i])[None, :, None]
            rn = rn + _cross_series(moving, rf)
        nf[p] = nf[p] + torch.stack([rf, rn], 1)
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
    adjoint = _adjoint_applies(qc, cst)
    if adjoint:
        most = max(1, ADJOINT_CHUNK * 8 // qc.element_size())
        step = -(-bsz // -(-bsz // most)) if bsz else 1  # ceil(B / number of chunks)
    else:
        step = GRAD_CHUNK if torch.is_grad_enabled() and qc.requires_grad else CHUNK
    outs = []
    # chunks by split: its backward is one cat (a slice's backward writes a zero tensor of the
    # whole batch per chunk: quadratic in B, at B = 1e5 it doubled the backward)
    for chunk in x.split(step, -1) if bsz else (x,):
        outs.append(_rnea_chunk(chunk.contiguous(), cst, gravity, adjoint))
    out = outs[0] if len(outs) == 1 else torch.cat(outs, -1)
    return out.permute(0, 2, 1)


def _mass_chunk(qc: Tensor, cst: RneaConsts) -> Tensor:
    """Mass-matrix series on one chunk: qc (K+1, n, B) -> (K+1, n rows, n cols, B).

    Column j is the joint force for a unit acceleration of joint j at rest without gravity,
    ``M(q) e_j``: the RNEA with zero velocities, so only accelerations propagate (no derivative
    of the series is taken: every quantity keeps the order K of ``q``). All n columns run
    together on an extra axis.
    """
    order = qc.shape[0] - 1
    n, b = qc.shape[1], qc.shape[2]
    zeros = torch.zeros((order + 1, n, 3, b), dtype=qc.dtype, device=qc.device)
    trigs: list[Tensor | None] = []
    moving: list[Tensor | None] = []
    alphas: list[Tensor] = []  # angular accelerations (K+1, n cols, 3, B)
    accs: list[Tensor] = []  # linear accelerations of the body origins
    wrenches: list[Tensor] = []  # stacked [f; n] (K+1, 2, n cols, 3, B)
    for i in range(n):
        p = cst.parent[i]
        a = cst.axis[i]
        trig = _sin_omc(qc[:, i]) if cst.revolute[i] else None
        shift = None
        if not cst.revolute[i]:
            shift = qc[:, i, None, :] * (cst.rot_tree[i] @ a)[None, :, None]  # r - r_tree
        if p < 0:
            alpha, acc = zeros, zeros
        else:
            lin = accs[p] + torch.matmul(cst.neg_skew_r[i], alphas[p])  # a_p + alpha_p x r
            if shift is not None:
                lin = lin + _cross_series(alphas[p], shift[:, None].expand_as(alphas[p]))
            x = _rot_t_apply(torch.stack([alphas[p], lin], 1), trig, cst, i)
            alpha, acc = x[:, 0], x[:, 1]
        unit = torch.zeros((order + 1, n, 3, 1), dtype=qc.dtype, device=qc.device)
        unit[0, i] = a[:, None]  # the unit acceleration of column i, a constant series
        if cst.revolute[i]:
            alpha = alpha + unit
        else:
            acc = acc + unit
        trigs.append(trig)
        moving.append(shift)
        alphas.append(alpha)
        accs.append(acc)
        wr = torch.matmul(cst.spatial[i], torch.cat([alpha, acc], -2))  # [n; f]
        wrenches.append(torch.stack([wr[..., 3:, :], wr[..., :3, :]], 1))
    rows: list[Tensor] = [zeros[:, :, 0]] * n
    for i in range(n - 1, -1, -1):
        fn = wrenches[i]
        sel = fn[:, 1] if cst.revolute[i] else fn[:, 0]
        rows[i] = (sel * cst.axis[i][:, None]).sum(-2)  # (K+1, n cols, B)
        if cst.use_armature:
            rows[i] = (
                rows[i]
                + cst.armature[i]
                * (torch.arange(n) == i).to(qc)[:, None]
                * (torch.arange(order + 1) == 0).to(qc)[:, None, None]
            )
        p = cst.parent[i]
        if p < 0:
            continue
        rf, rn = _rot_apply(fn, trigs[i], cst, i)
        shift = moving[i]
        if shift is not None:
            rn = rn + _cross_series(shift[:, None].expand_as(rf), rf)
        wrenches[p] = wrenches[p] + torch.stack([rf, rn], 1)
    return torch.stack(rows, 1)


def mass_matrix_coeffs(qc: Tensor, cst: RneaConsts) -> Tensor:
    """Series of the joint-space mass matrix ``M(q)`` along a joint trajectory.

    Args:
        qc: (K+1, B, n) normalised Taylor coefficients of the joint values, K >= 0.
        cst: model constants in ``qc``'s dtype and device.

    Returns:
        (K+1, B, n, n) normalised Taylor coefficients of ``M(q(t))`` [kg m^2 / s^j],
        armature on the diagonal.
    """
    bsz = qc.shape[1]
    x = qc.permute(0, 2, 1)
    step = max(1, CHUNK // max(qc.shape[2], 1))  # the n columns multiply the work per sample
    outs = [
        _mass_chunk(x[:, :, s : s + step].contiguous(), cst) for s in range(0, max(bsz, 1), step)
    ]
    out = outs[0] if len(outs) == 1 else torch.cat(outs, -1)
    return out.permute(0, 3, 1, 2)
