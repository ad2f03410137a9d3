"""Model constants of the series RNEA (``_rnea.py``) and its hand-written adjoint (``_adjoint.py``).

Every constant is a plain tensor in the model's dtype and device, built once per device by the
model (``_model.py``) from the kinematic tree and the links' inertials; the matrices below
``fwd`` are products of those, so that the kernels apply each as one small-by-long GEMM.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["RneaConsts", "derived_constants", "skew"]


@dataclass(frozen=True)
class RneaConsts:
    """Model constants in one dtype / device (built by the model, see ``_model.py``).

    Attributes:
        parent: parent body of each body (-1: the fixed base), parents before children.
        revolute: joint type of each body's joint (False: prismatic).
        rot_tree: (n, 3, 3) rotation of each joint frame in its parent body frame.
        pos_tree: (n, 3) position of each joint frame in its parent body frame.
        axis: (n, 3) unit joint axes in the body (child) frame.
        rot_axis: (n, 3, 3) ``R_tree A`` with ``A = [axis]x`` (for plain-tensor baselines).
        rot_axis2: (n, 3, 3) ``R_tree A^2``.
        mass: (n,) body masses [kg].
        first_moment: (n, 3) ``m c`` [kg m] in the body frame.
        inertia: (n, 3, 3) rotational inertia about the body origin [kg m^2].
        gravity: (3,) gravity in the base frame [m/s^2].
        damping: (n,) viscous friction [N m s/rad or N s/m] (zeros if not used).
        armature: (n,) rotor inertia [kg m^2 or kg] (zeros if not used).
        use_damping: whether damping is non-zero anywhere.
        use_armature: whether armature is non-zero anywhere.
        fwd: (n, 9, 3) ``[R_tree^T; A R_tree^T; A^2 R_tree^T]``: ``R^T x = y - sin(q) u +
            (1 - cos q) u2`` with ``(y, u, u2) = fwd @ x`` (``A^T = -A`` for a unit axis).
        bwd_axis: (n, 6, 3) ``[A; A^2]``: ``R_J x = x + sin(q) A x + (1 - cos q) A^2 x``.
        bwd_tree: (n, 6, 3) ``[R_tree; [r]x R_tree]``: the parent's force and the moment of
            ``r x (R f)``.
        neg_skew_r: (n, 3, 3) ``-[r]x``: ``w x r = -[r]x w``.
        spatial: (n, 6, 6) spatial inertia ``[[I_o, [h]x], [-[h]x, m I]]`` acting on ``[w; v]``.
        gravity_wrench: (n, 6, 3) ``[[h]x; m I]``: the wrench of gravity is ``-gravity_wrench g``.
        adj_wrench: (n, 9, 12) ``[[spatial^T, 0], [0, -gravity_wrench^T]]``: the gradients
            ``[w; v; g]`` from those of the momentum and of its derivative.
        adj_fwd: (n, 9, 3) ``[R_tree; -R_tree A; R_tree A^2]``: the transposes of
            ``fwd``'s blocks (the images of a gradient in the adjoint of ``R^T x``,
            ``_adjoint.py``).
        adj_bwd: (n, 18, 6) ``[[E R_tree^T, E ([r]x R_tree)^T], [0, E R_tree^T]]`` with
            ``E = [I; A; A^2]``, rows ordered (image, f/n, component): the gradient images of
            the push ``(R f, R n + r x R f)``.
    """

    parent: tuple[int, ...]
    revolute: tuple[bool, ...]
    rot_tree: Tensor
    pos_tree: Tensor
    axis: Tensor
    rot_axis: Tensor
    rot_axis2: Tensor
    mass: Tensor
    first_moment: Tensor
    inertia: Tensor
    gravity: Tensor
    damping: Tensor
    armature: Tensor
    use_damping: bool
    use_armature: bool
    fwd: Tensor
    bwd_axis: Tensor
    bwd_tree: Tensor
    neg_skew_r: Tensor
    spatial: Tensor
    gravity_wrench: Tensor
    adj_wrench: Tensor
    adj_fwd: Tensor
    adj_bwd: Tensor


def skew(v: Tensor) -> Tensor:
    """(..., 3) vectors -> (..., 3, 3) cross-product matrices ``[v]x``."""
    z = torch.zeros_like(v[..., 0])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack(
        [torch.stack([z, -w, y], -1), torch.stack([w, z, -x], -1), torch.stack([-y, x, z], -1)],
        -2,
    )


def derived_constants(
    rot_tree: Tensor,
    pos_tree: Tensor,
    axis: Tensor,
    mass: Tensor,
    first_moment: Tensor,
    inertia: Tensor,
) -> dict[str, Tensor]:
    """The constant matrices of :class:`RneaConsts` (``fwd`` ... ``gravity_wrench``)."""
    a = skew(axis)
    a2 = a @ a
    rt = rot_tree.mT
    sr = skew(pos_tree)
    sh = skew(first_moment)
    eye = torch.eye(3, dtype=rot_tree.dtype).expand_as(a)
    m_eye = mass[:, None, None] * eye
    e_img = torch.stack([eye, a, a2], 1)  # (n, 3, 3, 3)
    spatial = torch.cat([torch.cat([inertia, sh], 2), torch.cat([-sh, m_eye], 2)], 1)
    gw = torch.cat([sh, m_eye], 1)
    return {
        "rot_axis": rot_tree @ a,
        "rot_axis2": rot_tree @ a2,
        "fwd": torch.cat([rt, a @ rt, a2 @ rt], 1),
        "bwd_axis": torch.cat([a, a2], 1),
        "bwd_tree": torch.cat([rot_tree, sr @ rot_tree], 1),
        "neg_skew_r": -sr,
        "spatial": spatial,
        "gravity_wrench": gw,
        "adj_wrench": torch.cat(
            [
                torch.cat([spatial.mT, torch.zeros_like(spatial)], 2),
                torch.cat([torch.zeros_like(gw.mT), -gw.mT], 2),
            ],
            1,
        ),
        "adj_fwd": torch.cat([rot_tree, -rot_tree @ a, rot_tree @ a2], 1),
        # rows ordered (image, f/n, component)
        "adj_bwd": torch.stack(
            [
                torch.cat([e_img @ rt[:, None], e_img @ (sr @ rot_tree).mT[:, None]], 3),
                torch.cat([torch.zeros_like(e_img), e_img @ rt[:, None]], 3),
            ],
            2,
        ).flatten(1, 3),
    }
