"""Serial chains by the product of exponentials, and their hyper-states (paper Section V).

A :class:`ScrewChain` is given by its spatial screw axes at the zero configuration: a unit
direction ``u_k`` and a point ``p_k`` on each axis, so that the screw is ``(u_k, u0_k)`` with
``u0_k = p_k x u_k`` (eq. (50)) for a revolute joint and ``(0, u_k)`` for a prismatic one. The
pose of the last body is the product of exponentials (eq. (47))::

    g(q) = exp(S_1 q_1) exp(S_2 q_2) ... exp(S_n q_n) M

(``M`` is an optional home pose, identity by default; ``h`` does not depend on it).

Two routes give the hyper-state ``h = g~ g^-1`` (eqs. (39)-(40)) for hyper joint values ``q~``:

* ``method="theorem2"`` (default, fast): Theorem 2, eq. (48),
  ``h = exp(J_1 dq_1) ... exp(J_n dq_n)`` with the *current* spatial screws
  ``J_k = Ad_{P_(k-1)(q)} S_k`` (``P_(k-1)`` the plain pose of the joints before ``k``) and the
  nilpotent increments ``dq_k = q~_k - q_k`` (eqs. (51), (54)). Implemented by
  :func:`theorem2_coeffs` on plain coefficient stacks.
* ``method="poe"`` (reference): the ordinary product of exponentials evaluated with
  :class:`~torch_hyper.HyperTensor` arithmetic on ``q~`` (eq. (52)), then normalised by the plain
  inverse pose (eq. (39)).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import cast

import torch
import torch.autograd.forward_ad as fwAD
from torch import Tensor

from ._se3 import HyperSE3
from ._tensor import HyperTensor

__all__ = ["ScrewChain", "theorem2_coeffs", "plain_poe"]

_JOINT_TYPES = ("revolute", "prismatic")


# ---------------------------------------------------------------------------------------------
# Plain-tensor kernels. Internal layout is "batch last": (..., B) with the sample axis innermost,
# so every elementwise op runs over long contiguous rows. The 3x3 / 3x4 blocks are far too small
# for BLAS (batched tiny GEMMs are slower than broadcasting), so products are written as a few
# broadcast multiply-adds. Samples are processed in chunks that stay in cache.
# ---------------------------------------------------------------------------------------------

#: samples per chunk in :func:`theorem2_coeffs`. Eager torch costs a few microseconds per op and
#: a chunk takes about 135 ops (K=4, n=7), so chunks must be long; the buffers take about 5 kB
#: per sample (10 MB per plan at 2048), bounding the memory of any batch size. 2048-4096 were
#: fastest on a 2-core machine with 512 kB L2 per core and 8 MB L3.
CHUNK = 2048

# flat index of (w x) into [0, w1, w2, w3, -w1, -w2, -w3]
_SKEW_INDEX = (0, 6, 2, 3, 0, 4, 5, 1, 0)


def _skew(w: Tensor, dim: int = 0) -> Tensor:
    """Vector (3 on axis ``dim``) -> matrix ``(w x)`` (3, 3 on axes ``dim``, ``dim+1``)."""
    pad = torch.cat([torch.zeros_like(w.narrow(dim, 0, 1)), w, -w], dim)
    idx = torch.tensor(_SKEW_INDEX, device=w.device)
    out = pad.index_select(dim, idx)
    return out.unflatten(dim, (3, 3))


def _sin_1mcos_nilpotent(x: Tensor) -> tuple[Tensor, Tensor]:
    """Series of ``sin x`` and ``1 - cos x`` for a nilpotent ``x`` (no e^0 term), eq. (31).

    From ``s' = c x'``, ``c' = -s x'`` with ``s_0 = 0``, ``c_0 = 1`` and hence ``c_1 = 0``; the
    terms those zeros kill are skipped. Writing ``d = 1 - c`` (``d_0 = d_1 = 0``)::

        m s_m = m x_m - sum_(i=1..m-2) i x_i d_(m-i),    m d_m = sum_(i=1..m-1) i x_i s_(m-i)

    Args:
        x: (K, ...) coefficients 1..K of the argument.

    Returns:
        (K, ...) coefficients 1..K of ``sin x`` and of ``1 - cos x``.
    """
    order = x.shape[0]
    ix = {i: x[i - 1] * float(i) for i in range(1, order + 1)}
    s: dict[int, Tensor] = {}
    d: dict[int, Tensor] = {1: torch.zeros_like(x[0])}
    for m in range(1, order + 1):
        acc = ix[m]
        for i in range(1, m - 1):
            acc = acc.addcmul(ix[i], d[m - i], value=-1.0)
        s[m] = acc / m
        if m >= 2:
            acc = ix[1] * s[m - 1]
            for i in range(2, m):
                acc = acc.addcmul(ix[i], s[m - i])
            d[m] = acc / m
    return torch.stack([s[m] for m in range(1, order + 1)]), torch.stack(
        [d[m] for m in range(1, order + 1)]
    )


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

    def plan(self, order: int, b: int) -> _Plan:
        """Cached :class:`_Plan` for (order, chunk size) in this thread (a few kept)."""
        key = (order, b, threading.get_ident())
        plan = self._plans.pop(key, None)
        if plan is None:
            plan = _Plan(self, order, b)
        self._plans[key] = plan  # most recent last
        while len(self._plans) > 4:
            self._plans.pop(next(iter(self._plans)))
        return plan


class _Plan:
    """Preallocated buffers and prebuilt views for the fast Theorem-2 product of one chunk.

    In eager torch building a view costs a few microseconds, as much as a multiply-add over a
    whole chunk, and a fresh output of more than 128 kB is a fresh mmap (page faults on first
    touch). So every buffer is allocated once, every view the kernel needs is made once, and
    :meth:`run` is only a sequence of ``out=``/in-place ops on them (about 135 per chunk at
    K=4, n=7). Not differentiable; :func:`_theorem2_block` is the autograd twin.
    """

    def __init__(self, cst: _ChainConsts, order: int, b: int) -> None:
        dtype, device = cst.eye3.dtype, cst.eye3.device
        n = cst.n
        self.order, self.b, self.cst = order, b, cst

        def buf(*shape: int) -> Tensor:
            return torch.zeros(shape, dtype=dtype, device=device)

        self.q = buf(order + 1, n, b)
        q0 = self.q[0]
        # stage A: local factors x_k = exp(S_k q_k), top rows, (n, 3, 4, b)
        self.sin0, self.omc0 = buf(n, b), buf(n, b)
        self.x = buf(n, 3, 4, b)
        self.a_ops = []
        if cst.any_revolute:
            self.a_ops.append((cst.x1[..., None], self.sin0[:, None, None, :]))
            self.a_ops.append((cst.x2[..., None], self.omc0[:, None, None, :]))
        if not cst.all_revolute:
            self.a_ops.append((cst.x3[..., None], q0[:, None, None, :]))
        self.x_diag = torch.diagonal(self.x[:, :, :3], dim1=1, dim2=2)
        # stage B: poses, prev[k] = P_(k-1) (prev[0] = I is set here once)
        self.prev = buf(n + 1, 3, 4, b)
        self.prev[0] = cst.base[:, :, None]
        self.b_ops = []
        for k in range(1, n):
            t, xk, dst = self.prev[k], self.x[k], self.prev[k + 1]
            self.b_ops.append(
                (
                    dst,
                    [(t[:, j, None, :], xk[j]) for j in range(3)],
                    dst[:, 3],
                    t[:, 3],
                )
            )
        if order == 0:
            return
        # stage C: current screws [J | J^2] (n, 3, 8, b); the zero diagonal of (w x) is set here
        pk = self.prev[:n]
        self.wc = buf(n, 3, 2, b)
        self.c_ops = [(pk[:, :, j, None, :], cst.vec[:, None, j, :, None]) for j in range(4)]
        w = self.wc[:, :, 0]
        cp = self.wc[:, :, 1]
        if cst.all_revolute:
            self.wr = w
        else:
            self.wr = buf(n, 3, b)
            self.w_all = w
        wr = self.wr
        self.jj = jj = buf(n, 3, 8, b)
        # (w x) = [[0, -w2, w1], [w2, 0, -w0], [-w1, w0, 0]]
        self.skew_ops = [
            (jj[:, 0, 1], wr[:, 2], -1.0),
            (jj[:, 0, 2], wr[:, 1], 1.0),
            (jj[:, 1, 0], wr[:, 2], 1.0),
            (jj[:, 1, 2], wr[:, 0], -1.0),
            (jj[:, 2, 0], wr[:, 1], -1.0),
            (jj[:, 2, 1], wr[:, 0], 1.0),
        ]
        v = jj[:, :, 3]
        self.v = v
        self.cross_v = _cross_ops(v, cp, wr)  # v = c x w: the moment of eq. (50)
        self.ww = jj[:, :, 4:7]
        self.ww_args = (wr[:, :, None, :], wr[:, None, :, :])
        self.ww_diag = torch.diagonal(self.ww, dim1=1, dim2=2)
        self.cross_wv = _cross_ops(jj[:, :, 7], wr, v)  # J^2 translation: w x v
        # stage D: series of sin(dq) and 1 - cos(dq). dq lands in sb (= q[1:]) and is turned
        # into sin(dq) in place; cb[0] (order 1 of 1 - cos) stays zero
        self.sb = self.q[1:]
        self.cb = buf(order, n, b)
        eb = buf(order, n, b) if order >= 5 else None
        self.zero = torch.zeros((), dtype=dtype, device=device)
        self.d_ops = _series_ops(self.sb, self.cb, eb)
        pris = [k for k in range(n) if not cst.revolute[k]]
        self.pris_dq = buf(order, len(pris), b) if pris else None
        self.pris_idx = torch.tensor(pris, dtype=torch.long, device=device)
        # stage E: the ordered product, h and the factor a_k
        self.h = buf(order, 3, 4, b)
        self.ak = buf(order, 3, 4, b)
        # (dst, s_k, J_k, dst[1:], c_k[1:], J_k^2): order 1 of 1 - cos(dq) is zero, skipped
        self.e_build = [
            (
                dst,
                self.sb[:, k, None, None, :],
                jj[k, None, :, :4],
                dst[1:],
                self.cb[1:, k, None, None, :],
                jj[k, None, :, 4:],
            )
            for k, dst in enumerate([self.h] + [self.ak] * (n - 1))
        ]
        self.e_ops = _toeplitz_ops(self.h, self.ak, order, [(j, 0, 3) for j in range(3)])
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
        self.e_ops_second = _toeplitz_ops(self.h, self.ak, order, support)

    def run(self) -> None:
        """Compute from ``self.q``; results in ``self.h`` (K, 3, 4, b), ``self.prev[n]``."""
        cst, order = self.cst, self.order
        q0 = self.q[0]
        # A: x_k = [I|0] + sin q X1 + (1 - cos q) X2 + q X3
        torch.sin(q0, out=self.sin0)
        torch.cos(q0, out=self.omc0)
        self.omc0.neg_().add_(1.0)
        first = True
        for mat, fac in self.a_ops:
            if first:
                torch.mul(mat, fac, out=self.x)
                first = False
            else:
                self.x.addcmul_(mat, fac)
        self.x_diag.add_(1.0)
        # B: P_k = P_(k-1) x_k (affine compose of top rows)
        self.prev[1].copy_(self.x[0])
        for dst, terms, dst3, t3 in self.b_ops:
            torch.mul(terms[0][0], terms[0][1], out=dst)
            dst.addcmul_(*terms[1])
            dst.addcmul_(*terms[2])
            dst3.add_(t3)
        if order == 0:
            return
        # C: [w | c] = P_(k-1) [[u, p], [0, 1]], then J = [(w x) | c x w], J^2 = [w w^T - I | w x v]
        torch.mul(*self.c_ops[0], out=self.wc)
        for mat, fac in self.c_ops[1:]:
            self.wc.addcmul_(mat, fac)
        if not cst.all_revolute:
            torch.mul(self.w_all, cst.revf[:, None, None], out=self.wr)
        for dst, src, sign in self.skew_ops:
            torch.mul(src, sign, out=dst)
        _run_cross(self.cross_v)
        if not cst.all_revolute:
            # prismatic screw (0, w): J = [0 | w]; its J^2 term has a zero series
            self.v.addcmul_(self.w_all, (1.0 - cst.revf)[:, None, None])
        torch.mul(*self.ww_args, out=self.ww)
        self.ww_diag.sub_(1.0)  # (w x)^2 = w w^T - I for a unit w
        _run_cross(self.cross_wv)
        # D: sin(dq) in place over dq, and 1 - cos(dq) (see _series_ops)
        if self.pris_dq is not None:
            torch.index_select(self.sb, 1, self.pris_idx, out=self.pris_dq)
        for dst, x, y, value, how in self.d_ops:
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
        # E: h <- h (I + A_k), A_k = s J_k + c J_k^2 (eq. (48)); coefficient m gains
        # A_m + sum_(p=1..m-1) H_p A_(m-p). Bottom rows are zero, so H_p A needs only the 3x3
        # block of H_p; p runs downwards so that H_p is read before it is updated.
        h, ak = self.h, self.ak
        for k, (dst, s, jm, dst_hi, c_hi, j2) in enumerate(self.e_build):
            torch.mul(s, jm, out=dst)
            if order > 1:
                dst_hi.addcmul_(c_hi, j2)
            if k == 0:
                continue
            for tgt, hp, a in self.e_ops if k > 1 else self.e_ops_second:
                tgt.addcmul_(hp, a)
            h.add_(ak)


_SET, _ADD, _SUB = 0, 1, 2


def _series_ops(
    sb: Tensor, cb: Tensor, eb: Tensor | None
) -> list[tuple[Tensor, Tensor, Tensor, float, int]]:
    """Op list for ``s = sin x`` (in place over ``x`` in ``sb``) and ``d = 1 - cos x``.

    With ``x`` nilpotent (``x_0 = 0``), ``s' = (1 - d) x'`` and ``s^2 + (1 - d)^2 = 1`` give::

        s_m = x_m - sum_(i=1..m-2) (i/m) x_i d_(m-i),    d_m = (1/2) sum_(i+j=m) (s_i s_j + d_i d_j)

    so ``s_1 = x_1``, ``s_2 = x_2`` and ``d_1 = 0`` cost nothing, and ``d`` needs no ``x``. Where a
    later order still reads ``x_i`` (``3 <= i <= K-2``), ``e_i = x_i - s_i`` is kept in ``eb``.

    Args:
        sb: (K, n, b) holds x; becomes s. cb: (K, n, b) zeros; becomes d. eb: (K, n, b)
            scratch, needed when K >= 5.

    Returns:
        ``(dst, x, y, value, how)``: ``dst = value x y`` (_SET), ``dst += value x y`` (_ADD) or
        ``dst -= x`` (_SUB), in order.
    """
    order = sb.shape[0]
    ops: list[tuple[Tensor, Tensor, Tensor, float, int]] = []

    def xs(i: int) -> list[Tensor]:  # the parts of x_i
        return [sb[i - 1]] if i <= 2 or eb is None else [sb[i - 1], eb[i - 1]]

    for m in range(2, order + 1):
        if m >= 3:
            terms = [(xi, cb[m - i - 1], i / m) for i in range(1, m - 1) for xi in xs(i)]
            if eb is not None and 3 <= m <= order - 2:
                e = eb[m - 1]
                ops.append((e, terms[0][0], terms[0][1], terms[0][2], _SET))
                ops += [(e, x, y, v, _ADD) for x, y, v in terms[1:]]
                ops.append((sb[m - 1], e, e, 1.0, _SUB))
            else:
                ops += [(sb[m - 1], x, y, -v, _ADD) for x, y, v in terms]
        pairs = [(sb, i, m - i) for i in range(1, m // 2 + 1)]
        pairs += [(cb, i, m - i) for i in range(2, m // 2 + 1)]
        for t, (src, i, j) in enumerate(pairs):
            v = 1.0 if i < j else 0.5
            ops.append((cb[m - 1], src[i - 1], src[j - 1], v, _SET if t == 0 else _ADD))
    return ops


def _toeplitz_ops(
    h: Tensor, ak: Tensor, order: int, support: Sequence[tuple[int, int, int]]
) -> list[tuple[Tensor, Tensor, Tensor]]:
    """Views for ``H_m += sum_p H_p A_(m-p)`` over the columns ``j`` of ``H_p`` (rows ``i0:i1``)."""
    return [
        (h[p:, i0:i1], h[p - 1, i0:i1, j, None, :], ak[: order - p, j, None])
        for p in range(order - 1, 0, -1)
        for j, i0, i1 in support
    ]


def _cross_ops(
    out: Tensor, a: Tensor, b: Tensor
) -> list[tuple[Tensor, Tensor, Tensor, Tensor, Tensor]]:
    """Views for ``out = a x b`` over axis 1 of (n, 3, b) tensors."""
    return [
        (out[:, i], a[:, (i + 1) % 3], b[:, (i + 2) % 3], a[:, (i + 2) % 3], b[:, (i + 1) % 3])
        for i in range(3)
    ]


def _run_cross(ops: list[tuple[Tensor, Tensor, Tensor, Tensor, Tensor]]) -> None:
    for dst, a1, b2, a2, b1 in ops:
        torch.mul(a1, b2, out=dst)
        dst.addcmul_(a2, b1, value=-1.0)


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
    s, c = _sin_1mcos_nilpotent(dq)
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


def _differentiated(*ts: Tensor) -> bool:
    """True when any input is tracked by autograd, forward AD or a torch.func transform.

    The fast plan writes into preallocated buffers with ``out=`` ops, which no AD mode can
    follow; such inputs take the out-of-place twin instead.
    """
    if torch.is_grad_enabled() and any(t.requires_grad for t in ts):
        return True
    is_wrapped = getattr(torch._C._functorch, "is_functorch_wrapped_tensor", None)
    if is_wrapped is not None and any(is_wrapped(t) for t in ts):
        return True
    return any(fwAD.unpack_dual(t).tangent is not None for t in ts)


def theorem2_coeffs(
    qc: Tensor,
    axes: Tensor,
    points: Tensor,
    revolute: Sequence[bool],
    *,
    chunk: int | None = None,
    consts: _ChainConsts | None = None,
) -> tuple[Tensor, Tensor]:
    """Hyper-state of a product-of-exponentials chain by Theorem 2 (eq. (48)), plain tensors.

    Algorithm:

    1. Split the joint series into primal ``q`` and nilpotent increment ``dq`` (eq. (51)); the
       series of ``sin dq`` and ``1 - cos dq`` terminate because ``dq`` has no e^0 term.
    2. Walk the chain with the plain poses ``P_k`` and move every screw to its current place:
       direction ``w = R u_k``, axis point ``c = R p_k + t``, moment ``v = c x w``
       (eqs. (49)-(50) with the fixed-frame axis of joint k at the current configuration).
    3. Build ``exp(J dq) - I = sin(dq) J + (1 - cos dq) J^2`` (revolute: ``J^3 = -J`` for a
       unit zero-pitch screw) or ``dq J`` (prismatic, ``J^2 = 0``): no matrix exponential.
    4. Multiply the factors in order (eq. (48)). Only the top 3x4 block is stored (the bottom
       row of every non-constant coefficient is zero), the e^0 term of every factor is the
       identity, so coefficient m of a product gains ``A_m + sum_p H_p A_(m-p)`` over
       p = 1..m-1: a (K+1)-Toeplitz contraction done as 3(K-1) fused multiply-adds over the
       whole chunk of samples.

    Args:
        qc: (K+1, B, n) normalised Taylor coefficients of the joint values (coefficient j is
            q^(j)/j!).
        axes: (n, 3) unit screw directions at the zero configuration, dtype/device of ``qc``.
        points: (n, 3) a point on each axis (ignored for prismatic joints).
        revolute: n flags, True for revolute, False for prismatic.
        chunk: samples per block (default :data:`CHUNK`); autograd mode uses one block.
        consts: precomputed :class:`_ChainConsts` (optional, saves a few small ops).

    Returns:
        ``(hc, pose)``: ``hc`` (K+1, B, 3, 4) coefficients of the top three rows of ``h``
        (eq. (40); coefficient 0 is ``[I | 0]``); ``pose`` (B, 3, 4) top rows of the plain
        pose ``P_n(q)`` (no home pose).
    """
    if qc.ndim != 3:
        raise ValueError(f"qc must have shape (K+1, B, n), got {tuple(qc.shape)}")
    order = qc.shape[0] - 1
    batch = qc.shape[1]
    if consts is None:
        consts = _ChainConsts(axes, points, revolute)
    if qc.shape[2] != consts.n:
        raise ValueError(f"qc has {qc.shape[2]} joints, the chain has {consts.n}")
    grad = _differentiated(qc, axes, points)
    step = batch if grad else max(1, chunk or CHUNK)
    dtype, device = qc.dtype, qc.device
    if grad:
        # one block, out of place: autograd needs every intermediate intact
        qb = qc.permute(0, 2, 1)
        h, top = _theorem2_block(qb, consts)
        top0 = consts.base.reshape(1, 1, 3, 4).expand(1, batch, 3, 4)
        hc = torch.cat([top0, h.permute(0, 3, 1, 2)], 0)
        return hc, top.permute(2, 0, 1)
    hc = torch.empty((order + 1, batch, 3, 4), dtype=dtype, device=device)
    hc[0] = consts.base
    pose = torch.empty((batch, 3, 4), dtype=dtype, device=device)
    if batch == 0:
        return hc, pose
    # equal chunks (rounded up to 16 lanes) rather than full ones and a short tail: at B = 1e4
    # five chunks of 2000 instead of 2048, saving the work on lanes that are dropped
    n_chunks = -(-batch // step)
    plan = consts.plan(order, min(batch, -(-batch // (16 * n_chunks)) * 16))
    for b0 in range(0, batch, plan.b):
        b1 = min(b0 + plan.b, batch)
        r = b1 - b0
        # a short last chunk reuses the full plan: the stale lanes hold finite values of the
        # previous chunk, every op is lane-wise, and their results are dropped
        plan.q[:, :, :r].copy_(qc[:, b0:b1].permute(0, 2, 1))
        plan.run()
        if order > 0:
            hc[1:, b0:b1] = plan.h[..., :r].permute(0, 3, 1, 2)
        pose[b0:b1] = plan.prev[-1][..., :r].permute(2, 0, 1)
    return hc, pose


def plain_poe(
    q: Tensor,
    axes: Tensor,
    points: Tensor,
    revolute: Sequence[bool],
    consts: _ChainConsts | None = None,
) -> Tensor:
    """Plain batched product of exponentials ``P_n(q)`` (eq. (47), no home pose).

    Args:
        q: (..., n) joint values.
        axes: (n, 3) unit directions. points: (n, 3) points on the axes.
        revolute: n flags.
        consts: precomputed :class:`_ChainConsts` of the same chain (optional).

    Returns:
        (..., 4, 4) pose.
    """
    batch_shape = q.shape[:-1]
    n = q.shape[-1]
    _, top = theorem2_coeffs(q.reshape(1, -1, n), axes, points, revolute, consts=consts)
    return _assemble_pose(top, batch_shape)


def _assemble_pose(top: Tensor, batch_shape: torch.Size) -> Tensor:
    """(B, 3, 4) top rows -> (*batch, 4, 4) homogeneous pose."""
    bottom = top.new_tensor([0.0, 0.0, 0.0, 1.0]).expand(top.shape[0], 1, 4)
    return torch.cat([top, bottom], 1).reshape(batch_shape + (4, 4))


# ---------------------------------------------------------------------------------------------
# The chain object
# ---------------------------------------------------------------------------------------------


class ScrewChain:
    """Serial chain by product of exponentials of spatial screws (eq. (47)).

    Args:
        axes: (n, 3) screw directions at the zero configuration, in the base frame. Normalised
            to unit length; a zero (or non-finite) axis raises ``ValueError``.
        points: (n, 3) a point on each joint axis (units of length of your choice; all lengths
            and the ``a_j`` of the hyper-state come out in the same unit). For a prismatic
            joint the point is not used.
        joint_types: n strings ``"revolute"`` or ``"prismatic"``; default all revolute.
        home: optional (4, 4) pose of the end body at ``q = 0`` (the ``M`` of
            ``g = prod exp(S_k q_k) M``). It changes ``pose`` but not ``h``, ``Phi_j``, ``a_j``.

    Raises:
        ValueError: wrong shapes, zero or non-finite axes, unknown joint type, bad home pose.
        TypeError: ``joint_types`` given as a single string.
    """

    def __init__(
        self,
        axes: Tensor | Sequence[Sequence[float]],
        points: Tensor | Sequence[Sequence[float]],
        joint_types: Sequence[str] | None = None,
        *,
        home: Tensor | Sequence[Sequence[float]] | None = None,
    ) -> None:
        ax = torch.as_tensor(axes).detach().to(dtype=torch.float64, device="cpu")
        pt = torch.as_tensor(points).detach().to(dtype=torch.float64, device="cpu")
        if ax.ndim != 2 or ax.shape[1] != 3 or ax.shape[0] < 1:
            raise ValueError(f"axes must have shape (n, 3) with n >= 1, got {tuple(ax.shape)}")
        if pt.shape != ax.shape:
            raise ValueError(
                f"points must have the shape of axes {tuple(ax.shape)}, got {tuple(pt.shape)}"
            )
        if not bool(torch.isfinite(ax).all()) or not bool(torch.isfinite(pt).all()):
            raise ValueError("axes and points must be finite")
        norms = torch.linalg.vector_norm(ax, dim=1)
        bad = (norms < 1e-12).nonzero().flatten().tolist()
        if bad:
            raise ValueError(f"axis {bad[0]} has zero length; every joint needs a direction")
        n = ax.shape[0]
        if joint_types is None:
            types = ["revolute"] * n
        else:
            if isinstance(joint_types, str):
                raise TypeError(
                    "joint_types must be a sequence of strings, one per joint, not a string"
                )
            types = [str(jt).lower() if isinstance(jt, str) else jt for jt in joint_types]
            if len(types) != n:
                raise ValueError(f"joint_types has {len(types)} entries for {n} joints")
            for i, jt in enumerate(types):
                if jt not in _JOINT_TYPES:
                    raise ValueError(
                        f"joint {i}: unknown joint type {jt!r}; expected 'revolute' or 'prismatic'"
                    )
        if home is None:
            hm = None
        else:
            hm = torch.as_tensor(home).detach().to(dtype=torch.float64, device="cpu")
            if hm.shape != (4, 4):
                raise ValueError(f"home must be a (4, 4) pose, got {tuple(hm.shape)}")
            bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
            if not torch.equal(hm[3], bottom) or not bool(torch.isfinite(hm).all()):
                raise ValueError("home must be a finite homogeneous transform, last row 0 0 0 1")
        self._axes = ax / norms.unsqueeze(1)
        self._points = pt
        self._types = tuple(types)
        self._revolute = tuple(jt == "revolute" for jt in types)
        self._home = hm
        self._cache: dict[tuple[torch.dtype, torch.device], tuple[object, ...]] = {}

    @classmethod
    def from_pk(cls, serial_chain: object, tool: object = None) -> ScrewChain:
        """The ScrewChain of a serial pytorch-kinematics chain.

        Same as :func:`torch_hyper.pk.screw_chain_from_pk` (imported lazily, so that this
        module does not need pytorch-kinematics).

        Args:
            serial_chain: a ``pytorch_kinematics`` serial chain.
            tool: optional tool frame, as in :func:`torch_hyper.pk.screw_chain_from_pk`.
        """
        from .pk import screw_chain_from_pk

        return screw_chain_from_pk(serial_chain, tool)  # type: ignore[arg-type]

    # -- description -----------------------------------------------------------------------

    @property
    def dof(self) -> int:
        """Number of joints n."""
        return self._axes.shape[0]

    @property
    def axes(self) -> Tensor:
        """(n, 3) unit directions (float64 copy)."""
        return self._axes.clone()

    @property
    def points(self) -> Tensor:
        """(n, 3) points on the axes (float64 copy)."""
        return self._points.clone()

    @property
    def joint_types(self) -> tuple[str, ...]:
        """Joint types, ``"revolute"`` or ``"prismatic"``."""
        return self._types

    @property
    def home(self) -> Tensor:
        """(4, 4) home pose ``M`` (identity unless given)."""
        if self._home is None:
            return torch.eye(4, dtype=torch.float64)
        return self._home.clone()

    def screws(self) -> Tensor:
        """(n, 6) spatial screws ``[u_k, u0_k]`` at q = 0 (eq. (50); prismatic: ``[0, u_k]``)."""
        mom = torch.linalg.cross(self._points, self._axes, dim=1)
        rev = torch.tensor(self._revolute, dtype=torch.bool).unsqueeze(1)
        return torch.cat([torch.where(rev, self._axes, 0.0), torch.where(rev, mom, self._axes)], 1)

    def __repr__(self) -> str:
        kinds = "".join("R" if r else "P" for r in self._revolute)
        return f"ScrewChain(dof={self.dof}, joints={kinds!r})"

    def _params(self, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, Tensor, Tensor]:
        return self._consts(dtype, device)[:3]  # type: ignore[return-value]

    def _consts(self, dtype: torch.dtype, device: torch.device) -> tuple[object, ...]:
        key = (dtype, device)
        if key not in self._cache:
            axes = self._axes.to(dtype=dtype, device=device)
            points = self._points.to(dtype=dtype, device=device)
            home = self.home.to(dtype=dtype, device=device)
            self._cache[key] = (axes, points, home, _ChainConsts(axes, points, self._revolute))
        return self._cache[key]

    def _check_q(self, shape: torch.Size, dtype: torch.dtype) -> None:
        if len(shape) < 1 or shape[-1] != self.dof:
            raise ValueError(f"q must have shape (..., {self.dof}), got {tuple(shape)}")
        if not dtype.is_floating_point:
            raise TypeError(f"q must be a floating-point tensor, got {dtype}")

    # -- plain kinematics ------------------------------------------------------------------

    def forward_kinematics(self, q: Tensor) -> Tensor:
        """Plain pose ``g(q)`` (eq. (47)) for plain joint values.

        Args:
            q: (..., n) joint values (radians / length units).

        Returns:
            (..., 4, 4) pose of the end body, home pose included.
        """
        if isinstance(q, HyperTensor):
            raise TypeError("forward_kinematics takes plain joint values; use transform(q)")
        q = torch.as_tensor(q)
        self._check_q(q.shape, q.dtype)
        axes, points, home, consts = self._consts(q.dtype, q.device)
        return plain_poe(q, axes, points, self._revolute, consts) @ home  # type: ignore[arg-type,operator]

    # -- hyper kinematics ------------------------------------------------------------------

    def transform(self, q: HyperTensor) -> HyperTensor:
        """Hyper pose ``g~`` by the ordinary POE evaluated on hyper joint values (eq. (52)).

        Each factor is ``exp(S q~) = I + sin(q~) S + (1 - cos q~) S^2`` (revolute) or
        ``I + q~ S`` (prismatic) in 4x4 form, built and multiplied with HyperTensor arithmetic.
        This is the reference route; :meth:`hyper_state` is much faster.

        Args:
            q: HyperTensor (..., n) joint values.

        Returns:
            HyperTensor (..., 4, 4), home pose included.
        """
        if not isinstance(q, HyperTensor):
            raise TypeError(
                "transform needs a HyperTensor q (e.g. torch_hyper.variable(...)); "
                "use forward_kinematics for plain joint values"
            )
        self._check_q(q.shape, q.dtype)
        axes, points, home = self._params(q.dtype, q.device)
        eye4 = torch.eye(4, dtype=q.dtype, device=q.device)
        g: Tensor | None = None
        for k in range(self.dof):
            qk = q[..., k, None, None]
            s_hat = torch.zeros(4, 4, dtype=q.dtype, device=q.device)
            if self._revolute[k]:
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

    def hyper_state(self, q: HyperTensor, method: str = "theorem2") -> HyperSE3:
        """Hyper-state of the end body for hyper joint values.

        Args:
            q: HyperTensor (..., n) hyper joint values of order K (e.g. a trajectory's Taylor
                expansion at one or many time samples).
            method: ``"theorem2"`` (eq. (48), fast, default) or ``"poe"`` (ordinary POE on
                hyper values, then ``h = g~ g^-1``; reference).

        Returns:
            :class:`HyperSE3` with batch shape ``q.shape[:-1]`` and order K.
        """
        if not isinstance(q, HyperTensor):
            raise TypeError(
                "hyper_state needs a HyperTensor q (e.g. torch_hyper.variable(q0, order) or "
                "HyperTensor.from_derivatives(...))"
            )
        if method == "poe":
            return HyperSE3.from_transform(self.transform(q))
        if method != "theorem2":
            raise ValueError(f"unknown method {method!r}; expected 'theorem2' or 'poe'")
        return self.hyper_state_coeffs(q.coeffs)

    def hyper_state_coeffs(self, qc: Tensor) -> HyperSE3:
        """:meth:`hyper_state` by Theorem 2 from a plain coefficient stack.

        Args:
            qc: (K+1, ..., n) normalised Taylor coefficients of the joint values.

        Returns:
            :class:`HyperSE3` with batch shape ``qc.shape[1:-1]``.
        """
        qc = torch.as_tensor(qc)
        if qc.ndim < 2:
            raise ValueError(f"qc must have shape (K+1, ..., {self.dof}), got {tuple(qc.shape)}")
        self._check_q(qc.shape[1:], qc.dtype)
        axes, points, home, consts = self._consts(qc.dtype, qc.device)
        batch_shape = qc.shape[1:-1]
        order = qc.shape[0] - 1
        hc, top = theorem2_coeffs(
            qc.reshape(order + 1, -1, self.dof),
            axes,  # type: ignore[arg-type]
            points,  # type: ignore[arg-type]
            self._revolute,
            consts=consts,  # type: ignore[arg-type]
        )
        pose = _assemble_pose(top, batch_shape)
        if self._home is not None:
            pose = pose @ home  # type: ignore[operator]
        return HyperSE3(hc.reshape((order + 1,) + batch_shape + (3, 4)), pose)
