"""Rigid-body models from URDF, and their inverse dynamics along hyper joint trajectories."""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

from .. import _series as S
from .._constants import building_constants
from .._tensor import HyperTensor
from ._plain import PlainConsts, plain_constants, plain_rnea
from ._rnea import RneaConsts, derived_constants, mass_matrix_coeffs, rnea_coeffs
from ._urdf import BodyTree, add_rigid_inertia, parse_urdf

__all__ = ["RigidBodyModel", "from_urdf"]


def _check_dtype(dtype: torch.dtype) -> None:
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise TypeError(f"dtype must be a floating-point torch.dtype, got {dtype!r}")


def _numbers(x: Any, name: str, want: str) -> Tensor:
    """``x`` as a detached float64 tensor; anything that is not numbers is a ValueError."""
    try:
        return torch.as_tensor(x, dtype=torch.float64).detach()
    except (TypeError, ValueError, RuntimeError):
        raise ValueError(f"{name} must be {want}, got {x!r}") from None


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
        damp = torch.tensor(tree.damping, dtype=torch.float64) if damping else torch.zeros(n)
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
            ValueError: unknown link, a link fixed to the base, bad numbers.
        """
        place = self._tree.link_place
        if link not in place:
            raise ValueError(f"unknown link {link!r}; links: {', '.join(place)}")
        body, rot, pos = place[link]
        if body < 0:
            raise ValueError(f"link {link!r} is fixed to the base; a payload there moves nothing")
        c = torch.as_tensor(com, dtype=torch.float64).flatten()
        ic = (
            torch.zeros(3, 3, dtype=torch.float64)
            if inertia is None
            else torch.as_tensor(inertia, dtype=torch.float64)
        )
        if c.shape != (3,) or ic.shape != (3, 3):
            raise ValueError("com must have 3 entries and inertia shape (3, 3)")
        if not (float(mass) >= 0.0 and bool(torch.isfinite(c).all() & torch.isfinite(ic).all())):
            raise ValueError("payload mass must be >= 0 and com / inertia finite")
        if not torch.allclose(ic, ic.T, rtol=1e-12, atol=1e-15):
            # an inertia tensor is symmetric; the RNEA would use the matrix as given (its
            # torques match no rigid body), so refuse rather than guess which half is meant
            raise ValueError(f"payload inertia must be symmetric, got {ic.tolist()}")
        tree = copy.deepcopy(self._tree)
        add_rigid_inertia(tree, body, float(mass), rot, pos, c.tolist(), ic.tolist())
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
            ``rnea``).
        armature: optional (n,) or scalar rotor inertias, ``armature * qdd`` added.

    Returns:
        :class:`RigidBodyModel`.

    Raises:
        ValueError: bad XML, unsupported joints, a joint that moves no link with an
            ``<inertial>`` (see :func:`torch_hyper.dynamics._urdf.parse_urdf`).
        TypeError: ``dtype`` is not a floating dtype, ``data`` of another type.
    """
    _check_dtype(dtype)
    return RigidBodyModel(
        parse_urdf(data), dtype=dtype, gravity=gravity, damping=damping, armature=armature
    )
