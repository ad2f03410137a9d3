"""Rigid-body models from URDF, and their inverse dynamics along hyper joint trajectories."""

from __future__ import annotations

import copy
import os
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from .. import _series as S
from .._constants import building_constants
from .._tensor import HyperTensor
from ._plain import PlainConsts, plain_constants, plain_rnea
from ._rnea import RneaConsts, derived_constants, mass_matrix_coeffs, rnea_coeffs
from ._urdf import BodyTree, add_rigid_inertia, inertia_defect, parse_urdf

__all__ = ["RigidBodyModel", "from_urdf"]


def _check_dtype(dtype: torch.dtype) -> None:
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise TypeError(f"dtype must be a floating-point torch.dtype, got {dtype!r}")


def _requires_grad(x: Any) -> bool:
    """Whether ``x`` is, or a (nested) list or tuple holds, a tensor that requires grad."""
    if isinstance(x, Tensor):
        return x.requires_grad
    return isinstance(x, (list, tuple)) and any(_requires_grad(v) for v in x)


def _numbers(x: Any, name: str, want: str) -> Tensor:
    """``x`` as a float64 tensor of its own (a constant of the model).

    Raises:
        ValueError: anything that is not numbers; a tensor that requires grad (the model's
            parameters are constants, cached per device: its gradient would silently be
            missing).
    """
    if _requires_grad(x):
        raise ValueError(
            f"{name} requires grad, but the model's {name} is a constant (no gradient would "
            f"reach it); pass {name}.detach()"
        )
    try:
        # a copy: an in-place edit of the caller's tensor must not change the model behind
        # the back of its cached constants
        return torch.as_tensor(x, dtype=torch.float64).detach().to("cpu", copy=True)
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"{name} must be {want}, got {x!r}") from None


def _damping(tree: BodyTree, damping: object) -> Tensor:
    """(n,) float64 viscous friction coefficients: the URDF's if ``damping`` is True."""
    if not isinstance(damping, (bool, np.bool_)):
        # a number or per-joint values would otherwise read as a flag (True: the URDF's values)
        got = repr(damping) if isinstance(damping, (int, float)) else type(damping).__name__
        raise TypeError(
            f"damping is a flag (True: each joint's URDF <dynamics damping>), got {got}; "
            "for other coefficients d add d * qd to the torques of a model built without it"
        )
    if not bool(damping):
        return torch.zeros(len(tree.joint_names), dtype=torch.float64)
    neg = [f"{j!r} ({d})" for j, d in zip(tree.joint_names, tree.damping) if d < 0]
    if neg:
        raise ValueError(
            f"URDF <dynamics damping> must be >= 0 (a negative one feeds energy in), joints "
            f"{', '.join(neg)}"
        )
    return torch.tensor(tree.damping, dtype=torch.float64)


class RigidBodyModel:
    """A fixed-base rigid-body tree with inverse dynamics on plain and hyper joint values.

    Build one with :func:`from_urdf`. Units are SI: metres, kilograms, seconds; torques in N m
    for revolute joints and forces in N for prismatic ones.

    Attributes:
        joint_names: names of the movable joints, the order of the last axis of ``q`` (the
            order of pytorch-kinematics' ``get_joint_parameter_names()`` for the same URDF).
        link_names: the link each joint moves (its child link).
        parents: parent joint index of each joint (-1: attached to the fixed base).
        dof: number of movable joints n.
        dtype: dtype of the model; ``q`` must have it.
        gravity: (3,) gravity vector in the base frame [m/s^2].
        masses: (n,) mass of each moving body (fixed-jointed links merged) [kg].
        damping: (n,) viscous friction coefficients used (zeros unless ``damping=True``).
            Coulomb friction (``<dynamics friction>``) is not modelled.
        armature: (n,) rotor inertias added to the diagonal [kg m^2] (zeros unless given).
    """

    def __init__(
        self,
        tree: BodyTree,
        *,
        dtype: torch.dtype = torch.float64,
        gravity: Sequence[float] = (0.0, 0.0, -9.81),
        damping: bool = False,
        armature: Sequence[float] | Tensor | None = None,
    ) -> None:
        _check_dtype(dtype)
        n = len(tree.joint_names)
        g = _numbers(gravity, "gravity", "3 finite numbers").flatten()
        if g.shape != (3,) or not bool(torch.isfinite(g).all()):
            raise ValueError(f"gravity must be 3 finite numbers, got {gravity!r}")
        arm = torch.zeros(n, dtype=torch.float64)
        if armature is not None:
            arm = _numbers(armature, "armature", f"a number or {n} non-negative numbers")
            if arm.ndim == 0:
                arm = arm.expand(n).clone()
            if arm.shape != (n,) or not bool(torch.isfinite(arm).all()) or bool((arm < 0).any()):
                raise ValueError(f"armature must be a number or {n} non-negative numbers")
        damp = _damping(tree, damping)
        self._tree = tree
        self.joint_names: tuple[str, ...] = tuple(tree.joint_names)
        self.link_names: tuple[str, ...] = tuple(tree.link_names)
        self.parents: tuple[int, ...] = tuple(tree.parent)
        self.dof = n
        self.dtype = dtype
        self.gravity = g.to(dtype)
        self.masses = torch.tensor(tree.mass, dtype=dtype)
        self.damping = damp.to(dtype)
        self.armature = arm.to(dtype)
        self._g64 = g
        self._damp64 = damp.to(torch.float64)
        self._arm64 = arm
        self._cache: dict[torch.device, RneaConsts] = {}
        self._plain_cache: dict[torch.device, PlainConsts] = {}
        self._use_damping = bool((self._damp64 != 0).any())
        self._use_armature = bool((self._arm64 != 0).any())

    def __repr__(self) -> str:
        kinds = "".join("R" if r else "P" for r in self._tree.revolute)
        return (
            f"RigidBodyModel(dof={self.dof}, joints={kinds!r}, base={self._tree.base_link!r}, "
            f"dtype={self.dtype})"
        )

    def _consts(self, device: torch.device) -> RneaConsts:
        if device not in self._cache:
            with building_constants():  # plain whatever the mode of this call
                self._cache[device] = self._make_consts(device)
        return self._cache[device]

    def _make_consts(self, device: torch.device) -> RneaConsts:
        t = self._tree

        def ten(x: object) -> Tensor:
            return torch.tensor(x, dtype=torch.float64)

        base = {
            "rot_tree": ten(t.rot_tree),
            "pos_tree": ten(t.pos_tree),
            "axis": ten(t.axis),
            "mass": ten(t.mass),
            "first_moment": ten(t.first_moment),
            "inertia": ten(t.inertia),
        }
        c64 = {
            **base,
            **derived_constants(**base),
            "gravity": self._g64,
            "damping": self._damp64,
            "armature": self._arm64,
        }
        return RneaConsts(
            parent=tuple(t.parent),
            revolute=tuple(t.revolute),
            use_damping=bool((self._damp64 != 0).any()),
            use_armature=bool((self._arm64 != 0).any()),
            **{k: v.to(dtype=self.dtype, device=device) for k, v in c64.items()},
        )

    def _plain_consts(self, device: torch.device) -> PlainConsts:
        if device not in self._plain_cache:
            with building_constants():  # plain whatever the mode of this call
                self._plain_cache[device] = self._make_plain_consts(device)
        return self._plain_cache[device]

    def _make_plain_consts(self, device: torch.device) -> PlainConsts:
        t = self._tree

        def ten(x: object) -> Tensor:
            return torch.tensor(x, dtype=torch.float64)

        c64 = plain_constants(
            tuple(t.parent),
            tuple(t.revolute),
            rot_tree=ten(t.rot_tree),
            pos_tree=ten(t.pos_tree),
            axis=ten(t.axis),
            mass=ten(t.mass),
            first_moment=ten(t.first_moment),
            inertia=ten(t.inertia),
            gravity=self._g64,
        )
        return c64.to(self.dtype, device)

    def _plain_torques(self, q: Tensor, qd: Tensor, qdd: Tensor, gravity: bool = True) -> Tensor:
        """The plain kernel on broadcast (..., n) inputs, with damping and armature."""
        shape = q.shape
        n = self.dof
        tau = plain_rnea(
            q.reshape(-1, n),
            qd.reshape(-1, n),
            qdd.reshape(-1, n),
            self._plain_consts(q.device),
            gravity=gravity,
        ).reshape(shape)
        if self._use_damping:
            tau = tau + self.damping.to(q.device) * qd
        if self._use_armature:
            tau = tau + self.armature.to(q.device) * qdd
        return tau

    def _check(self, x: Tensor, name: str) -> None:
        if x.ndim < 1 or x.shape[-1] != self.dof:
            got = x.shape[-1] if x.ndim else "no"
            raise ValueError(
                f"{name} has {got} joint values in its last axis, but the model has {self.dof} "
                f"joints ({', '.join(self.joint_names)})"
            )
        if not x.dtype.is_floating_point:
            raise TypeError(
                f"{name} has dtype {x.dtype}; joint values must be floating-point tensors "
                f"of the model's dtype {self.dtype}"
            )
        if x.dtype != self.dtype:
            raise TypeError(
                f"{name} has dtype {x.dtype} but the model is {self.dtype}; build the model "
                f"with from_urdf(..., dtype={x.dtype})"
            )

    def with_payload(
        self,
        link: str,
        mass: float,
        com: Sequence[float] = (0.0, 0.0, 0.0),
        inertia: Sequence[Sequence[float]] | None = None,
    ) -> RigidBodyModel:
        """A copy of the model with a rigid payload fixed to ``link`` (a tool, a grasped part).

        Args:
            link: name of the link carrying the payload (e.g. the flange ``"iiwa_link_ee"``).
            mass: payload mass [kg] (>= 0).
            com: (3,) payload centre of mass in the link frame [m].
            inertia: (3, 3) payload inertia about its centre of mass, link-frame axes
                [kg m^2] (default zero: a point mass).

        Returns:
            A new :class:`RigidBodyModel` (this one is unchanged).

        Raises:
            ValueError: unknown link, a link fixed to the base, bad numbers, a tensor that
                requires grad (the payload is a constant: pass ``.detach()``).

        Warns:
            UserWarning: an inertia whose principal moments violate ``A + B >= C`` (no rigid
                body has it; see :func:`torch_hyper.dynamics._urdf.inertia_defect`).
        """
        place = self._tree.link_place
        if link not in place:
            raise ValueError(f"unknown link {link!r}; links: {', '.join(place)}")
        body, rot, pos = place[link]
        if body < 0:
            raise ValueError(f"link {link!r} is fixed to the base; a payload there moves nothing")
        m = _numbers(mass, "mass", "a number")
        m = m.reshape(()) if m.numel() == 1 else m
        c = _numbers(com, "com", "3 numbers").flatten()
        ic = (
            torch.zeros(3, 3, dtype=torch.float64)
            if inertia is None
            else _numbers(inertia, "inertia", "a (3, 3) matrix of numbers")
        )
        if m.ndim != 0 or c.shape != (3,) or ic.shape != (3, 3):
            raise ValueError("payload mass must be a number, com have 3 entries, inertia (3, 3)")
        if not (float(m) >= 0.0 and bool(torch.isfinite(c).all() & torch.isfinite(ic).all())):
            raise ValueError("payload mass must be >= 0 and com / inertia finite")
        if not torch.allclose(ic, ic.T, rtol=1e-12, atol=1e-15):
            # an inertia tensor is symmetric; the RNEA would use the matrix as given (its
            # torques match no rigid body), so refuse rather than guess which half is meant
            raise ValueError(f"payload inertia must be symmetric, got {ic.tolist()}")
        why = inertia_defect(ic.tolist())
        if why is not None:
            warnings.warn(
                f"payload inertia on link {link!r} is no rigid body's ({why}); its torques "
                "are computed as given",
                UserWarning,
                stacklevel=2,
            )
        tree = copy.deepcopy(self._tree)
        add_rigid_inertia(tree, body, float(m), rot, pos, c.tolist(), ic.tolist())
        return RigidBodyModel(
            tree,
            dtype=self.dtype,
            gravity=self._g64.tolist(),
            damping=bool((self._damp64 != 0).any()),
            armature=self._arm64,
        )

    # ------------------------------------------------------------------ inverse dynamics
    def inverse_dynamics_coeffs(self, qc: Tensor, *, gravity: bool = True) -> Tensor:
        """Torque series from a plain coefficient stack (the kernel behind the hyper API).

        Args:
            qc: (K+1, ..., n) normalised Taylor coefficients of the joint trajectory, K >= 2
                (slot j is ``q^(j)/j!``, paper eq. (32)).
            gravity: include gravity.

        Returns:
            (K-1, ..., n) normalised Taylor coefficients of the joint torques: slot j is
            ``tau^(j)/j!`` [N m/s^j]. For K = 2 (plain torques) the plain kernel computes it.
        """
        if isinstance(qc, HyperTensor):
            raise TypeError("inverse_dynamics_coeffs takes a plain stack; pass q.coeffs")
        qc = torch.as_tensor(qc)
        if qc.ndim < 2:
            raise ValueError(f"qc must have shape (K+1, ..., {self.dof}), got {tuple(qc.shape)}")
        self._check(qc, "q")
        order = qc.shape[0] - 1
        if order < 2:
            raise ValueError(
                f"q has order {order}; inverse dynamics needs order K >= 2 (positions, "
                "velocities and accelerations)"
            )
        batch = qc.shape[1:-1]
        if order == 2:
            # plain torques: the dedicated kernel (``_plain.py``), same algorithm without series
            q, qd, qdd = S.scale_to_derivatives(qc).unbind(0)
            return self._plain_torques(q, qd, qdd, gravity=gravity)[None]
        out = rnea_coeffs(
            qc.reshape(order + 1, -1, self.dof), self._consts(qc.device), gravity=gravity
        )
        return out.reshape((order - 1,) + batch + (self.dof,))

    def inverse_dynamics(
        self, q: Tensor, qd: Tensor | None = None, qdd: Tensor | None = None
    ) -> Tensor:
        """Joint torques (and their time derivatives) by the recursive Newton-Euler algorithm.

        Two forms:

        * ``inverse_dynamics(q)`` with ``q`` a HyperTensor (..., n) of order K >= 2 (joint
          trajectory coefficients, e.g. ``trajectory.sample(times, K)``): a HyperTensor
          (..., n) of order K - 2 whose ``derivative(j)`` is ``d^j tau / dt^j`` [N m/s^j]
          (``coeff(j)`` is that divided by j!). For K = 2 the series has order 0, which a
          HyperTensor cannot hold: the plain torques (..., n) are returned instead.
        * ``inverse_dynamics(q, qd, qdd)`` with plain (..., n) tensors (broadcast): the plain
          torques ``tau = M(q) qdd + C(q, qd) qd + g(q)`` (..., n) [N m], by a dedicated
          kernel without series (``_plain.py``; also used for an order-2 ``q``).

        Torques include viscous friction ``damping * qd`` and ``armature * qdd`` when the
        model was built with them. Vectorised over the batch; differentiable by autograd.

        Raises:
            ValueError: order K < 2, a last axis that is not n, mismatched plain shapes.
            TypeError: wrong dtype, mixing a HyperTensor with qd / qdd.
        """
        if isinstance(q, HyperTensor):
            if qd is not None or qdd is not None:
                raise TypeError(
                    "a HyperTensor q carries its own velocities and accelerations; "
                    "do not pass qd / qdd"
                )
            self._check(q, "q")
            out = self.inverse_dynamics_coeffs(q.coeffs)
            return out[0] if out.shape[0] == 1 else HyperTensor(out)
        if qd is None or qdd is None:
            raise TypeError(
                "plain joint values need inverse_dynamics(q, qd, qdd); for trajectories pass "
                "one HyperTensor q of order >= 2"
            )
        plain = []
        for name, x in (("q", q), ("qd", qd), ("qdd", qdd)):
            if isinstance(x, HyperTensor):
                raise TypeError(f"{name} is a HyperTensor; pass plain q, qd, qdd, or one hyper q")
            t = self._as_values(x)
            self._check(t, name)
            plain.append(t)
        try:
            q, qd, qdd = torch.broadcast_tensors(*plain)
        except RuntimeError:
            shapes = ", ".join(str(tuple(t.shape)) for t in plain)
            raise ValueError(f"q, qd, qdd have shapes {shapes} that do not broadcast") from None
        return self._plain_torques(q, qd, qdd)

    def _as_values(self, x: Any) -> Tensor:
        """A tensor as given; lists and numbers in the model's dtype (``torch.as_tensor`` would
        make them float32, which a float64 model then refuses)."""
        return x if isinstance(x, Tensor) else torch.as_tensor(x, dtype=self.dtype)

    def gravity_torques(self, q: Tensor) -> Tensor:
        """Torques holding the arm still at ``q``: ``g(q)`` (..., n) [N m].

        Args:
            q: (..., n) plain joint values (a list is read in the model's dtype).

        Raises:
            TypeError: a HyperTensor ``q`` (its velocities would be dropped: along a
                trajectory use ``inverse_dynamics(q)``), a wrong dtype.
            ValueError: a last axis that is not n.
        """
        if isinstance(q, HyperTensor):
            raise TypeError(
                "gravity_torques takes plain joint values q (..., n); for torques along a "
                "trajectory pass the HyperTensor to inverse_dynamics(q)"
            )
        q = self._as_values(q)
        z = torch.zeros_like(q)
        return self.inverse_dynamics(q, z, z)

    def mass_matrix(self, q: Tensor) -> Tensor:
        """Joint-space mass matrix ``M(q)`` [kg m^2], armature on the diagonal.

        Column j is the joint force for a unit acceleration of joint j at rest without gravity
        (the RNEA with zero velocities, all columns batched).

        Args:
            q: (..., n) plain joint values, or a HyperTensor (..., n) of order K (a joint
                trajectory): then ``M(q(t))`` as a HyperTensor (..., n, n) of order K whose
                ``derivative(j)`` is ``d^j M / dt^j``.

        Returns:
            (..., n, n) plain tensor, or HyperTensor for a hyper ``q``.

        Raises:
            ValueError: a last axis that is not n (a 0-d ``q`` included).
            TypeError: a dtype other than the model's.
        """
        hyper = isinstance(q, HyperTensor)
        if not hyper:
            q = self._as_values(q)  # lists in the model's dtype, as inverse_dynamics
        # the joint axis is checked on q itself: on the stack a 0-d q's coefficient axis
        # would pass for the joint axis
        self._check(q, "q")
        qc = q.coeffs if isinstance(q, HyperTensor) else q[None]
        order = qc.shape[0] - 1
        batch = qc.shape[1:-1]
        n = self.dof
        out = mass_matrix_coeffs(qc.reshape(order + 1, -1, n), self._consts(qc.device))
        out = out.reshape((order + 1,) + batch + (n, n))
        return HyperTensor(out) if hyper else out[0]


def from_urdf(
    data: str | bytes | os.PathLike[str],
    dtype: torch.dtype = torch.float64,
    gravity: Sequence[float] = (0.0, 0.0, -9.81),
    *,
    damping: bool = False,
    armature: Sequence[float] | Tensor | None = None,
) -> RigidBodyModel:
    """Rigid-body model of a URDF for :meth:`RigidBodyModel.inverse_dynamics`.

    Reads every link's ``<inertial>`` (mass, centre of mass ``<origin xyz rpy>``, the full
    inertia tensor about the centre of mass) and revolute, continuous, prismatic and fixed
    joints of any tree (fixed joints merged into the moving body above them). The root link
    is the fixed base. All geometry is computed in float64 and rounded once to ``dtype``.

    Args:
        data: URDF text (with or without an XML declaration), bytes, or a file path.
        dtype: floating dtype of the model (``q`` must match).
        gravity: (3,) gravity in the base frame [m/s^2].
        damping: add the viscous friction ``<dynamics damping>`` of each joint,
            ``damping * qd``, to the torques (default off: rigid-body torques, as Pinocchio's
            ``rnea``). A flag: other coefficients ``d`` are ``d * qd`` added to the torques.
            Coulomb friction ``<dynamics friction>`` is not modelled (as in Pinocchio's
            ``rnea``; MuJoCo's ``frictionloss`` is a constraint, not a torque term).
        armature: optional (n,) or scalar rotor inertias, ``armature * qdd`` added.

    ``gravity``, ``damping`` and ``armature`` are constants of the model: a tensor that requires
    grad is refused. To fit armature or damping, add ``a * qdd`` and ``d * qd`` to the torques
    of a model built without them.

    Returns:
        :class:`RigidBodyModel`.

    Raises:
        ValueError: bad XML, unsupported joints, a joint that moves no link with an
            ``<inertial>``, a negative mass (see :func:`torch_hyper.dynamics._urdf.parse_urdf`);
            a negative ``<dynamics damping>`` with ``damping=True``; a negative armature;
            ``gravity`` or ``armature`` that requires grad.
        TypeError: ``dtype`` is not a floating dtype, ``data`` of another type, ``damping``
            not a bool.

    Warns:
        UserWarning: once per model, naming the joints with a non-zero ``<dynamics friction>``
            (not modelled); once per model, naming the moving links whose ``<inertia>`` is no
            rigid body's (a negative principal moment or ``A + B < C`` beyond ``1e-9`` of the
            largest moment; their torques are computed as given, MuJoCo refuses such models).
    """
    _check_dtype(dtype)
    tree = parse_urdf(data)
    model = RigidBodyModel(tree, dtype=dtype, gravity=gravity, damping=damping, armature=armature)
    friction = [f"{j!r} ({f})" for j, f in zip(tree.joint_names, tree.friction) if f != 0]
    if friction:
        warnings.warn(
            f"URDF <dynamics friction> of joints {', '.join(friction)} is not modelled (Coulomb "
            "friction; the torques omit it, as Pinocchio's rnea)",
            UserWarning,
            stacklevel=2,
        )
    if tree.nonphysical:
        warnings.warn(
            f"URDF <inertia> of links {', '.join(tree.nonphysical)} is no rigid body's; their "
            "torques are computed as given (MuJoCo refuses such a model)",
            UserWarning,
            stacklevel=2,
        )
    return model
