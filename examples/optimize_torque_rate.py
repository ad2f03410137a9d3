"""A fast iiwa 7 move reshaped to respect a torque-rate limit, with exact torque rates.

The KUKA iiwa 7 (``torch_hyper.robots.iiwa7()``, inertias from the shipped URDF) moves from rest
to rest between two configurations in T = 1.2 s along a quintic clamped B-spline (the first and
last three control points pinned: zero velocity and acceleration at both ends). The straight
start (free control points on the line between the end configurations) demands torque rates
above the limit ``L = 1000 N m/s`` per joint: the torque-rate limit that the Franka Panda's
controller documents (KUKA publishes none for the iiwa; the Franka figure serves as the
datasheet-style limit here). The free control points are optimised (Adam, then L-BFGS) for

    loss = w_lim * sum_k relu(|tau_k'| / L - 1)^2      (torque-rate hinge, per sample)
         + w_rate * int |tau'|^2 dt / L^2               (torque-rate smoothness)
         + hinges on |tau| (datasheet torques) and joint speeds (datasheet)

where ``tau'`` is exact: ``model.inverse_dynamics(spline.sample(times, 3))`` runs the
recursive Newton-Euler algorithm in truncated Taylor arithmetic (order 3 in, order 1 out), and
``derivative(1)`` of its output is ``d tau / dt``. Nothing is finite-differenced.

Writes ``torque_rate.png`` (tau' per joint, before and after, the limit dashed; skipped with a
message if matplotlib is missing) and ``results.json`` to ``--out``; the last line printed is
``RESULT <json>``.

Usage::

    python examples/optimize_torque_rate.py --out out/          # a minute or so
    python examples/optimize_torque_rate.py --quick --out out/  # CI: a few seconds
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
from torch import Tensor

from torch_hyper import dynamics, losses
from torch_hyper.robots import iiwa7
from torch_hyper.trajectory import BSpline

DTYPE = torch.float64
DEGREE = 5
PINNED = 3  # equal first/last 3 control points: at rest (velocity, acceleration 0) at the ends
RATE_LIMIT = 1000.0  # N m/s per joint (Franka Panda's documented limit)
Q_START = [0.0, 0.6, 0.0, -1.3, 0.0, 0.9, 0.0]
Q_END = [1.3, -0.4, 0.3, -0.4, 0.4, -0.3, 0.6]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out_torque_rate"))
    ap.add_argument("--quick", action="store_true", help="small CI run")
    ap.add_argument("--duration", type=float, default=1.2, help="T [s]")
    ap.add_argument("--control-points", type=int, default=14)
    ap.add_argument("--samples", type=int, default=121, help="odd: Simpson's rule")
    ap.add_argument("--adam", type=int, default=150)
    ap.add_argument("--lbfgs", type=int, default=60)
    args = ap.parse_args(argv)
    if args.quick:
        args.control_points, args.samples, args.adam, args.lbfgs = 10, 31, 25, 10
    return args


class Problem:
    """The robot, its dynamics model, the spline parametrisation and the loss."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.robot = iiwa7(DTYPE)
        self.model = dynamics.from_urdf(self.robot.urdf_path, dtype=DTYPE)
        self.T = args.duration
        self.times = torch.linspace(0.0, self.T, args.samples, dtype=DTYPE)
        self.q0 = torch.tensor(Q_START, dtype=DTYPE)
        self.q1 = torch.tensor(Q_END, dtype=DTYPE)
        n_free = args.control_points - 2 * PINNED
        s = torch.linspace(0.0, 1.0, n_free + 2, dtype=DTYPE)[1:-1, None]
        self.free0 = self.q0 + s * (self.q1 - self.q0)  # the straight start

    def spline(self, free: Tensor) -> BSpline:
        cp = torch.cat([self.q0.expand(PINNED, 7), free, self.q1.expand(PINNED, 7)], 0)
        return BSpline(cp, DEGREE, self.T)

    def torques(self, free: Tensor, times: Tensor | None = None):
        """HyperTensor (N, 7) of order 1: tau [N m] and tau' [N m/s] at the samples."""
        t = self.times if times is None else times
        return self.model.inverse_dynamics(self.spline(free).sample(t, 3))

    def loss(self, free: Tensor) -> Tensor:
        tau = self.torques(free)
        lim = torch.full((7,), RATE_LIMIT, dtype=DTYPE)
        rate_hinge = dynamics.torque_rate_limit_penalty(tau, lim)
        smooth = dynamics.torque_rate_penalty(
            tau, weights=1.0 / RATE_LIMIT**2, reduction="simpson", times=self.times
        )
        torque_hinge = dynamics.torque_limit_penalty(tau, self.robot.torque_limit)
        speed = losses.velocity_limit_penalty(
            self.spline(free).sample(self.times, 1), self.robot.velocity_limit
        )
        return 100.0 * rate_hinge + smooth + 100.0 * torque_hinge + 1000.0 * speed


def summary(pb: Problem, free: Tensor) -> dict:
    """Peak |tau'| per joint and overall on a dense grid, and the speed/torque margins."""
    dense = torch.linspace(0.0, pb.T, 601, dtype=DTYPE)
    with torch.no_grad():
        prof = dynamics.torque_profile(pb.model, pb.spline(free).sample(dense, 3))
        qd = pb.spline(free).sample(dense, 1).derivative(1)
    return {
        "rate_peak_per_joint": [round(float(x), 1) for x in prof.rate_peak],
        "rate_peak": float(prof.rate_peak.max()),
        "rate_rms": float(prof.rate_rms.norm()),
        "torque_peak_over_limit": float((prof.tau_peak / pb.robot.torque_limit).max()),
        "speed_peak_over_limit": float((qd.abs().amax(0) / pb.robot.velocity_limit).max()),
    }


def optimise(pb: Problem, args: argparse.Namespace) -> tuple[Tensor, dict]:
    free = pb.free0.clone().requires_grad_(True)
    t0 = time.perf_counter()
    opt = torch.optim.Adam([free], lr=0.02)
    for _ in range(args.adam):
        opt.zero_grad()
        val = pb.loss(free)
        val.backward()
        opt.step()
    lb = torch.optim.LBFGS(
        [free], lr=1.0, max_iter=args.lbfgs, history_size=20, line_search_fn="strong_wolfe"
    )

    def closure() -> Tensor:
        lb.zero_grad()
        v = pb.loss(free)
        v.backward()
        return v

    if args.lbfgs:
        lb.step(closure)
    seconds = time.perf_counter() - t0
    return free.detach(), {"seconds": seconds, "final_loss": float(pb.loss(free.detach()))}


def plot(pb: Problem, before: Tensor, after: Tensor, path: Path) -> str | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: skipping the plot")
        return None
    dense = torch.linspace(0.0, pb.T, 601, dtype=DTYPE)
    with torch.no_grad():
        r0 = pb.torques(before, dense).derivative(1).numpy()
        r1 = pb.torques(after, dense).derivative(1).numpy()
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True, sharey=True)
    for ax, rates, title in ((axes[0], r0, "before"), (axes[1], r1, "after")):
        for k in range(7):
            ax.plot(dense.numpy(), rates[:, k], label=pb.model.joint_names[k])
        for sgn in (1, -1):
            ax.axhline(sgn * RATE_LIMIT, color="k", ls="--", lw=1)
        ax.set_title(f"torque rate, {title} optimisation (limit {RATE_LIMIT:.0f} N m/s dashed)")
        ax.set_ylabel("dtau/dt [N m/s]")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(ncol=4, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    pb = Problem(args)
    before = summary(pb, pb.free0)
    free, info = optimise(pb, args)
    after = summary(pb, free)
    plots = [p for p in [plot(pb, pb.free0, free, args.out / "torque_rate.png")] if p]
    print(f"iiwa 7, rest to rest in {pb.T} s, torque-rate limit {RATE_LIMIT:.0f} N m/s")
    print(f"{'':8} {'peak |tau_dot|':>15} {'per joint [N m/s]':>50}")
    for name, s in (("before", before), ("after", after)):
        print(f"{name:8} {s['rate_peak']:15.1f}   {s['rate_peak_per_joint']}")
    print(f"optimisation: {info['seconds']:.1f} s")
    doc = {
        "duration": pb.T,
        "rate_limit": RATE_LIMIT,
        "before": before,
        "after": after,
        "optimisation": info,
        "plots": plots,
        "quick": args.quick,
    }
    (args.out / "results.json").write_text(json.dumps(doc, indent=1) + "\n")
    print("RESULT " + json.dumps(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
