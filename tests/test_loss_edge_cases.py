"""Penalties, integrals and trajectories at their edges: differentiated times and durations,
several body points per sample, one-sided joint limits, times of a lower precision.

References: closed forms, central differences in float64, scipy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import trapezoid
from scipy.interpolate import BSpline as ScipyBSpline

import torch_hyper as th
from torch_hyper import HyperTensor, losses
from torch_hyper.trajectory import BSpline, Fourier, MinimumJerk, Polynomial

F64 = torch.float64


def test_simpson_on_differentiated_times_keeps_the_step_in_the_gradient() -> None:
    """int_0^T T dt = T^2 on the grid T s: d/dT = 2T (the step h = T/4 depends on T)."""
    s = torch.linspace(0.0, 1.0, 5, dtype=F64)

    def integral(big_t: torch.Tensor, rule: str) -> torch.Tensor:
        return losses.time_integral(big_t * torch.ones(5, dtype=F64), big_t * s, rule=rule)

    for rule in ("simpson", "trapezoid"):
        t = torch.tensor(2.0, dtype=F64, requires_grad=True)
        (g,) = torch.autograd.grad(integral(t, rule), t)
        assert float(g) == pytest.approx(4.0, rel=1e-12), rule
        h = 1e-6
        fd = (
            integral(torch.tensor(2.0 + h, dtype=F64), rule)
            - integral(torch.tensor(2.0 - h, dtype=F64), rule)
        ) / (2 * h)
        assert float(g) == pytest.approx(float(fd), rel=1e-8), rule


def test_a_penalty_on_differentiated_times_by_simpson_matches_central_differences() -> None:
    q0 = torch.tensor([0.3, -0.2], dtype=F64)

    def penalty(scale: torch.Tensor) -> torch.Tensor:
        times = scale * torch.linspace(0.0, 1.0, 9, dtype=F64)
        # q(t) = q0 t^3: q''' = 6 q0, constant; the integral is 36 |q0|^2 T
        q = th.variable(times, 3).unsqueeze(-1) ** 3 * q0
        return losses.derivative_penalty(q, 3, reduction="simpson", times=times)

    t = torch.tensor(1.5, dtype=F64, requires_grad=True)
    (g,) = torch.autograd.grad(penalty(t), t)
    assert float(g) == pytest.approx(36.0 * float((q0**2).sum()), rel=1e-10)


@pytest.mark.parametrize(
    "make",
    [
        lambda d: BSpline(torch.zeros(8, 2, dtype=F64), 3, d),
        lambda d: MinimumJerk(torch.zeros(2, dtype=F64), torch.ones(2, dtype=F64), d),
        lambda d: Fourier(
            torch.zeros(2, dtype=F64), torch.zeros(1, 2, dtype=F64), torch.zeros(1, 2, dtype=F64), d
        ),
        lambda d: Polynomial(torch.zeros(3, 2, dtype=F64), t_ref=d),
    ],
    ids=["bspline", "minimum-jerk", "fourier-period", "polynomial-t-ref"],
)
def test_a_duration_that_requires_grad_is_refused(make) -> None:  # noqa: ANN001
    """The families keep their times as numbers: a gradient through them would be silently
    missing (a MinimumJerk speed loss got -0.74 where d/dT is -1.44)."""
    with pytest.raises(TypeError, match="require grad") as info:
        make(torch.tensor(2.0, dtype=F64, requires_grad=True))
    assert "\n" not in str(info.value)
    make(torch.tensor(2.0, dtype=F64))  # a plain tensor is a number


def test_several_points_per_sample_integrate_along_the_states_time_axis() -> None:
    torch.manual_seed(0)
    chain = th.robots.iiwa7().screw_chain
    times = torch.linspace(0.0, 2.0, 9, dtype=F64)
    spline = BSpline(0.3 * torch.randn(10, 7, dtype=F64), 7, 2.0)
    state = chain.hyper_state(spline.sample(times, 4))
    r = state.translation[None] + 0.1 * torch.randn(5, 9, 3, dtype=F64)  # 5 points per sample
    snaps = [(state.point_derivative(r[p], 4) ** 2).sum(-1).numpy() for p in range(5)]
    want = float(np.mean([trapezoid(v, dx=0.25) for v in snaps]))
    got_dt = losses.snap_penalty(state, point=r, reduction="trapezoid", dt=0.25)
    got_times = losses.snap_penalty(state, point=r, reduction="trapezoid", times=times)
    assert float(got_dt) == pytest.approx(want, rel=1e-12)
    assert float(got_times) == pytest.approx(want, rel=1e-12)


def test_one_infinite_position_limit_is_refused_and_two_mean_no_limit() -> None:
    qc = torch.zeros(3, 4, 2, dtype=F64)
    qc[0, :, 0] = 1.5  # joint 0 above its upper limit 1
    qc[0, :, 1] = 0.5
    q = HyperTensor.from_coeffs(qc)
    hi = torch.tensor([1.0, 1.0], dtype=F64)
    one = torch.tensor([-math.inf, -1.0], dtype=F64)
    for fn in (
        lambda: losses.position_limit_penalty(q, one, hi),
        lambda: losses.joint_limit_penalty(q, position=(one, hi)),
    ):
        with pytest.raises(ValueError, match="joint 0 has one infinite position limit"):
            fn()
    # both infinite: no hinge on that joint; the other joint's hinge as with finite limits
    qc[0, :, 1] = 1.2
    q = HyperTensor.from_coeffs(qc.clone().requires_grad_(True))
    lo = torch.tensor([-math.inf, -1.0], dtype=F64)
    hi2 = torch.tensor([math.inf, 1.0], dtype=F64)
    for fn in (losses.position_limit_penalty, None):
        got = (
            fn(q, lo, hi2) if fn is not None else losses.joint_limit_penalty(q, position=(lo, hi2))
        )
        assert float(got.detach()) == pytest.approx((0.2 / 2.0) ** 2, rel=1e-12)
        (g,) = torch.autograd.grad(got, q.coeffs)
        assert torch.isfinite(g).all() and not g[0, :, 0].any()


def test_float32_times_on_float64_control_points_keep_float64_accuracy() -> None:
    torch.manual_seed(1)
    cp = torch.randn(10, 2, dtype=F64)
    spline = BSpline(cp, 5, 2.0)
    t32 = torch.linspace(0.0, 2.0, 13, dtype=torch.float32) * 0.999
    t_exact = t32.double()  # the float32 times, exactly, in float64
    knots = spline.knots.numpy()
    ref = ScipyBSpline(knots, cp.numpy(), 5)
    for t in (t32, th.variable(t32, 2)):
        got = spline(t)
        assert got.dtype == F64
        coeffs = got.coeffs if isinstance(got, HyperTensor) else got[None]
        for j in range(coeffs.shape[0]):
            want = (
                ref.derivative(j)(t_exact.numpy()) / math.factorial(j)
                if j
                else ref(t_exact.numpy())
            )
            np.testing.assert_allclose(coeffs[j].numpy(), want, rtol=1e-12, atol=1e-12)


def test_time_integral_names_a_dim_out_of_range() -> None:
    with pytest.raises(IndexError, match="dim 3 is out of range for values of 3 axes"):
        losses.time_integral(torch.ones(2, 3, 5, dtype=F64), dt=0.3, dim=3)
