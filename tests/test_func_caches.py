"""Caches of constants filled inside a ``torch.func`` transform serve every later call.

Inside ``torch.func.grad`` / ``jacfwd`` / ``hessian`` even a factory's result is a wrapper of the
transform's level. A kernel that caches its constants (screw and tree kernels, their plans,
dynamics constants, quadrature weights, Cauchy index pairs, trajectory bases) on a first call
made inside a transform kept such wrappers, and every later transform stopped with functorch's
internal assert ``level <= current_level`` (``torch_hyper._constants``). Here each loss path
starts with fresh caches, makes its first call inside ``torch.func.hessian``, and then eager
autograd, ``torch.func.grad``, ``jacfwd`` and ``vmap(grad)`` must agree.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch
from torch import Tensor

import torch_hyper as th
import torch_hyper.pk as thpk
from torch_hyper import HyperTensor, _quadrature, _series, losses, variable
from torch_hyper.trajectory import BASIS_CACHE, BSpline

TIMES = torch.linspace(0.0, 2.0, 5, dtype=torch.float64)


def _paths() -> dict[str, Callable[[Tensor], Tensor]]:
    robot = th.robots.iiwa7()  # fresh chains and models: their caches are empty
    sc = robot.screw_chain
    chain = thpk.build_chain_from_urdf(robot.urdf_path)
    model = th.dynamics.from_urdf(robot.urdf_path)

    def q(x: Tensor) -> HyperTensor:
        return HyperTensor.from_coeffs(x.reshape(5, 2, 7))

    return {
        "screw": lambda x: losses.snap_penalty(sc.hyper_state(q(x)), reduction="trapezoid", dt=0.1),
        "pk": lambda x: losses.snap_penalty(thpk.forward_kinematics(chain, q(x))),
        "states": lambda x: losses.jerk_penalty(
            thpk.hyper_states(chain, q(x)), rotation_weight=0.3, reduction="trapezoid", dt=0.1
        ),
        "torques": lambda x: th.dynamics.torque_rate_penalty(model.inverse_dynamics(q(x))),
        "spline": lambda x: losses.snap_penalty(
            sc.hyper_state(BSpline(x.reshape(10, 7), 7, 2.0)(variable(TIMES, 4))),
            reduction="simpson",
            dt=0.5,
        ),
    }


@pytest.mark.parametrize("name", ["screw", "pk", "states", "torques", "spline"])
def test_a_first_call_inside_a_transform_leaves_no_wrapped_constants(name: str) -> None:
    for cache in (_quadrature._cached_sample_weights, _quadrature._cached_simpson_weights):
        cache.cache_clear()
    _series._pair_index.cache_clear()
    BASIS_CACHE.clear()
    f = _paths()[name]
    g = torch.Generator().manual_seed(31)
    x0 = 0.4 * torch.randn(70, generator=g, dtype=torch.float64)
    hess = torch.func.hessian(f)(x0)  # the first call of every cache
    x = x0.clone().requires_grad_(True)
    (ref,) = torch.autograd.grad(f(x), x)
    scale = float(ref.abs().max())
    for what, got in (
        ("grad", torch.func.grad(f)(x0)),
        ("jacfwd", torch.func.jacfwd(f)(x0)),
        ("vmap(grad)", torch.func.vmap(torch.func.grad(f))(torch.stack([x0, x0]))[1]),
    ):
        err = float((got - ref).abs().max())
        assert err <= 1e-12 * scale, f"{name} {what}: {err:.2e} of {scale:.2e}"
    # the Hessian against double reverse mode along one direction
    v = torch.randn(70, generator=g, dtype=torch.float64)
    x = x0.clone().requires_grad_(True)
    (g1,) = torch.autograd.grad(f(x), x, create_graph=True)
    (hv,) = torch.autograd.grad((g1 * v).sum(), x)
    torch.testing.assert_close(hess @ v, hv, rtol=1e-9, atol=1e-9 * float(hv.abs().max()))
