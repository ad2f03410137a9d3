"""Rigid-body hyper-states: the normalised hyper homogeneous matrix h (paper Section IV).

For a rigid-body motion ``g(t) = [R r; 0 1]`` (eq. (1)) and its hyper transform
``g~ = [R~ r~; 0 1]`` (eq. (38)), the normalised matrix

    h = g~ g^-1 = [Phi^  a^; 0 1]                                              eqs. (39)-(40)

carries the invariants of every order at once: ``Phi^ = R~ R^T = I + sum_j Phi_j e^j / j!`` and
``a^ = r~ - R~ R^T r = sum_j a_j e^j / j!`` (eqs. (41)-(44)), with ``Phi_j = R^(j) R^T`` and
``a_j = r^(j) - Phi_j r`` (eqs. (3)-(4)). :class:`HyperSE3` stores the top three rows of ``h`` as
a coefficient stack, plus the plain pose ``g``.
"""

from __future__ import annotations

import operator

import torch
from torch import Tensor

from . import _series as S
from ._normalise import normalise
from ._tensor import HyperTensor

__all__ = ["HyperSE3", "vect"]

#: elements of a coefficient stack from which :meth:`HyperSE3._coeff` unbinds it (order 4:
#: about 1,100 samples)
_UNBIND_MIN = 1 << 16


def vect(m: Tensor) -> Tensor:
    """Axial vector of the skew part of a 3x3 matrix: ``vect((w x)) = w``.

    Args:
        m: (..., 3, 3).

    Returns:
        (..., 3) ``0.5 * (m32 - m23, m13 - m31, m21 - m12)``.
    """
    return 0.5 * torch.stack(
        [
            m[..., 2, 1] - m[..., 1, 2],
            m[..., 0, 2] - m[..., 2, 0],
            m[..., 1, 0] - m[..., 0, 1],
        ],
        -1,
    )


def _check_rigid(c: Tensor) -> None:
    """Refuse a hyper pose stack (K+1, ..., 4, 4) that eq. (39)'s closed-form inverse would
    normalise wrongly: a primal rotation block that is not orthonormal, or bottom rows that are
    not ``0 0 0 1`` (coefficient 0) and zero (the others), to ``max(1e-5, sqrt(eps))`` (a
    float32-rounded rotation in a float64 stack, as pk's float32 reader leaves it, passes)."""
    if c[0].numel() == 0:
        return
    c = c.detach()  # values only: no graph, and no warning for a pose that requires grad
    tol = max(1e-5, torch.finfo(c.dtype).eps ** 0.5)
    rot = c[0, ..., :3, :3]
    gram = rot.transpose(-1, -2) @ rot
    gram.diagonal(0, -2, -1).sub_(1.0)
    err = float(gram.abs().amax())
    if err > tol:
        raise ValueError(
            "from_transform needs a rigid primal pose: its rotation block is not orthonormal "
            f"(max |R^T R - I| = {err:.1e} > {tol:.1e}); the closed-form inverse of eq. (39) "
            "would give a wrong h"
        )
    bottom = c[..., 3, :].clone()
    bottom[0, ..., 3] -= 1.0
    err = float(bottom.abs().amax())
    if err > tol:
        raise ValueError(
            "from_transform needs bottom rows 0 0 0 1 (coefficient 0) and 0 0 0 0 (the "
            f"others): they are off by {err:.1e}"
        )


class HyperSE3:
    """Hyper-state of a rigid body: ``h = g~ g^-1`` (eqs. (39)-(40)) and the plain pose ``g``.

    Usually obtained from :meth:`torch_hyper.ScrewChain.hyper_state` or
    :meth:`HyperSE3.from_transform`. All ``phi``/``a`` accessors return *derivatives*
    (``j!`` times the e^j coefficient), in the units of the pose per second^j when the
    expansion variable is time.

    Args:
        coeffs: (K+1, ..., 3, 4) normalised Taylor coefficients of the top three rows of ``h``;
            coefficient 0 must be ``[I | 0]`` (checked loosely: shape only, the value is the
            caller's contract, since rounding makes an exact check meaningless).
        pose: (..., 4, 4) the plain pose ``g``.

    Raises:
        ValueError: inconsistent shapes.
        TypeError: not real floating-point tensors of one dtype and device.
    """

    def __init__(self, coeffs: Tensor, pose: Tensor) -> None:
        if isinstance(coeffs, HyperTensor) or isinstance(pose, HyperTensor):
            raise TypeError("HyperSE3(coeffs, pose) takes plain tensors; see from_transform")
        if not isinstance(coeffs, Tensor) or not isinstance(pose, Tensor):
            raise TypeError(
                f"HyperSE3(coeffs, pose) takes tensors, got {type(coeffs).__name__} and "
                f"{type(pose).__name__}"
            )
        if not coeffs.dtype.is_floating_point:
            raise TypeError(f"coeffs must be a real floating-point tensor, got {coeffs.dtype}")
        if pose.dtype != coeffs.dtype or pose.device != coeffs.device:
            raise TypeError(
                f"pose ({pose.dtype}, {pose.device}) must have the dtype and device of coeffs "
                f"({coeffs.dtype}, {coeffs.device})"
            )
        if coeffs.ndim < 3 or coeffs.shape[0] < 1 or coeffs.shape[-2:] != (3, 4):
            raise ValueError(f"coeffs must have shape (K+1, ..., 3, 4), got {tuple(coeffs.shape)}")
        if pose.shape[-2:] != (4, 4) or pose.shape[:-2] != coeffs.shape[1:-2]:
            raise ValueError(
                f"pose must have shape {tuple(coeffs.shape[1:-2]) + (4, 4)}, "
                f"got {tuple(pose.shape)}"
            )
        self._c = coeffs
        self._pose = pose
        self._parts: tuple[Tensor, ...] | None = None
        #: the hyper transform stack (K+1, ..., 4, 4) this state was normalised from
        #: (:meth:`from_transform`), whose translation column is the origin's series, and its
        #: version then (edited in place since, it no longer describes this state)
        self._source: Tensor | None = None
        self._source_version = -1

    # -- construction ------------------------------------------------------------------------

    @classmethod
    def from_transform(cls, g: HyperTensor, *, check: bool = True) -> HyperSE3:
        """Normalise a hyper homogeneous transform: ``h = g~ g^-1`` (eq. (39)).

        Args:
            g: HyperTensor (..., 4, 4) hyper pose ``g~`` (eq. (38)); its primal must be a rigid
                transform (bottom row 0 0 0 1, an orthonormal rotation block: the closed-form
                inverse ``[R^T, -R^T r]`` is used) and its higher coefficients must have zero
                bottom rows. The higher coefficients are taken to be the series of a rigid
                motion, as every FK route gives them. In eager mode this is one autograd node
                (:mod:`torch_hyper._normalise`).
            check: verify the conditions on the primal and the bottom rows (a batched 3x3
                product, about 0.5 ms at 1e4 samples; NaN samples pass and propagate; skipped
                under ``torch.compile`` and ``torch.func`` transforms, which cannot read a
                value). Only for stacks known to be rigid, such as the library's own FK
                results, pass False.

        Returns:
            HyperSE3 with batch shape ``g.shape[:-2]``.

        Raises:
            ValueError: ``g`` is not (..., 4, 4), or (with ``check``) its primal is not rigid
                to ``max(1e-5, sqrt(eps))`` of its dtype or a bottom row is not ``0 0 0 1`` / zero.
        """
        if not isinstance(g, HyperTensor):
            raise TypeError("from_transform needs a HyperTensor (..., 4, 4)")
        if g.ndim < 2 or g.shape[-2:] != (4, 4):
            raise ValueError(f"g must have shape (..., 4, 4), got {tuple(g.shape)}")
        if check and not _traced(g.coeffs):
            _check_rigid(g.coeffs)
        h34, pose = normalise(g.coeffs)
        state = cls(h34, pose)
        state._set_source(g.coeffs)
        return state

    def _set_source(self, stack: Tensor) -> None:
        """Record the hyper transform stack this state is the normalisation of (not for an
        inference tensor, which keeps no version counter: an edit could not be seen)."""
        if not stack.is_inference():
            self._source, self._source_version = stack, stack._version

    def _origin_source(self) -> Tensor | None:
        """The source stack (:meth:`from_transform`) while it is as it was, else None."""
        src = self._source
        return src if src is not None and src._version == self._source_version else None

    # -- basic properties --------------------------------------------------------------------

    @property
    def order(self) -> int:
        """Truncation order K."""
        return self._c.shape[0] - 1

    @property
    def shape(self) -> torch.Size:
        """Batch shape."""
        return self._pose.shape[:-2]

    @property
    def dtype(self) -> torch.dtype:
        return self._c.dtype

    @property
    def device(self) -> torch.device:
        return self._c.device

    @property
    def coeffs(self) -> Tensor:
        """(K+1, ..., 3, 4) coefficients of the top three rows of ``h`` (normalised, eq. (32))."""
        return self._c

    @property
    def pose(self) -> Tensor:
        """(..., 4, 4) the plain pose ``g``."""
        return self._pose

    @property
    def rotation(self) -> Tensor:
        """(..., 3, 3) plain rotation ``R``."""
        return self._pose[..., :3, :3]

    @property
    def translation(self) -> Tensor:
        """(..., 3) plain position ``r_Q`` of the reference point."""
        return self._pose[..., :3, 3]

    @property
    def h(self) -> HyperTensor:
        """HyperTensor (..., 4, 4): ``h = [Phi^ a^; 0 1]`` (eq. (40))."""
        self._check_hyper("h")
        bottom = self._c.new_zeros(self._c.shape[:-2] + (1, 4))
        bottom[0, ..., 0, 3] = 1.0
        return HyperTensor.from_coeffs(torch.cat([self._c, bottom], -2))

    @property
    def phi_hat(self) -> HyperTensor:
        """HyperTensor (..., 3, 3): ``Phi^ = R~ R^T`` (eqs. (41), (43))."""
        self._check_hyper("phi_hat")
        return HyperTensor.from_coeffs(self._c[..., :3])

    @property
    def a_hat(self) -> HyperTensor:
        """HyperTensor (..., 3): ``a^ = r~ - R~ R^T r`` (eqs. (42), (44))."""
        self._check_hyper("a_hat")
        return HyperTensor.from_coeffs(self._c[..., 3])

    @property
    def transform(self) -> HyperTensor:
        """HyperTensor (..., 4, 4): the hyper pose ``g~ = h g``."""
        self._check_hyper("transform")
        top = self._c @ self._pose  # (K+1, ..., 3, 4): coefficient-wise, g is plain
        bottom = self._c.new_zeros(self._c.shape[:-2] + (1, 4))
        bottom[0] = self._pose[..., 3:, :]
        return HyperTensor.from_coeffs(torch.cat([top, bottom], -2))

    # -- invariants (derivatives, j! times coefficients) -------------------------------------

    def _coeff(self, j: int) -> Tensor:
        """(..., 3, 4) coefficient j of the stack, for the accessors of single orders.

        Where autograd records the stack, every coefficient is taken from one ``unbind``, kept
        with the state: the cotangents of all accessors of order j then meet on coefficient j
        alone, and the stack's cotangent is assembled once (one ``stack``) instead of once per
        accessor (a zero stack each, then their sum): at large batches that is most of the
        memory traffic outside the chain's own backward. Elsewhere (no grad, small stacks, whose
        five views cost more than the traffic saved, ``torch.func``, ``torch.compile``) a plain
        select. The same values either way.
        """
        c = self._c
        if not (torch.is_grad_enabled() and c.requires_grad) or c.numel() < _UNBIND_MIN:
            return c[j]
        if _traced(c):
            return c[j]
        parts = self._parts
        if parts is None:
            parts = self._parts = c.unbind(0)
        return parts[j]

    def _check_hyper(self, what: str) -> None:
        if self.order < 1:
            raise ValueError(
                f"HyperSE3.{what} returns a HyperTensor, which needs order K >= 1; this state has "
                "order 0 (use .pose, or .coeffs)"
            )

    def _check_j(self, j: int) -> int:
        """``j`` as an int in ``[1, K]`` (numpy integers too; bools and floats are refused)."""
        try:
            if isinstance(j, bool):
                raise TypeError
            j = operator.index(j)
        except TypeError:
            raise TypeError(f"order index j must be an int, got {type(j).__name__}") from None
        if not 1 <= j <= self.order:
            raise ValueError(f"j must satisfy 1 <= j <= K = {self.order}, got {j}")
        return j

    def phi(self, j: int) -> Tensor:
        """Invariant tensor ``Phi_j = R^(j) R^T`` (eqs. (3), (43)): a derivative, j! coeff j.

        Args:
            j: 1 <= j <= K.

        Returns:
            (..., 3, 3).
        """
        j = self._check_j(j)
        return self._coeff(j)[..., :3] * S.factorial(j)

    def a(self, j: int) -> Tensor:
        """Invariant vector ``a_j = r^(j) - Phi_j r`` (eqs. (4), (44)): a derivative.

        Args:
            j: 1 <= j <= K.

        Returns:
            (..., 3).
        """
        j = self._check_j(j)
        return self._coeff(j)[..., 3] * S.factorial(j)

    def invariants(self) -> tuple[Tensor, Tensor]:
        """All invariants at once (derivatives).

        Returns:
            ``(Phi, a)``: (K, ..., 3, 3) and (K, ..., 3), entry ``j-1`` is order ``j``.
        """
        d = S.scale_to_derivatives(self._c)[1:]
        return d[..., :3], d[..., 3]

    @property
    def omega(self) -> Tensor:
        """(..., 3) angular velocity ``w = vect(Phi_1)`` (eq. (6)), spatial frame."""
        return vect(self.phi(1))

    @property
    def angular_acceleration(self) -> Tensor:
        """(..., 3) angular acceleration ``dw/dt``, spatial frame. Needs K >= 2.

        By eq. (5), ``Phi_2 = dPhi_1/dt + Phi_1^2``; ``Phi_1^2`` is symmetric, so
        ``vect(Phi_2) = vect(dPhi_1/dt) = dw/dt``.
        """
        if self.order < 2:
            raise ValueError("angular_acceleration needs order K >= 2")
        return vect(self.phi(2))

    @property
    def velocity(self) -> Tensor:
        """(..., 3) ``a_1 = v``: velocity of the body point now at the origin (eq. (6))."""
        return self.a(1)

    def point(self, r: Tensor) -> HyperTensor:
        """Hyper position of a body point: ``[a^_r; 1] = h [r; 1]`` (eqs. (45)-(46)).

        Derivative j of the result is the j-th order motion field at the point,
        ``a_r^(j) = a_j + Phi_j r`` (eq. (2)): velocity, acceleration, jerk, snap, ...

        Args:
            r: (..., 3) current world position of the body point (plain), broadcastable against
                the batch shape.

        Returns:
            HyperTensor (..., 3), primal ``r``, in the promoted dtype of the state and ``r``
            (torch's rules: a float64 ``r`` on a float32 state computes in float64).
        """
        self._check_hyper("point(r)")
        c, r1 = self._aligned(r)
        return HyperTensor.from_coeffs((c * r1.unsqueeze(-2)).sum(-1))

    def point_derivative(self, r: Tensor, j: int) -> Tensor:
        """The j-th derivative of a body point's position alone: ``a_j + Phi_j r`` (eq. (2)).

        Equal to ``point(r).derivative(j)``, without the other orders.

        Args:
            r: (..., 3) current world position of the body point (plain), as in :meth:`point`.
            j: 1 <= j <= K.

        Returns:
            (..., 3) [units of the pose / s^j].
        """
        j = self._check_j(j)
        c, r1 = self._aligned(r)
        return (c[j] * r1.unsqueeze(-2)).sum(-1) * S.factorial(j)

    def _aligned(self, r: Tensor) -> tuple[Tensor, Tensor]:
        """``(coeffs, [r; 1])``, the batch axes of ``coeffs`` padded to broadcast with ``r``.

        ``h [r; 1]`` is then ``(coeffs * [r; 1][..., None, :]).sum(-1)``: an elementwise product
        and a sum, cheaper than batched 3x4 matrix-vector products, forward and backward.
        """
        if isinstance(r, HyperTensor):
            raise TypeError("point(r) takes the plain current position r of the body point")
        c = self._c
        if not isinstance(r, Tensor):
            r = torch.as_tensor(r, dtype=c.dtype, device=c.device)
        elif r.dtype != c.dtype or r.device != c.device:
            if r.is_complex():
                raise TypeError(f"r must be real, got {r.dtype}")
            # torch's promotion: a float64 r with a float32 state computes in float64
            dtype = torch.promote_types(c.dtype, r.dtype)
            r = r.to(dtype=dtype, device=c.device)
            c = c.to(dtype=dtype)
        if r.ndim < 1 or r.shape[-1] != 3:
            raise ValueError(f"r must have shape (..., 3), got {tuple(r.shape)}")
        r1 = torch.nn.functional.pad(r, (0, 1), value=1.0)
        shape = self.shape
        if r.shape[:-1] == shape:
            return c, r1
        try:
            batch = torch.broadcast_shapes(shape, r.shape[:-1])
        except RuntimeError:
            raise ValueError(
                f"r of shape {tuple(r.shape)} does not broadcast against the batch shape "
                f"{tuple(shape)}"
            ) from None
        # pad the batch axes of h so that extra leading axes of r never meet the coefficient axis
        pad = len(batch) - len(shape)
        return c.reshape(c.shape[:1] + (1,) * pad + c.shape[1:]), r1

    def __repr__(self) -> str:
        return f"HyperSE3(shape={tuple(self.shape)}, order={self.order}, dtype={self.dtype})"


def _traced(t: Tensor) -> bool:
    """Whether ``t`` is traced by ``torch.compile`` or wrapped by a ``torch.func`` transform
    (then nothing is kept on the state: a plain select per accessor)."""
    return torch.compiler.is_compiling() or torch._C._functorch.is_functorch_wrapped_tensor(t)
