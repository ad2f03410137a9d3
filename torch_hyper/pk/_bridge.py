"""Hyper-states of pytorch-kinematics chains: the tree kernel, pk's own FK on HyperTensors, screws.

Routes from a pk ``Chain``/``SerialChain`` to exact higher-order kinematics:

* :func:`forward_kinematics` (default ``method="tree"``) runs the frame-tree kernel of
  :mod:`torch_hyper.pk._tree`: Theorem 2 (eq. (48)) along the tree, every frame in one pass,
  sharing path prefixes, level by level. Anything it does not cover falls back to the lift route
  below with a one-line warning naming the reason.
* :func:`forward_kinematics` with ``method="lift"`` (the reference) runs pk's own batched FK
  (``Chain.forward_kinematics_tensor``) on hyper joint values under :func:`torch_hyper.lift`,
  so that the buffers pk allocates with ``torch.zeros``/``eye``/``empty`` are hyper and every
  frame of the tree comes out as a hyper transform in one pass, following pk's conventions
  exactly (URDF, SDF and MJCF chains alike).
* :func:`screw_chain_from_pk` reads the spatial screws of a serial chain at its zero
  configuration and returns a :class:`torch_hyper.ScrewChain`, whose Theorem-2 product (paper
  eq. (48)) is much faster than running pk's code on hyper numbers.

pk calls covered with HyperTensor joint values (all under ``with torch_hyper.lift(K):``; the
functions here enter that mode themselves):

* ``Chain.forward_kinematics(q)`` and ``Chain.forward_kinematics(q, frame_indices)``: dict of
  ``Transform3d`` whose ``get_matrix()`` is a HyperTensor (B, 4, 4);
* ``Chain.forward_kinematics_tensor(q, analytical_grad=False)`` (and with the default
  ``analytical_grad=True``, which under lift takes the same autograd-exact path, because a
  HyperTensor reports ``requires_grad=False`` there): HyperTensor (num_frames, B, 4, 4);
* ``SerialChain.forward_kinematics(q, end_only=True/False)`` with the serial chain's joints;
* ``SerialChain.jacobian(q)``: the hyper geometric Jacobian (B, 6, n), i.e. the Taylor
  expansion of J(q(t));
* ``Transform3d.get_matrix()`` on those results;
* pk's rotation conversions of those matrices: ``matrix_to_quaternion``,
  ``matrix_to_euler_angles``, ``matrix_to_axis_angle``, ``matrix_to_rotation_6d``,
  ``quaternion_to_axis_angle`` (their max/argmax selections decide on the primal).

These are the calls the tests check against nested ``torch.func.jvp`` (tests/test_pk_bridge.py).

pk's default ``analytical_grad=True`` attaches a first-order ``autograd.Function`` to FK run on
``q.detach()``; with hyper inputs that would cut the coefficients' autograd graph. The functions
here always call ``analytical_grad=False``, and ``lift`` keeps unmodified pk calls off that
path. Any other pk function given a HyperTensor runs only through the HyperTensor op table, never
plain-tensor maths: it raises ``NotImplementedError`` naming the torch op that has no rule or
the Python value it needed (e.g. ``so3_log_map``, which branches on a float of its input, and
pk's IK solvers), or,
where every op it uses has a rule, it runs but is not checked here (e.g. ``Transform3d.
transform_points``, ``compose``, ``inverse``). pk FK outside ``lift`` raises ``TypeError`` (pk
would write hyper values into plain buffers).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import cast

import pytorch_kinematics as pk
import torch
from pytorch_kinematics.transforms import Transform3d
from torch import Tensor

from .._lift import suspend_lift
from .._normalise import WIDE
from .._se3 import HyperSE3
from .._tensor import HyperTensor, lift
from ..chain import ScrewChain
from ._serial import serial_chain
from ._tree import TreeKernel, _ad_mode, tree_kernel, tree_transforms
from ._tree_geometry import _ROT_ULPS

__all__ = ["forward_kinematics", "forward_kinematics_tensor", "hyper_states", "screw_chain_from_pk"]


def _check_chain(chain: object) -> pk.Chain:
    if not isinstance(chain, pk.Chain):
        raise TypeError(
            f"expected a pytorch_kinematics Chain or SerialChain, got {type(chain).__name__}"
        )
    return chain


def _check_q(chain: pk.Chain, q: object) -> HyperTensor:
    if isinstance(q, Mapping):
        q = _from_dict(chain, q)
    if not isinstance(q, HyperTensor):
        raise TypeError(
            f"q must be a HyperTensor (..., n) of joint values or a dict {{joint name: "
            f"HyperTensor}}, got {type(q).__name__}, e.g. "
            "torch_hyper.HyperTensor.from_coeffs(c) with c (K+1, ..., n); for plain joint values "
            "call pk's chain.forward_kinematics directly"
        )
    if q.ndim < 1 or q.shape[-1] != chain.n_joints:
        names = chain.get_joint_parameter_names()
        raise ValueError(
            f"q must have shape (..., {chain.n_joints}) for the joints {names}, "
            f"got {tuple(q.shape)}"
        )
    if q.device != torch.device(chain.device):
        raise ValueError(f"q is on {q.device} but the chain is on {chain.device}")
    if not q.dtype.is_floating_point:
        raise TypeError(f"q must be floating point, got {q.dtype}")
    if q.dtype != chain.dtype:
        # documented: joint values are cast to the chain's dtype (pk's own FK fails otherwise)
        q = HyperTensor.from_coeffs(q.coeffs.to(chain.dtype))
    return cast(HyperTensor, q)


def _from_dict(chain: pk.Chain, q: Mapping[object, object]) -> HyperTensor:
    """``{joint name: value}`` (pk's dict form) -> HyperTensor (..., n) in pk's joint order.

    As pk's ``Chain.ensure_tensor``, every joint needs a value and a name that is not a joint
    is refused. Values are HyperTensors of one order (at least one) or plain numbers / tensors
    (held constant); their batch shapes broadcast. Cast to the chain's dtype.
    """
    names = chain.get_joint_parameter_names()
    extra = [k for k in q if k not in names]
    if extra:
        raise ValueError(f"q names {extra}, which are not joints of the chain; joints: {names}")
    missing = [k for k in names if k not in q]
    if missing:
        raise ValueError(f"q has no value for the joints {missing}; a dict q needs every joint")
    orders = {v.order for v in q.values() if isinstance(v, HyperTensor)}
    if not orders:
        raise TypeError(
            "q is a dict of plain values; give the joints HyperTensor values (for plain joint "
            "values call pk's chain.forward_kinematics directly)"
        )
    if len(orders) > 1:
        raise ValueError(f"the HyperTensor values of q have different orders {sorted(orders)}")
    order = orders.pop()
    stacks = []
    for name in names:
        v = q[name]
        if isinstance(v, HyperTensor):
            c = v.coeffs
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            c = torch.zeros((order + 1,), dtype=chain.dtype, device=chain.device)
            c[0] = v
        elif isinstance(v, Tensor) and not (v.is_complex() or v.dtype == torch.bool):
            c0 = v.to(dtype=chain.dtype)
            c = torch.cat([c0[None], c0.new_zeros((order,) + c0.shape)], 0)
        else:
            raise TypeError(
                f"q[{name!r}] must be a HyperTensor or a real number or tensor, "
                f"got {type(v).__name__}"
            )
        if c.device != torch.device(chain.device):
            raise ValueError(f"q[{name!r}] is on {c.device} but the chain is on {chain.device}")
        stacks.append(c.to(chain.dtype))
    try:
        batch = torch.broadcast_shapes(*(c.shape[1:] for c in stacks))
    except RuntimeError:
        shapes = {name: tuple(c.shape[1:]) for name, c in zip(names, stacks)}
        msg = f"the values of q have batch shapes that do not broadcast: {shapes}"
        raise ValueError(msg) from None
    full = (order + 1,) + tuple(batch)
    # batch shapes align at their trailing axes, after the coefficient axis
    aligned = [c.reshape(c.shape[:1] + (1,) * (len(full) - c.ndim) + c.shape[1:]) for c in stacks]
    return HyperTensor.from_coeffs(torch.stack([c.expand(full) for c in aligned], -1))


_METHODS = ("tree", "lift")


def _check_method(method: str) -> None:
    if method not in _METHODS:
        raise ValueError(f"unknown method {method!r}; expected 'tree' or 'lift'")


def _tree_route(chain: pk.Chain, q: HyperTensor, idx: list[int]) -> list[Tensor] | None:
    """Frame coefficient stacks (K+1, ..., 4, 4) by the tree kernel, or None to fall back."""
    try:
        traced = [n for n in ("_static_offsets", "axes") if _ad_mode(getattr(chain, n)) != "none"]
        if traced:
            # the kernel holds the geometry as constants: pk's own FK differentiates it
            raise ValueError(f"the chain's {' and '.join(traced)} are differentiated")
        kern = tree_kernel(chain, idx)  # a subset of frames runs just its subtree
    except ValueError as err:
        warnings.warn(
            f"torch_hyper.pk: tree kernel not used ({err}); using the slower lift route",
            stacklevel=3,
        )
        return None
    batch = tuple(q.shape[:-1])
    # the sample count explicitly: a chain without joints has n = 0 and no -1 to infer
    qc = q.coeffs.reshape(q.order + 1, math.prod(batch), chain.n_joints)
    one = _one_frame(chain, kern, qc, idx) if len(idx) == 1 else None
    out = tree_transforms(kern, qc, idx) if one is None else [one]
    shape = (q.order + 1,) + batch + (4, 4)
    return [t if t.shape == shape else t.reshape(shape) for t in out]


#: samples from which one frame under reverse mode takes the serial screw kernel (below, the
#: tree kernel's rerun adjoint is as fast)
_ONE_FRAME_SAMPLES = 1024


def _one_frame(chain: pk.Chain, kern: TreeKernel, qc: Tensor, idx: list[int]) -> Tensor | None:
    """One frame under plain reverse mode on many samples by the serial screw kernel, or None.

    The tree kernel's backward reruns the forward of a frame whose parent frames are not among
    the results (a single end frame): forward + backward then costs about 4x the forward at
    B = 1e4. The serial kernel (:class:`torch_hyper.ScrewChain` of the frame's path) tapes what
    its adjoint reads (about 2x) and writes the frame's hyper transform ``g~ = h g`` (eq. (39))
    straight from its buffers (:meth:`~torch_hyper.ScrewChain.hyper_transform_coeffs`). Built
    once per frame and checked once against the tree kernel; a path it does not reproduce (or
    cannot build) keeps the tree kernel.
    """
    if qc.shape[1] < _ONE_FRAME_SAMPLES or _ad_mode(qc) != "reverse" or kern.nm == 0:
        return None
    full = tree_kernel(chain)
    f = idx[0]
    if f not in full._screw_routes:
        full._screw_routes[f] = _screw_route(chain, kern, f)
    route = full._screw_routes[f]
    if route is None:
        return None
    screw, joints = route
    if joints is None:  # the path moves every joint, in order: no gather (nor its backward)
        return screw.hyper_transform_coeffs(qc)
    return screw.hyper_transform_coeffs(qc.index_select(-1, joints))


def _screw_route(
    chain: pk.Chain, kern: TreeKernel, f: int
) -> tuple[ScrewChain, Tensor | None] | None:
    """The screw chain of frame ``f``'s path and its joints' indices (None when they are all
    the chain's joints in order), if it reproduces the tree kernel (checked at random joint
    values, orders 0..3, to 1e3 ulp of the chain's dtype)."""
    try:
        serial = serial_chain(chain, chain.idx_to_frame[f])
        screw = screw_chain_from_pk(serial)
    except (ValueError, TypeError, RuntimeError):
        return None
    names = chain.get_joint_parameter_names()
    path = serial.get_joint_parameter_names()
    if len(path) != screw.dof or any(n not in names for n in path):
        return None
    joints = torch.tensor([names.index(n) for n in path], dtype=torch.long, device=chain.device)
    g = torch.Generator().manual_seed(0)
    q = torch.randn(4, 3, chain.n_joints, generator=g, dtype=torch.float64)
    q = q.to(dtype=chain.dtype, device=chain.device)
    with torch.no_grad():
        ref = tree_transforms(kern, q, [f])[0]
        got = screw.hyper_transform_coeffs(q.index_select(-1, joints))
    tol = 1e3 * torch.finfo(chain.dtype).eps * max(1.0, float(ref.abs().max()))
    if not bool((got - ref).abs().max() <= tol):
        return None
    identity = len(path) == chain.n_joints and bool(
        torch.equal(joints.cpu(), torch.arange(chain.n_joints))
    )
    return screw, None if identity else joints


def _frame_indices(chain: pk.Chain, frames: object) -> list[int]:
    """Frame names (or pk frame indices, as ``chain.get_frame_indices(...)`` gives them) ->
    pk frame indices; None for every frame, in pk's dict order."""
    if frames is None:
        # pk's own order for its dicts (depth-first frame names), not its internal BFS order
        return [chain.frame_to_idx[n] for n in chain.get_frame_names(exclude_fixed=False)]
    if isinstance(frames, str):
        frames = [frames]
    elif isinstance(frames, Tensor):
        if frames.is_floating_point() or frames.is_complex() or frames.dtype == torch.bool:
            raise TypeError(f"frame indices must be an integer tensor, got {frames.dtype}")
        frames = frames.reshape(-1).tolist()
    if not isinstance(frames, Iterable):
        raise TypeError(
            f"frames must be a frame name or a sequence of frame names, got {type(frames).__name__}"
        )
    nf = int(chain._num_frames)
    out = []
    for item in frames:
        if isinstance(item, str):
            if item not in chain.frame_to_idx:
                raise ValueError(
                    f"frame {item!r} is not in the chain; frames: {list(chain.frame_to_idx)}"
                )
            out.append(chain.frame_to_idx[item])
            continue
        if isinstance(item, Tensor) and item.numel() == 1 and not item.is_floating_point():
            item = item.item()
        if not isinstance(item, int) or isinstance(item, bool):
            raise TypeError(
                f"frames must be frame names (or pk frame indices), got {type(item).__name__}"
            )
        if not 0 <= item < nf:
            raise ValueError(f"frame index {item} is out of range for the {nf} frames")
        out.append(item)
    return out


def forward_kinematics_tensor(
    chain: pk.Chain, q: HyperTensor | Mapping[str, object], method: str = "tree"
) -> HyperTensor:
    """Hyper transforms of all frames, stacked (same layout as pk's own batched FK).

    Args:
        chain: a pytorch-kinematics ``Chain`` or ``SerialChain`` (any tree; revolute, prismatic
            and fixed joints), of the same dtype as ``q``.
        q: HyperTensor (..., n) hyper joint values of order K, joints in the order of
            ``chain.get_joint_parameter_names()`` (or a dict, as in :func:`forward_kinematics`);
            cast to the chain's dtype.
        method: ``"tree"`` (default, the frame-tree kernel) or ``"lift"`` (pk's own FK on
            HyperTensors, the reference).

    Returns:
        HyperTensor (num_frames, ..., 4, 4): the world (chain root) transform of every frame, in
        pk's frame order (``chain.idx_to_frame``); coefficient j is the j-th normalised Taylor
        coefficient of the frame's pose.

    Raises:
        TypeError: ``chain`` is not a pk chain or ``q`` is not a floating HyperTensor.
        ValueError: ``q`` has the wrong number of joints or is on another device.
    """
    with suspend_lift():  # plain buffers and kernels, even under a caller's lift
        chain = _check_chain(chain)
        q = _check_q(chain, q)
        _check_method(method)
        if method == "tree":
            frames = _tree_route(chain, q, list(range(chain._num_frames)))
            if frames is not None:
                return HyperTensor.from_coeffs(torch.stack(frames, 1))
        return _lift_tensor(chain, q)


#: bytes of pk's frame buffer (K+1, frames, b, 4, 4) per lift chunk (a few stay in 32 MiB L3)
_LIFT_CHUNK_BYTES = 8 * 2**20


def _lift_tensor(chain: pk.Chain, q: HyperTensor) -> HyperTensor:
    """pk's FK on hyper q (..., n): HyperTensor (num_frames, ..., 4, 4), in chunks of samples
    (each read/write of pk's frame buffer has a backward the size of all of it: keep it cached)."""
    batch = tuple(q.shape[:-1])
    b = math.prod(batch)  # pk's kernel wants (B, n); a 0-d batch becomes B = 1
    flat = q.coeffs.reshape(q.order + 1, b, chain.n_joints)
    frame_bytes = (q.order + 1) * chain._num_frames * 16 * flat.element_size()
    out = []
    # one split: a slice per chunk would zero-fill a gradient of all of q in each backward
    for c in flat.split(max(1, _LIFT_CHUNK_BYTES // frame_bytes), 1):
        with lift(q.order):
            # analytical_grad=False: pk's default runs FK on q.detach(), cutting our graph
            t = chain.forward_kinematics_tensor(HyperTensor.from_coeffs(c), analytical_grad=False)
        if not isinstance(t, HyperTensor):
            # would mean pk built its result without the lifted buffers: derivatives lost
            raise RuntimeError(
                "pytorch_kinematics returned a plain tensor for hyper joint values; this pk "
                "version is not supported by torch_hyper.pk (please report it)"
            )
        out.append(t.coeffs)
    c = out[0] if len(out) == 1 else torch.cat(out, 2)
    return HyperTensor.from_coeffs(c.reshape(c.shape[:2] + batch + (4, 4)))


def forward_kinematics(
    chain: pk.Chain,
    q: HyperTensor | Mapping[str, object],
    frames: Sequence[str] | str | Tensor | None = None,
    *,
    frame_names: Sequence[str] | str | Tensor | None = None,
    method: str = "tree",
) -> dict[str, HyperTensor]:
    """Hyper transforms of the frames of a pk chain, one pass over the frame tree.

    The default ``method="tree"`` runs Theorem 2 (eq. (48)) along pk's frame tree (see
    :mod:`torch_hyper.pk._tree`): ``g~_f = h_f T_f`` with ``h_f = h_parent exp(J_f dq_f)``. It
    covers every pk chain (revolute, prismatic, fixed joints, any branching); a chain it cannot
    take runs the lift route instead, with a one-line ``UserWarning`` naming why: a moving
    joint whose axis is not of unit length, or an offset in front of a joint whose rotation
    is not orthonormal to the chain's dtype rounding (pk's float32 readers moved to float64:
    Theorem 2 would differ from pk's FK by about 1e-7 in the derivatives), or geometry
    tensors being differentiated. ``method="lift"`` runs pk's own FK on HyperTensors (the
    reference; same numbers to rounding).

    Gradients w.r.t. the joint coefficients (every order): reverse mode runs the kernel's
    hand-derived, chunked adjoint (:mod:`torch_hyper.pk._tree_grad`); ``torch.func``
    transforms, forward-mode AD and second order (``create_graph=True``, e.g. a
    Hessian-vector product) differentiate its out-of-place twin. The kernel holds the chain's
    geometry as constants, rebuilt when pk's offset or axis tensors change (replaced, or
    edited in place); a chain whose ``_static_offsets`` or ``axes`` require grad takes the
    lift route, which differentiates them as pk does. Calls under ``torch.inference_mode()``
    work, and so do later calls outside it.

    Args:
        chain: a pytorch-kinematics ``Chain`` or ``SerialChain``.
        q: HyperTensor (..., n) hyper joint values (order K), joints in the order of
            ``chain.get_joint_parameter_names()``, or, as pk takes it, a dict
            ``{joint name: value}`` naming every joint (HyperTensors of one order; plain
            numbers or tensors are held constant; batch shapes broadcast). Cast to the
            chain's dtype (a float32 q on a float64 chain is computed in float64, a float64 q
            on a float32 chain in float32). Plain tensors and lists are refused: call pk.
        frames: frame names to return (a str for one), or pk frame indices (ints or an
            integer tensor, e.g. ``chain.get_frame_indices(...)``); None (default) for every
            frame of the chain, like pk. Keys are frame names; a frame named twice appears
            once. The tree route runs only the joints above them (one hand of a humanoid costs
            its arm, not the whole robot).
        frame_names: the same as ``frames`` (keyword spelling); give one of the two.
        method: ``"tree"`` (default) or ``"lift"``.

    Returns:
        dict frame name -> HyperTensor (..., 4, 4) world transform of that frame; coefficient j
        is the j-th normalised Taylor coefficient (``derivative(j)`` the j-th time derivative).
        With the tree kernel the coefficient stacks are views with the sample axis innermost.

    Raises:
        TypeError: ``chain`` is not a pk chain, ``q`` is not a floating HyperTensor (or a dict
            of them), or ``frames`` holds something that is not a name or an index.
        ValueError: wrong joint count, a dict q missing a joint or naming a non-joint, unknown
            frame name or index, devices differ, both ``frames`` and ``frame_names`` given, or
            an unknown method.
    """
    with suspend_lift():  # plain buffers and kernels, even under a caller's lift
        if frames is not None and frame_names is not None:
            raise ValueError("give frames or frame_names, not both")
        chain = _check_chain(chain)
        idx = _frame_indices(chain, frame_names if frames is None else frames)
        q = _check_q(chain, q)
        _check_method(method)
        if method == "tree":
            out = _tree_route(chain, q, idx)
            if out is not None:
                return {chain.idx_to_frame[i]: HyperTensor.from_coeffs(c) for i, c in zip(idx, out)}
        # one unbind: a select per frame would zero-fill a whole stack's gradient per frame
        stacks = _lift_tensor(chain, q).coeffs.unbind(1)
        return {chain.idx_to_frame[i]: HyperTensor.from_coeffs(stacks[i]) for i in idx}


def hyper_states(
    chain: pk.Chain,
    q: HyperTensor | Mapping[str, object],
    frames: Sequence[str] | str | Tensor | None = None,
    *,
    frame_names: Sequence[str] | str | Tensor | None = None,
    method: str = "tree",
) -> dict[str, HyperSE3]:
    """Hyper-states ``h = g~ g^-1`` (eqs. (39)-(40)) of the frames of a pk chain, one FK pass.

    For users who penalise the motion of points along the arm (every link), not only the tool.
    A penalty of a frame's origin alone needs no hyper-state: ``losses.snap_penalty(T)`` takes
    the frame's hyper transform from :func:`forward_kinematics`, and ``losses.snap_penalty``
    of its whole dict every frame's in one node (a state from here takes its origin from that
    transform too, and the dict returned here goes to a penalty the same way).

    Args:
        chain: a pytorch-kinematics ``Chain`` or ``SerialChain`` of q's dtype.
        q: HyperTensor (..., n) hyper joint values of order K (or a dict, as in
            :func:`forward_kinematics`).
        frames: frame names (or pk frame indices); None for every frame.
        frame_names: the same as ``frames`` (keyword spelling); give one of the two.
        method: ``"tree"`` (default) or ``"lift"``, as in :func:`forward_kinematics`.

    Returns:
        dict frame name -> :class:`torch_hyper.HyperSE3` with batch shape ``q.shape[:-1]``
        (``.phi(j)``, ``.a(j)``, ``.point(r)``, ``.pose``).

    Raises:
        TypeError, ValueError: as :func:`forward_kinematics`.
    """
    with suspend_lift():  # plain buffers and kernels, even under a caller's lift
        # a subset of frames runs only its subtree
        out = forward_kinematics(chain, q, frames, frame_names=frame_names, method=method)
        if not out:
            return {}
        batch = next(iter(out.values())).shape[:-2]
        if math.prod(batch) >= WIDE or len(out) == 1:
            # per frame: the tree kernel's results are tensors of their own, so each frame's
            # normalisation is its own autograd node (views of one stacked result would make
            # autograd zero-fill the whole stack once per frame in the backward)
            return {name: HyperSE3.from_transform(t, check=False) for name, t in out.items()}
        # few samples: the op count dominates, so all frames are normalised in one call and
        # handed out as views (their zero-filled cotangents are small)
        stacked = HyperTensor.from_coeffs(torch.stack([t.coeffs for t in out.values()], 1))
        states = HyperSE3.from_transform(stacked, check=False)
        c, pose = states.coeffs, states.pose
        views = {name: HyperSE3(c[:, k], pose[k]) for k, name in enumerate(out)}
        for name, state in views.items():
            state._set_source(out[name].coeffs)  # each state is its own frame's normalisation
        return views


# ---------------------------------------------------------------------------------------------
# Screws
# ---------------------------------------------------------------------------------------------


def _branch_point(chain: pk.Chain) -> tuple[str, list[str]] | None:
    stack = [chain._root]
    while stack:
        fr = stack.pop()
        if len(fr.children) > 1:
            return fr.name, [c.name for c in fr.children]
        stack.extend(fr.children)
    return None


def _leaves(chain: pk.Chain) -> list[str]:
    out, stack = [], [chain._root]
    while stack:
        fr = stack.pop()
        if not fr.children:
            out.append(fr.name)
        stack.extend(reversed(fr.children))
    return out


def _tool_matrix(tool: object) -> Tensor:
    if isinstance(tool, Transform3d):
        m = tool.get_matrix()
        if m.shape[0] != 1:
            raise ValueError(f"tool must be a single transform, got a batch of {m.shape[0]}")
        return m[0].to(torch.float64)
    t = torch.as_tensor(tool, dtype=torch.float64)
    if t.shape == (3,):
        m = torch.eye(4, dtype=torch.float64)
        m[:3, 3] = t
        return m
    if t.shape == (4, 4):
        return t
    raise ValueError(
        f"tool must be a Transform3d, a (4, 4) homogeneous matrix or a (3,) position, "
        f"got shape {tuple(t.shape)}"
    )


def screw_chain_from_pk(serial_chain: pk.Chain, tool: object = None) -> ScrewChain:
    """The spatial screws of a pk serial chain at its zero configuration, as a ScrewChain.

    For joint k (pk's joint order) with frame f, pk's pose is ``T_f(q) = A_f(q) J(axis_k, q_k)``
    with ``A_f`` the parent's pose times the frame's fixed offset; at q = 0 the joint's world
    axis is ``R_f(0) axis_k`` through the point ``p_f(0)`` (revolute) or that direction
    (prismatic). The home pose is the end frame's zero-configuration pose, times ``tool``.

    Args:
        serial_chain: a ``pytorch_kinematics.SerialChain`` (or a ``Chain`` without branches)
            with at least one moving joint. Lengths come out in the chain's units (metres for
            URDF).
        tool: optional fixed offset from the end frame: ``Transform3d``, (4, 4) matrix, or (3,)
            position in end-frame coordinates.

    Returns:
        :class:`torch_hyper.ScrewChain` whose joints are pk's joints in pk's order, so that
        ``screw_chain.hyper_state(q)`` is the hyper-state of the end frame (times tool) for the
        same q as ``serial_chain.forward_kinematics(q)``.

    Raises:
        TypeError: not a pk chain.
        ValueError: the chain branches (pick an end frame) or has no moving joint.
    """
    with suspend_lift():  # plain buffers and kernels, even under a caller's lift
        chain = _check_chain(serial_chain)
        branch = _branch_point(chain)
        if branch is not None:
            name, kids = branch
            raise ValueError(
                f"ScrewChain.from_pk needs a serial chain, but this chain branches at frame "
                f"{name!r} (children {kids}). Pick an end frame: "
                f"pytorch_kinematics.SerialChain(chain, end_frame_name, dtype=chain.dtype) or "
                f"torch_hyper.pk.build_serial_chain_from_urdf(data, end_link_name); "
                f"end frames of this tree: {_leaves(chain)}"
            )
        n = chain.n_joints
        if n == 0:
            raise ValueError("the chain has no moving joint; a ScrewChain needs at least one")
        zero = torch.zeros(1, n, dtype=chain.dtype, device=chain.device)
        t0 = chain.forward_kinematics_tensor(zero, analytical_grad=False)[:, 0]
        t0 = t0.detach().to(device="cpu", dtype=torch.float64)
        ji = chain.joint_indices.tolist()
        types = chain.joint_type_indices.tolist()
        axes = torch.zeros(n, 3, dtype=torch.float64)
        points = torch.zeros(n, 3, dtype=torch.float64)
        kinds = [""] * n
        eps = torch.finfo(chain.dtype).eps
        loose: list[tuple[str, float, float]] = []
        for f, j in enumerate(ji):
            if j < 0:
                continue
            local = chain.axes[j].detach().to(device="cpu", dtype=torch.float64)
            rot = t0[f, :3, :3]
            axes[j] = rot @ local
            points[j] = t0[f, :3, 3]
            kinds[j] = pk.frame.Joint.TYPES[types[f]]
            orth = float((rot.T @ rot - torch.eye(3, dtype=torch.float64)).abs().max())
            norm = float(torch.linalg.vector_norm(local))
            if orth > _ROT_ULPS * eps or abs(norm - 1.0) > 8.0 * eps:
                loose.append((chain.idx_to_frame[f], orth, norm - 1.0))
        if loose:
            # pk's float32 readers moved to float64: pk's FK multiplies matrices that are not
            # rotations (or axes not of unit length) to float64 rounding; screws cannot
            name, orth, dn = loose[0]
            warnings.warn(
                f"torch_hyper.pk: frame {name!r} of this chain is not rigid to {chain.dtype} "
                f"rounding (|R^T R - I| = {orth:.1e}, |axis| = 1{dn:+.1e}; pk's float32 readers "
                f"give that): the screw chain differs from pk's FK at that level; the loaders "
                f"torch_hyper.pk.build_chain_from_* are exact",
                stacklevel=2,
            )
        # The end frame of a serial chain is its deepest frame (the single leaf).
        end = _leaves(chain)[0]
        home = t0[chain.frame_to_idx[end]]
        if tool is not None:
            home = home @ _tool_matrix(tool)
        return ScrewChain(axes, points, kinds, home=home)
