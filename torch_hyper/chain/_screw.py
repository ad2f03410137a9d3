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
  :func:`~torch_hyper.chain.theorem2_coeffs` on plain coefficient stacks, with a hand-derived
  fast backward for gradients w.r.t. the joint coefficients.
* ``method="poe"`` (reference): the ordinary product of exponentials evaluated with
  :class:`~torch_hyper.HyperTensor` arithmetic on ``q~`` (eq. (52)), then normalised by the plain
  inverse pose (eq. (39)).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from .._constants import building_constants
from .._se3 import HyperSE3
from .._tensor import HyperTensor
from ._backward import _functorch_or_dual, plain_poe, theorem2_state
from ._frame import frame_series, theorem2_frame
from ._plan import _ChainConsts
from ._reference import poe_transform

if TYPE_CHECKING:
    import pytorch_kinematics

__all__ = ["ScrewChain"]

_JOINT_TYPES = ("revolute", "prismatic")

#: largest ``|R^T R - I|`` accepted for the home pose's rotation (a float32 pk chain's rounding)
_HOME_TOL = 1e-5


def _geometry(name: str, value: object) -> Tensor:
    """A geometry argument as a float64 CPU tensor of its own (a constant of the chain).

    Raises:
        TypeError: complex values (casting would drop the imaginary part).
        ValueError: a tensor that requires grad (the geometry is a constant; its gradient
            would silently be missing).
    """
    t = torch.as_tensor(value)
    if t.is_complex():
        raise TypeError(f"{name} must be real, got {t.dtype}")
    if t.requires_grad:
        raise ValueError(
            f"{name} requires grad, but the chain geometry is a constant (no gradient would "
            f"reach it); pass {name}.detach()"
        )
    # a copy: an in-place edit of the caller's tensor must not change the chain behind the
    # back of its cached per-dtype constants
    return t.to(dtype=torch.float64, device="cpu", copy=True)


class ScrewChain:
    """Serial chain by product of exponentials of spatial screws (eq. (47)).

    Args:
        axes: (n, 3) screw directions at the zero configuration, in the base frame. Normalised
            to unit length; a zero (or non-finite) axis raises ``ValueError``.
        points: (n, 3) a point on each joint axis (units of length of your choice; all lengths
            and the ``a_j`` of the hyper-state come out in the same unit). For a prismatic
            joint the point is not used.
        joint_types: n strings ``"revolute"`` or ``"prismatic"``; default all revolute.
        home: optional (4, 4) rigid pose of the end body at ``q = 0`` (the ``M`` of
            ``g = prod exp(S_k q_k) M``). It changes ``pose`` but not ``h``, ``Phi_j``, ``a_j``.

    Raises:
        ValueError: wrong shapes, zero or non-finite axes, unknown joint type, a home pose that
            is not a rigid transform, geometry that requires grad (it is a constant: pass
            ``.detach()``).
        TypeError: ``joint_types`` given as a single string; complex geometry.
    """

    def __init__(
        self,
        axes: Tensor | Sequence[Sequence[float]],
        points: Tensor | Sequence[Sequence[float]],
        joint_types: Sequence[str] | None = None,
        *,
        home: Tensor | Sequence[Sequence[float]] | None = None,
    ) -> None:
        ax = _geometry("axes", axes)
        pt = _geometry("points", points)
        if ax.ndim != 2 or ax.shape[1] != 3 or ax.shape[0] < 1:
            raise ValueError(f"axes must have shape (n, 3) with n >= 1, got {tuple(ax.shape)}")
        if pt.shape != ax.shape:
            raise ValueError(
                f"points must have the shape of axes {tuple(ax.shape)}, got {tuple(pt.shape)}"
            )
        if not bool(torch.isfinite(ax).all()) or not bool(torch.isfinite(pt).all()):
            raise ValueError("axes and points must be finite")
        # scaled by the largest component first: the norm of a huge axis (1e300) overflows to
        # inf, which would turn its direction into zeros
        scale = ax.abs().amax(dim=1, keepdim=True)
        unit = ax / torch.where(scale > 0, scale, 1.0)
        norms = torch.linalg.vector_norm(unit, dim=1, keepdim=True)
        bad = (scale * norms < 1e-12).nonzero()[:, 0].tolist()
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
            hm = _geometry("home", home)
            if hm.shape != (4, 4):
                raise ValueError(f"home must be a (4, 4) pose, got {tuple(hm.shape)}")
            bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64)
            if not torch.equal(hm[3], bottom) or not bool(torch.isfinite(hm).all()):
                raise ValueError("home must be a finite homogeneous transform, last row 0 0 0 1")
            # the hyper POE route (method="poe") normalises by the closed-form rigid inverse
            # [R^T, -R^T p] (eq. (39)): a home rotation that is not one gives a wrong h there
            rot = hm[:3, :3]
            err = float((rot.T @ rot - torch.eye(3, dtype=torch.float64)).abs().max())
            if err > _HOME_TOL or float(torch.linalg.det(rot)) <= 0.0:
                raise ValueError(
                    "home must be a rigid transform: its rotation block must be orthonormal "
                    f"with determinant +1 (|R^T R - I| = {err:.1e})"
                )
        self._axes = unit / norms
        self._points = pt
        self._types = tuple(types)
        self._revolute = tuple(jt == "revolute" for jt in types)
        self._home = hm
        self._cache: dict[tuple[torch.dtype, torch.device], tuple[object, ...]] = {}
        # (1, 1, 4) bottom row of the end pose, [0 0 0 1] (times the home pose), per dtype/device
        self._bottom: dict[tuple[torch.dtype, torch.device], Tensor] = {}

    @classmethod
    def from_pk(cls, serial_chain: pytorch_kinematics.Chain, tool: object = None) -> ScrewChain:
        """The ScrewChain of a serial pytorch-kinematics chain.

        A thin wrapper of :func:`torch_hyper.pk.screw_chain_from_pk`, imported when called: the
        chain layer sits below the pk bridge and does not import it (no import cycle).

        Args:
            serial_chain: a ``pytorch_kinematics`` serial chain.
            tool: optional tool frame, as in :func:`torch_hyper.pk.screw_chain_from_pk`.
        """
        from ..pk import screw_chain_from_pk

        return screw_chain_from_pk(serial_chain, tool)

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
            # cached for later calls: plain tensors whatever the mode of this one (never
            # inference tensors nor torch.func wrappers, see torch_hyper._constants)
            with building_constants():
                axes = self._axes.to(dtype=dtype, device=device)
                points = self._points.to(dtype=dtype, device=device)
                home = self.home.to(dtype=dtype, device=device)
                consts = _ChainConsts(axes, points, self._revolute)
            self._cache[key] = (axes, points, home, consts)
        return self._cache[key]

    def _check_q(self, shape: torch.Size, dtype: torch.dtype) -> None:
        if len(shape) < 1 or shape[-1] != self.dof:
            raise ValueError(f"q must have shape (..., {self.dof}), got {tuple(shape)}")
        if not dtype.is_floating_point:
            raise TypeError(f"q must be a floating-point tensor, got {dtype}")

    def _check_qc(self, qc: object, who: str) -> Tensor:
        """``qc`` as a (K+1, ..., n) floating coefficient stack, K >= 0, or a one-line error."""
        if isinstance(qc, HyperTensor):
            raise TypeError(
                f"{who} takes the plain coefficient stack (K+1, ..., {self.dof}), not a "
                "HyperTensor: pass q.coeffs (or call hyper_state(q))"
            )
        qc = torch.as_tensor(qc)
        if qc.ndim < 2 or qc.shape[0] < 1 or qc.shape[-1] != self.dof:
            raise ValueError(
                f"qc must have shape (K+1, ..., {self.dof}) with K >= 0, got {tuple(qc.shape)}"
            )
        if not qc.dtype.is_floating_point:
            raise TypeError(f"qc must be a floating-point tensor, got {qc.dtype}")
        return qc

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
        return poe_transform(q, axes, points, self._revolute, home)

    def hyper_state(self, q: HyperTensor, method: str = "theorem2") -> HyperSE3:
        """Hyper-state of the end body for hyper joint values.

        Gradients: reverse mode w.r.t. the joint coefficients (every order, including the
        plain values) runs the hand-derived adjoint of Theorem 2, chunked, so memory stays
        bounded at any batch size (:mod:`torch_hyper.chain._backward`); ``torch.func``
        transforms, forward-mode AD and double backward (``create_graph=True``) use the
        out-of-place autograd twin. The chain geometry is a constant.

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
        self._check_q(q.shape, q.dtype)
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
        qc = self._check_qc(qc, "hyper_state_coeffs")
        axes, points, home, consts = self._consts(qc.dtype, qc.device)
        batch_shape = qc.shape[1:-1]
        order = qc.shape[0] - 1
        # a reshape (one more autograd node) only where the batch is not already one axis
        needs_view = qc.shape[1:-1] != (qc.shape[1],)
        # [top; 0 0 0 1] @ home = [top @ home; [0 0 0 1] @ home]: the cached bottom row, a
        # product over the three top rows only, formed inside the fast backward's Function
        hc, pose = theorem2_state(
            qc.reshape(order + 1, -1, self.dof) if needs_view else qc,
            axes,  # type: ignore[arg-type]
            points,  # type: ignore[arg-type]
            self._revolute,
            home if self._home is not None else None,  # type: ignore[arg-type]
            self._bottom_row(qc.dtype, qc.device),
            consts=consts,  # type: ignore[arg-type]
        )
        if needs_view:
            hc = hc.reshape((order + 1,) + batch_shape + (3, 4))
            pose = pose.reshape(batch_shape + (4, 4))
        return HyperSE3(hc, pose)

    def hyper_transform_coeffs(self, qc: Tensor) -> Tensor:
        """Coefficients of the end body's hyper pose ``g~ = h g`` (eq. (39)) by Theorem 2.

        The series :meth:`transform` computes, by the fast route: coefficient j is the j-th
        normalised Taylor coefficient of the pose (home pose included). Plain reverse mode
        w.r.t. ``qc`` runs the hand-derived adjoint on the plan's batch-last buffers with no
        batch-order copies (:mod:`torch_hyper.chain._frame`); ``torch.func`` transforms,
        forward-mode AD and ``torch.compile`` form ``h g`` from :meth:`hyper_state_coeffs`
        instead. The chain geometry is a constant.

        Args:
            qc: (K+1, ..., n) normalised Taylor coefficients of the joint values.

        Returns:
            (K+1, ..., 4, 4) tensor (on the fast route a view of a block with the samples
            innermost).
        """
        qc = self._check_qc(qc, "hyper_transform_coeffs")
        axes, points, home, consts = self._consts(qc.dtype, qc.device)
        if torch.compiler.is_compiling() or _functorch_or_dual(qc):
            state = self.hyper_state_coeffs(qc)
            return frame_series(state.coeffs, state.pose)
        order = qc.shape[0] - 1
        flat = qc.reshape(order + 1, -1, self.dof)
        out = theorem2_frame(
            flat,
            consts,  # type: ignore[arg-type]
            home if self._home is not None else None,  # type: ignore[arg-type]
            self._bottom_row(qc.dtype, qc.device),
        )
        return out.reshape((order + 1,) + qc.shape[1:-1] + (4, 4))

    def _bottom_row(self, dtype: torch.dtype, device: torch.device) -> Tensor:
        """(1, 1, 4) ``[0 0 0 1]`` times the home pose (if any): the end pose's bottom row."""
        key = (dtype, device)
        row = self._bottom.get(key)
        if row is None:
            home = self._consts(dtype, device)[2]
            with building_constants(), torch.no_grad():
                row = torch.tensor([[[0.0, 0.0, 0.0, 1.0]]], dtype=dtype, device=device)
                if self._home is not None:
                    row = row @ home  # type: ignore[operator]
            self._bottom[key] = row
        return row
