"""Where an iteration of ``examples/optimize_trajectory.py`` goes: exact snap against fd.

The example's loss (iiwa 7, septic B-spline of 16 control points, waypoint term, snap integral
by Simpson's rule, joint limit hinges) on its shared time grid of N samples (101 by default),
for the two Cartesian methods:

* ``exact``: spline at hyper time of order 4, the order-4 hyper-state by Theorem 2
  (``ScrewChain.hyper_state``), ``losses.snap_penalty``;
* ``fd``: spline at hyper time of order 1 (the velocities for the limits), plain FK of the
  primal (``ScrewChain.forward_kinematics``, the same kernel at order 0), the 5-point stencil.

Each stage is timed alone, forward + backward from a leaf that requires grad (so every time is
what autograd pays for that stage and nothing upstream), together with the whole loss of each
method: ``spline``, ``chain``, ``snap term`` (``losses.snap_penalty`` of the hyper-state
against the stencil and its square integral, from the positions), ``hinges``
(``losses.joint_limit_penalty`` on the method's own joint series) and ``loss`` (what one
iteration of the optimiser pays, without the optimiser's step). The last column is exact minus
fd: where the exact method's extra cost per iteration comes from. Times are minima of
interleaved calls (``_common.interleaved_min``, process CPU time with one thread).

Run: ``python benchmarks/bench_example_parts.py [--samples 101 401] [--threads 1]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

import optimize_trajectory as ot  # noqa: E402
import torch  # noqa: E402
from _common import describe, fmt_time, interleaved_min, set_threads, table  # noqa: E402

from torch_hyper import HyperSE3, HyperTensor, losses  # noqa: E402
from torch_hyper.trajectory import BSpline  # noqa: E402


def _grad(fn: Callable[[], torch.Tensor], leaf: torch.Tensor) -> Callable[[], object]:
    return lambda: torch.autograd.grad(fn(), leaf)


def stages(samples: int) -> dict[str, dict[str, Callable[[], object]]]:
    """method -> stage -> a forward + backward call of that stage alone."""
    args = ot.parse_args(["--samples", str(samples)])
    pb = ot.build_problem(args)
    grid = ot.grid_for(pb, args, "exact")
    chain, robot = pb["chain"], pb["robot"]
    limits = {
        "position": (robot.position_lower, robot.position_upper),
        "velocity": robot.velocity_limit,
    }
    free = pb["free0"].clone().requires_grad_(True)

    def spline(t: HyperTensor) -> HyperTensor:
        return BSpline(pb["full"](free), ot.DEGREE, pb["T"])(t)

    with torch.no_grad():
        q4 = spline(grid.t4).coeffs.clone().requires_grad_(True)
        q1 = spline(grid.t1).coeffs.clone().requires_grad_(True)
        s4 = chain.hyper_state_coeffs(q4)
        h4 = s4.coeffs.clone().requires_grad_(True)
        pose4 = s4.pose.clone().requires_grad_(True)
        p0 = chain.forward_kinematics(q1[0])[:, :3, 3].clone().requires_grad_(True)
    dt = grid.dt

    def exact_chain() -> torch.Tensor:
        s = chain.hyper_state_coeffs(q4)
        return s.coeffs.sum() + s.pose.sum()

    def exact_snap() -> torch.Tensor:
        state = HyperSE3(h4, pose4)
        return losses.snap_penalty(state, reduction="simpson", dt=dt)

    def fd_snap() -> torch.Tensor:
        d4 = (p0[4:] - 4 * p0[3:-1] + 6 * p0[2:-2] - 4 * p0[1:-3] + p0[:-4]) / dt**4
        return (d4**2).sum(-1).sum() * dt

    loss = {m: ot.make_loss(pb, args, m) for m in ("exact", "fd")}
    return {
        "exact": {
            "spline": _grad(lambda: spline(grid.t4).coeffs.sum(), free),
            "chain": _grad(exact_chain, q4),
            "snap term": _grad(exact_snap, h4),
            "hinges": _grad(
                lambda: losses.joint_limit_penalty(HyperTensor.from_coeffs(q4), **limits), q4
            ),
            "loss": _grad(lambda: loss["exact"](free), free),
        },
        "fd": {
            "spline": _grad(lambda: spline(grid.t1).coeffs.sum(), free),
            "chain": _grad(lambda: chain.forward_kinematics(q1[0]).sum(), q1),
            "snap term": _grad(fd_snap, p0),
            "hinges": _grad(
                lambda: losses.joint_limit_penalty(HyperTensor.from_coeffs(q1), **limits), q1
            ),
            "loss": _grad(lambda: loss["fd"](free), free),
        },
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[101])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--budget", type=float, default=20.0, help="seconds per grid")
    args = ap.parse_args()
    set_threads(args.threads)
    clock = time.process_time if torch.get_num_threads() == 1 else time.perf_counter
    rows = []
    for n in args.samples:
        calls = stages(n)
        fns = {f"{m}/{s}": fn for m, st in calls.items() for s, fn in st.items()}
        best = interleaved_min(fns, rounds=400, budget_s=args.budget, loop_s=0.01, clock=clock)
        for s in calls["exact"]:
            e, f = best[f"exact/{s}"], best[f"fd/{s}"]
            rows.append(
                {
                    "N": n,
                    "stage": s,
                    "exact": fmt_time(e),
                    "fd": fmt_time(f),
                    "exact - fd": f"{(e - f) * 1e6:+.0f} us",
                }
            )
    cols = [("N", "N"), ("stage (f+b)", "stage"), ("exact", "exact"), ("fd", "fd")]
    print(table(rows, cols + [("exact - fd", "exact - fd")]))
    print()
    print(f"`python benchmarks/bench_example_parts.py --threads {args.threads}` on {describe()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
