"""Theorem 2 on a frame tree: hyper transforms of every frame of a pk chain in one pass.

Paper eq. (48) gives the hyper-state of a serial chain as a product of exponentials of the
*current* screws times the nilpotent increments, ``h = exp(J_1 dq_1) ... exp(J_n dq_n)``. In a
tree the product along the path to a frame is shared with every frame below it, so

    h_f = h_(parent moving joint of f) exp(J_f dq_f),        T_f = T_(parent) S_f M_f(q_f),

with ``S_f`` pk's static offset of frame f (link offset times joint offset) and ``M_f`` the joint
motion (rotation about or translation along the joint axis through the frame origin). A fixed
frame has the ``h`` of its nearest moving ancestor; its pose is that ancestor's pose times a
constant. The hyper transform of a frame is ``g~_f = h_f T_f`` (eq. (39)).

Three implementations of the same algorithm: :class:`torch_hyper.pk._tree_plan._Plan`
(preallocated buffers, a prebuilt list of ``out=``/in-place ops; no autograd), the out-of-place
:meth:`TreeKernel.run` (followed by every AD mode; used for forward AD and torch.func), and for
plain reverse mode the plan plus a hand-derived adjoint without a reverse sweep of the
products (the wrench form of :mod:`torch_hyper.pk._tree_grad`), read off the results when they
hold every parent frame (:mod:`torch_hyper.pk._tree_wrench`), else with a rerun of the forward.

The kernel therefore runs only over the moving joints, *level by level*: all joints with the
same number of moving ancestors are processed together (parents gathered by index), so the
number of torch ops grows with the depth of the tree, not with its number of frames; runs of
in-place multiply-adds are fused into single foreach calls. Layout is batch-last, ``(..., b)``,
as in the serial kernel; the sample axis is processed in chunks (:data:`CHUNK` samples, and
:data:`BACK_CHUNK` in the backward, which works chunk by chunk from the results or a rerun of
the forward, so its memory is that of one chunk beyond the results at any batch size). On wide
chunks the forward runs one level at a time in one-level buffers that stay in cache, and writes
each frame into the result as soon as its level is done (:mod:`torch_hyper.pk._tree_plan`); a
tree does so depth first, one joint per level (:attr:`TreeKernel.wide`), where the work of
each level is the same as the serial kernel's but its buffers are one joint wide.
Forward AD and torch.func take the out-of-place twin on the whole block. Result blocks are
reused across calls once the caller has dropped them
(:func:`torch_hyper.pk._tree_pool.output_blocks`).
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Sequence
from typing import Any

import pytorch_kinematics as pk
import torch
import torch.autograd.forward_ad as fwAD
from torch import Tensor

from .._constants import building_constants
from .._reuse import PLAN_BYTES, storage_bytes, trim
from .._series import sin_1mcos_nilpotent
from . import _tree_plan
from ._tree_geometry import _check_rotation, _compose, _depth_first, _rot_mul, _skew3
from ._tree_grad import TreeFunction
from ._tree_plan import _Plan
from ._tree_pool import chunking, forward_plan, hold_kernel, output_blocks

__all__ = ["TreeKernel", "chunking", "tree_kernel", "tree_transforms"]

#: samples per chunk without autograd (the buffers take about (K+1) * frames * 150 bytes per
#: sample; 2048 keeps a chunk of the iiwa 7 at K = 4 in a few MB).
CHUNK = 2048
#: most samples per chunk under reverse mode (at most :data:`CHUNK` is used)
BACK_CHUNK = 512
#: forward buffer bytes per chunk (as :meth:`TreeKernel.lanes` estimates them, about twice
#: what a forward-only level plan holds), and forward + backward under reverse mode
_PLAN_BYTES = 128 << 20
_BACK_BYTES = 24 << 20


#: every live :class:`TreeKernel` (for :func:`release`)
_KERNELS: weakref.WeakSet[TreeKernel] = weakref.WeakSet()


class TreeKernel:
    """Constants of a pk chain for the tree kernel (built once per chain, dtype and device).

    Args:
        chain: a pytorch-kinematics ``Chain`` or ``SerialChain``.
        keep: the moving frames (pk frame indices) to run, all of them by default. With
            ``keep``, the kernel covers only the frames whose moving ancestors all are in it
            (:attr:`covered`; :func:`tree_kernel` passes the moving ancestors of the frames
            asked for, so that a subset of frames costs its own subtree, not the whole tree).

        dfs: number the moving frames depth first, each its own level (one joint per step:
            the forward of wide chunks, :attr:`wide`), instead of breadth first, a level per
            depth (all joints of a depth in one step: few torch calls).

    Attributes:
        wide: the kernel for the forward alone on wide chunks: this one for a serial chain,
            else its depth-first twin. Level by level, a breadth-first level of several
            joints works on buffers several joints wide that leave the cache between its
            steps; depth first, each joint continues its parent's product in place, as the
            serial kernel does (the 29-frame tree at B = 1e4: see :func:`tree_transforms`).

    Raises:
        ValueError: a moving joint whose axis is not of unit length (pk's own FK then does not
            describe a rotation; the caller falls back to the lift route and names the joint).
    """

    def __init__(
        self, chain: pk.Chain, keep: frozenset[int] | None = None, dfs: bool = False
    ) -> None:
        dtype, device = chain.dtype, torch.device(chain.device)
        nf = int(chain._num_frames)
        parent = [int(v) for v in chain._direct_parent_idx.tolist()]
        jtype = [int(v) for v in chain.joint_type_indices.tolist()]
        self.parent, self.moving_frame = parent, [t != 0 for t in jtype]
        #: frames this kernel computes: those whose moving ancestors are all kept
        self.covered = [False] * nf
        jidx = [int(v) for v in chain.joint_indices.tolist()]
        static = chain._static_offsets.detach().to("cpu", torch.float64)
        axes = chain.axes.detach().to("cpu", torch.float64)
        self.n_joints = int(chain.n_joints)
        self.dtype, self.device = dtype, device
        names = chain.get_joint_parameter_names()
        # Theorem 2's closed form exp(J dq) = I + sin J + (1 - cos) J^2 needs a unit axis; pk's
        # own FK uses the axis as stored, so a float32-normalised axis in a float64 chain
        # (pk's readers) would differ from it by ~1e-8: such chains take the lift route.
        tol = 8.0 * torch.finfo(dtype).eps
        for f in range(nf):
            if jtype[f] != 0:
                norm = float(torch.linalg.vector_norm(axes[jidx[f]]))
                if abs(norm - 1.0) > tol:
                    raise ValueError(
                        f"joint {names[jidx[f]]!r} has an axis of length 1{norm - 1.0:+.2g}, "
                        f"not 1 to {dtype} rounding"
                    )
        eye = torch.eye(4, dtype=torch.float64)
        # anchor[f]: the moving frame whose h and pose frame f inherits (-1: the fixed root);
        # rel[f]: pose of f relative to its anchor (identity for a moving frame)
        anchor = [-1] * nf
        rel = [eye] * nf
        pre: dict[
            int, Tensor
        ] = {}  # moving f: C_f = (pose of parent rel. to its anchor) S_f, pre-motion offset
        level: dict[int, int] = {}
        for f in range(nf):  # pk's frames are in breadth-first order: parents come first
            p = parent[f]
            if (p >= 0 and not self.covered[p]) or (
                jtype[f] and keep is not None and f not in keep
            ):
                continue  # left out (the pruned kernel of a subset of frames)
            self.covered[f] = True
            pa = anchor[p] if p >= 0 else -1
            prel = rel[p] if p >= 0 else eye
            if jtype[f] == 0:
                anchor[f], rel[f] = pa, prel @ static[f]
            else:
                anchor[f], rel[f] = f, eye
                pre[f] = prel @ static[f]
                level[f] = (level[pa] if pa >= 0 else 0) + 1
                _check_rotation(pre[f], chain.idx_to_frame[f], dtype)
        if dfs:
            moving = _depth_first(level, [anchor[p] if p >= 0 else -1 for p in parent])
        else:
            moving = sorted(level, key=lambda f: (level[f], f))
        slot = {f: i + 1 for i, f in enumerate(moving)}  # slot 0: the identity / zero h
        slot[-1] = 0
        nm = len(moving)
        self.nm = nm
        self.joint_of = torch.tensor([jidx[f] for f in moving], dtype=torch.long, device=device)
        rev = [jtype[f] == 1 for f in moving]
        self.any_rev, self.all_rev = any(rev), all(rev)
        self.rev = torch.tensor(rev, dtype=torch.bool, device=device)
        # levels: contiguous ranges of the moving list, with their parents' slots
        self.levels: list[tuple[int, int, Tensor | slice]] = []
        self.level_parents: list[list[int]] = []
        i = 0
        while i < nm:
            j = i + 1
            while not dfs and j < nm and level[moving[j]] == level[moving[i]]:
                j += 1
            ps = [slot[anchor[parent[f]] if parent[f] >= 0 else -1] for f in moving[i:j]]
            if ps == list(range(ps[0], ps[0] + len(ps))):
                sel: Tensor | slice = slice(ps[0], ps[0] + len(ps))
            else:
                sel = torch.tensor(ps, dtype=torch.long, device=device)
            self.levels.append((i, j, sel))
            self.level_parents.append(ps)
            i = j
        self.depth = len(self.levels)
        #: the same kernel with its moving frames in depth-first order, one per level (see
        #: :attr:`wide`)
        self.dfs = dfs
        self.wide = TreeKernel(chain, keep, dfs=True) if not dfs and nm > self.depth else self
        # local factor x_f(q) = C_f M_f(q) = C + sin q X1 + (1 - cos q) X2 + q X3 (top 3x4)
        x0 = torch.zeros(nm, 3, 4, dtype=torch.float64)
        x1, x2, x3 = torch.zeros_like(x0), torch.zeros_like(x0), torch.zeros_like(x0)
        vec = torch.zeros(nm, 4, 2, dtype=torch.float64)  # [C_R a, C_t; 0, 1]
        for i, f in enumerate(moving):
            c = pre[f]
            a = axes[jidx[f]]
            k = _skew3(a[None])[0]
            x0[i] = c[:3]
            if rev[i]:
                x1[i, :, :3] = c[:3, :3] @ k
                x2[i, :, :3] = c[:3, :3] @ (k @ k)
            else:
                x3[i, :, 3] = c[:3, :3] @ a
            vec[i, :3, 0] = c[:3, :3] @ a
            vec[i, :3, 1] = c[:3, 3]
            vec[i, 3, 1] = 1.0

        def cast(t: Tensor) -> Tensor:
            return t.to(device=device, dtype=dtype)

        self.x0, self.x1, self.x2, self.x3 = cast(x0), cast(x1), cast(x2), cast(x3)
        self.vec = cast(vec)
        self.base = cast(eye[:3])
        self.eye3 = cast(eye[:3, :3])
        self.frame_names = [chain.idx_to_frame[f] for f in range(nf)]
        self.frame_anchor_slot = [slot[anchor[f]] for f in range(nf)]
        self.frame_rel = cast(torch.stack(rel)[:, :3])  # (nf, 3, 4)
        self.frame_rel_is_eye = [bool(torch.equal(r, eye)) for r in rel]
        # the backward from the outputs (:mod:`._tree_wrench`): each moving frame's pk parent
        # frame and [S_R a, S_t; 0, 1] of its static offset S (T_f = T_parent S M_f(q))
        self.joint_parent_frame = [parent[f] for f in moving]
        vecp = torch.zeros(nm, 4, 2, dtype=torch.float64)
        for i, f in enumerate(moving):
            vecp[i, :3, 0] = static[f][:3, :3] @ axes[jidx[f]]
            vecp[i, :3, 1] = static[f][:3, 3]
            vecp[i, 3, 1] = 1.0
        self.vec_parent = cast(vecp)
        self._plans: dict[tuple[int, int, tuple[int, ...], bool, int], _Plan] = {}
        self._out_pool: dict[tuple[object, ...], list[Tensor]] = {}
        #: backward plans from the results (:func:`._tree_wrench.output_adjoint`)
        self._out_adjoints: dict[tuple[object, ...], object] = {}
        #: pruned kernels of frame subsets (:func:`tree_kernel`), by their moving frames
        self._pruned: dict[frozenset[int], TreeKernel] = {}
        self._subsets: dict[tuple[int, ...], TreeKernel] = {}
        #: one frame by the serial screw kernel (:func:`._bridge._one_frame`), by frame
        self._screw_routes: dict[int, Any] = {}
        _KERNELS.add(self)

    def for_frames(self, chain: pk.Chain, frames: Sequence[int]) -> TreeKernel:
        """The kernel to run for ``frames``: this one, or (when the frames' moving ancestors are
        fewer than all moving frames) a pruned kernel of just those (cached, a few kept)."""
        key = tuple(frames)
        got = self._subsets.pop(key, None)
        if got is None:
            keep: set[int] = set()
            for f in frames:
                while f >= 0 and (f not in keep or not self.moving_frame[f]):
                    if self.moving_frame[f]:
                        keep.add(f)
                    f = self.parent[f]
            if len(keep) == self.nm:
                got = self
            else:
                moving = frozenset(keep)
                got = self._pruned.pop(moving, None)
                if got is None:
                    with building_constants():
                        got = TreeKernel(chain, moving)
                self._pruned[moving] = got
                trim(self._pruned, _PRUNED)
        self._subsets[key] = got  # most recent last
        trim(self._subsets, 4 * _PRUNED)
        return got

    def lanes(self, order: int, n_frames: int, backward: bool = False) -> int:
        """Samples per chunk for this kernel: a power of two whose buffers stay near the
        cache (about :data:`_PLAN_BYTES` of forward buffers, :data:`_BACK_BYTES` under
        reverse mode, whose backward adds about as much again), at most :data:`CHUNK`
        (and :data:`BACK_CHUNK`) and at least 64.

        Measured on the iiwa 7 (7 joints) and the 29-frame tree (24 joints), order 4, B = 1e4,
        1 thread: forward, 2048 lanes were the fastest for both on a 2-core AMD EPYC (1 MB L2,
        32 MB L3; the tree's level plan then holds 54 MB: 87 ms against 94 ms at 1024 and
        109 ms at 512 lanes, interleaved minima), and within the noise of 1024 and 512 on an
        earlier 2-core Xeon: fewer, longer chunks halve the torch calls, which outweighs
        leaving the cache. Under reverse mode 512 and 256 were about the fastest (Xeon). This
        gives 2048 / 2048 forward and 512 / 256 under reverse mode.
        """
        nm, k = self.nm, order
        per_lane = (
            2 * k * (nm + 1) * 12 + 3 * nm * 12 + 30 * nm + 3 * k * nm + (k + 1) * n_frames * 16
        ) * self.x0.element_size()
        budget, cap = (_BACK_BYTES, min(CHUNK, BACK_CHUNK)) if backward else (_PLAN_BYTES, CHUNK)
        fit = max(64, budget // max(per_lane, 1))
        return min(cap, 1 << (fit.bit_length() - 1))

    def plan(self, order: int, b: int, frames: tuple[int, ...], keep: bool = True) -> _Plan:
        """Cached :class:`_Plan` for (order, chunk, frames, keep) in this thread (a few kept).

        ``keep=False``: a forward-only plan (see :mod:`torch_hyper.pk._tree_plan`); where that
        changes nothing (few lanes) the ``keep=True`` plan is returned.
        """
        keep = keep or b < _tree_plan._LEVEL_LANES or self.nm == 0
        key = (order, b, frames, keep, threading.get_ident())
        plan = self._plans.pop(key, None)
        if plan is None:
            with building_constants():  # buffers outlive this call's mode
                plan = _Plan(self, order, b, frames, keep)
                plan.nbytes = storage_bytes(plan)
        self._plans[key] = plan  # most recent last
        trim(self._plans, 4, PLAN_BYTES)
        return plan

    # ---------------------------------------------------------------------------------------

    def run(self, q: Tensor, frames: Sequence[int]) -> Tensor:
        """Hyper transforms of ``frames`` for one block of samples, out of place.

        The differentiable twin of :class:`_Plan` (autograd, forward AD and torch.func follow
        it); same algorithm, with per-slot lists instead of preallocated buffers.

        Args:
            q: (K+1, n, b) normalised Taylor coefficients of the joint values, batch last.
            frames: pk frame indices to return.

        Returns:
            (K+1, F, 3, 4, b): coefficients of the top three rows of ``g~_f`` (the bottom row is
            ``[0, 0, 0, 1]`` in coefficient 0 and zero above).
        """
        order = q.shape[0] - 1
        b = q.shape[-1]
        nm = self.nm
        slots_t: list[Tensor] = [self.base[:, :, None].expand(3, 4, b)]
        slots_h: list[Tensor | None] = [None]
        if nm:
            qm = q[:, self.joint_of]  # (K+1, nm, b), the moving frames' joints
            q0 = qm[0]
            # A: local plain factors x_f(q_f), all moving frames at once
            x = self.x0[..., None].expand(nm, 3, 4, b)
            if self.any_rev:
                x = x + self.x1[..., None] * torch.sin(q0)[:, None, None, :]
                x = x + self.x2[..., None] * (1.0 - torch.cos(q0))[:, None, None, :]
            if not self.all_rev:
                x = x + self.x3[..., None] * q0[:, None, None, :]
            # B: poses level by level
            tps = []
            for (i, j, _), ps in zip(self.levels, self.level_parents):
                tp = torch.stack([slots_t[p] for p in ps], 0)
                slots_t.extend(_compose(tp, x[i:j]).unbind(0))
                tps.append(tp)
            if order > 0:
                a = self._increments(qm, torch.cat(tps, 0), order)  # (K, nm, 3, 4, b)
                for (i, j, _), ps in zip(self.levels, self.level_parents):
                    al = a[:, i:j]
                    hps = [slots_h[p] for p in ps]
                    if all(h is None for h in hps):
                        slots_h.extend(al.unbind(1))
                        continue
                    zero = al.new_zeros(al[:, 0].shape)
                    hp = torch.stack([zero if h is None else h for h in hps], 1)
                    rows = []
                    for m in range(order):
                        acc = hp[m] + al[m]
                        for p in range(m):  # H_(p+1) A_(m-p)
                            acc = acc + _rot_mul(hp[p], al[m - p - 1])
                        rows.append(acc)
                    slots_h.extend(torch.stack(rows, 0).unbind(1))
        c0, hi = [], []
        for f in frames:
            sl = self.frame_anchor_slot[f]
            t = slots_t[sl]
            if not self.frame_rel_is_eye[f]:
                t = _compose(t[None], self.frame_rel[f][None, ..., None])[0]
            c0.append(t)
            if order > 0:
                h = slots_h[sl]
                if h is None:
                    hi.append(t.new_zeros((order, 3, 4, b)))
                else:  # G_j = H_j T (eq. (39): g~ = h g); H's bottom rows are zero
                    g = _rot_mul(h, t[None])
                    hi.append(torch.cat([g[:, :, :3], g[:, :, 3:] + h[:, :, 3:]], 2))
        out = torch.stack(c0, 0)[None]
        if order == 0:
            return out
        return torch.cat([out, torch.stack(hi, 1)], 0)

    def _increments(self, qm: Tensor, tp: Tensor, order: int) -> Tensor:
        """``A_f = exp(J_f dq_f) - I`` of every moving frame, (K, nm, 3, 4, b) top rows.

        ``J_f`` is the current screw (eqs. (49)-(50)) read from the parent pose ``tp``; for a
        revolute joint ``exp(J dq) - I = sin(dq) J + (1 - cos dq) J^2``, for a prismatic one
        ``dq J``.
        """
        # current screws from the parent poses: direction w, axis point c, moment v = c x w
        wc = tp[:, :, 0, None, :] * self.vec[:, None, 0, :, None]
        for j in range(1, 4):
            wc = wc + tp[:, :, j, None, :] * self.vec[:, None, j, :, None]
        w, cp = wc[:, :, 0], wc[:, :, 1]  # (nm, 3, b)
        v = torch.linalg.cross(cp, w, dim=1)
        if not self.all_rev:
            rev = self.rev[:, None, None]
            v = torch.where(rev, v, w)  # prismatic screw (0, w): J = [0 | w], J^2 = 0
            w = torch.where(rev, w, 0.0)
        z = torch.zeros_like(w[:, 0])
        skew = torch.stack(
            [
                torch.stack([z, -w[:, 2], w[:, 1]], 1),
                torch.stack([w[:, 2], z, -w[:, 0]], 1),
                torch.stack([-w[:, 1], w[:, 0], z], 1),
            ],
            1,
        )  # (nm, 3, 3, b)
        jm = torch.cat([skew, v[:, :, None]], 2)  # (nm, 3, 4, b)
        s, d = sin_1mcos_nilpotent(qm[1:])
        if not self.all_rev:
            s = torch.where(self.rev[None, :, None], s, qm[1:])
        a = s[:, :, None, None, :] * jm[None]
        j2 = None
        if order > 1 and self.any_rev:
            ww = w[:, :, None] * w[:, None, :] - self.eye3[None, :, :, None]
            if not self.all_rev:
                ww = torch.where(self.rev[:, None, None, None], ww, 0.0)
            j2 = torch.cat([ww, torch.linalg.cross(w, v, dim=1)[:, :, None]], 2)
            a = a + d[:, :, None, None, :] * j2[None]
        return a


def _ad_mode(t: Tensor) -> str:
    """How ``t`` is differentiated: "none", "reverse" (plain autograd only) or "other".

    "other" (forward AD, a torch.func transform) takes the out-of-place twin, which every AD
    mode follows; "reverse" takes the hand-derived backward of :mod:`._tree_grad`.
    """
    is_wrapped = getattr(torch._C._functorch, "is_functorch_wrapped_tensor", None)
    if is_wrapped is not None and is_wrapped(t):
        return "other"
    if fwAD.unpack_dual(t).tangent is not None:
        return "other"
    if torch.is_grad_enabled() and t.requires_grad:
        return "reverse"
    return "none"


_CACHE_ATTR = "_torch_hyper_tree_kernel"
#: pruned kernels kept per chain (distinct sets of moving frames)
_PRUNED = 8


def _geometry_tensors(chain: pk.Chain) -> tuple[Tensor, ...]:
    """The chain tensors a :class:`TreeKernel` is built from (pk's FK reads the same ones)."""
    return (
        chain._static_offsets,
        chain.axes,
        chain.joint_type_indices,
        chain.joint_indices,
        chain._direct_parent_idx,
    )


def _chain_key(chain: pk.Chain) -> tuple[object, ...]:
    """What the cached kernel of ``chain`` was built from: pk's tensors (held, so that their ids
    cannot be reused), their version counters (an in-place edit, ``optimizer.step()`` included,
    bumps them), the dtype and the device."""
    tensors = _geometry_tensors(chain)
    return (tensors, tuple(t._version for t in tensors), chain.dtype, str(chain.device))


def _snapshot(chain: pk.Chain) -> tuple[Tensor, ...] | None:
    """Copies of the (small) offset and axis tensors of a CPU chain, compared on every call:
    edits that no version counter sees (through ``.data`` or numpy) rebuild the kernel too. On
    an accelerator the comparison would wait for the device on every call: versions only."""
    if torch.device(chain.device).type != "cpu":
        return None
    with building_constants():  # kept on the chain: plain, even from inside a torch.func call
        return (chain._static_offsets.detach().clone(), chain.axes.detach().clone())


def _same_chain(chain: pk.Chain, cached: tuple[Any, ...]) -> bool:
    key, snap = cached[0], cached[1]
    tensors = _geometry_tensors(chain)
    if any(a is not b for a, b in zip(tensors, key[0])) or key[2:] != (
        chain.dtype,
        str(chain.device),
    ):
        return False
    versions = tuple(t._version for t in tensors)
    if snap is None:
        return versions == key[1]
    # offsets and axes by value (a version bump with the same values keeps the kernel)
    return versions[2:] == key[1][2:] and bool(
        torch.equal(chain._static_offsets.detach(), snap[0])
        and torch.equal(chain.axes.detach(), snap[1])
    )


def tree_kernel(chain: pk.Chain, frames: Sequence[int] | None = None) -> TreeKernel:
    """The (cached) :class:`TreeKernel` of ``chain`` for its current geometry, dtype and device.

    With ``frames``, the kernel of just their moving ancestors where that is fewer than all
    (:meth:`TreeKernel.for_frames`): the end frame of a humanoid's arm runs the arm's joints.

    The cache lives on the chain object and holds pk's own offset, axis and index tensors,
    compared by identity (held, so their ids cannot be reused) and by version counter, and on
    a CPU chain the offsets and axes by value: ``chain.to(...)``, which replaces them, and any
    edit of them in place (an optimiser step on ``chain._static_offsets``, a write through
    ``.data``) rebuild it, as pk's own FK reads the edited tensors.
    """
    cached = getattr(chain, _CACHE_ATTR, None)
    if cached is not None and _same_chain(chain, cached):
        kern: TreeKernel | ValueError = cached[2]
    else:
        try:
            with building_constants():  # cached on the chain: plain whatever this call's mode
                kern = TreeKernel(chain)
        except ValueError as err:  # a chain the kernel cannot take: the reason is cached too
            kern = err
        setattr(chain, _CACHE_ATTR, (_chain_key(chain), _snapshot(chain), kern))
    hold_kernel(chain, _CACHE_ATTR)
    if isinstance(kern, ValueError):
        raise ValueError(str(kern))
    return kern if frames is None else kern.for_frames(chain, frames)


def tree_transforms(kern: TreeKernel, qc: Tensor, frames: Sequence[int]) -> list[Tensor]:
    """Hyper transforms of ``frames`` for a batch, by the tree kernel.

    Args:
        kern: the chain's :class:`TreeKernel`.
        qc: (K+1, B, n) normalised Taylor coefficients of the joint values (chain dtype).
        frames: pk frame indices.

    Returns:
        F tensors (K+1, B, 4, 4), in the order of ``frames``: coefficients of the hyper
        transforms ``g~_f = h_f T_f``; coefficient j is the j-th normalised Taylor coefficient
        of the frame pose. They are views with the sample axis innermost in memory.
    """
    missing = [kern.frame_names[f] for f in frames if not kern.covered[f]]
    if missing:
        raise ValueError(f"frames {missing} are not in this pruned kernel (see tree_kernel)")
    order = qc.shape[0] - 1
    batch = qc.shape[1]
    nfr = len(frames)
    qb = qc.permute(0, 2, 1)  # (K+1, n, B)
    mode = _ad_mode(qc)
    if mode != "none":
        if mode == "reverse":
            return list(TreeFunction.apply(qc, kern, tuple(frames)))
        top = kern.run(qb, frames)  # (K+1, F, 3, 4, B), differentiable
        bottom = qc.new_zeros((order + 1, nfr, 1, 4, batch))
        bottom[0, :, 0, 3] = 1.0
        full = torch.cat([top, bottom], 2).permute(0, 1, 4, 2, 3)
        return [full[:, i] for i in range(nfr)]
    step, lanes = chunking(batch, kern.lanes(order, nfr))
    # batch-last storage (padded to whole chunks), returned as (K+1, B, 4, 4) views: the plan
    # copies every frame (bottom rows included) into it as soon as the frame is done: a reused
    # block never keeps what was in it, even edits no version counter saw (through numpy). Large
    # results get one block per frame: a block above glibc's mmap threshold (32 MB) is fresh
    # memory on every call, and its page faults cost more than the kinematics.
    per_frame = nfr > 1 and (order + 1) * nfr * 16 * lanes * qc.element_size() > _ONE_BLOCK
    shapes = [(order + 1, 1 if per_frame else nfr, 4, 4, lanes)]
    if per_frame:
        shapes += [(order + 1, 1, 4, 4, lanes)] * (nfr - 1)
    blocks = output_blocks(kern, shapes, qc)
    if batch > 0 and nfr > 0:
        plan = forward_plan(kern, order, step, tuple(frames))
        for b0 in range(0, batch, step):
            r = min(step, batch - b0)
            plan.load(qb, b0, r)
            if per_frame:
                plan.run(per_frame=[blk[:, 0, ..., b0 : b0 + step] for blk in blocks])
            else:
                plan.run(blocks[0][..., b0 : b0 + step])
    views = [blk[..., :batch].permute(0, 1, 4, 2, 3) for blk in blocks]
    return [v[:, i] for v in views for i in range(v.shape[1])]


#: result size (bytes) above which every frame gets its own block
_ONE_BLOCK = 8 << 20


def release() -> None:
    """Drop the plans, result pools and adjoints every tree kernel keeps between calls.

    Results already returned keep their own memory; a pending backward keeps what its forward
    saved and stays exact (it reruns what a released plan no longer holds).
    """
    for kern in list(_KERNELS):
        kern._plans.clear()
        kern._out_pool.clear()
        kern._out_adjoints.clear()
