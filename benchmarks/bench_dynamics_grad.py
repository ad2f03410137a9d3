"""Forward vs forward+backward of a torque-rate loss (issue 11's fast-backward standard).

Loss: ``torque_rate_penalty`` of the iiwa 7's hyper torques along a degree-7 B-spline (12 control
points) sampled at B times, order 3; gradient w.r.t. the control points. Prints the minimum of
interleaved repeats (25 rounds by default: the ratio of two minima needs many samples on a
loaded machine), 1 thread, float64.

Usage::

    python benchmarks/bench_dynamics_grad.py [--sizes 101 10000]
"""

from __future__ import annotations

import argparse
import sys

import torch
from _common import describe, fmt_time, interleaved_min, set_threads, table, write_results

import torch_hyper as th


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[101, 10_000])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=25, help="interleaved rounds (minimum kept)")
    ap.add_argument("--budget", type=float, default=20.0, help="seconds per size")
    args = ap.parse_args(argv)
    set_threads(args.threads)
    print(describe())
    model = th.dynamics.from_urdf(th.robots.iiwa7().urdf_path)
    s = torch.linspace(0, 6, 12, dtype=torch.float64)[:, None]
    ctrl = (0.4 * torch.sin(s + torch.arange(7))).requires_grad_()
    spline = th.trajectory.BSpline(ctrl, degree=7, duration=4.0)
    rows = []
    for b in args.sizes:
        t = th.variable(torch.linspace(0.0, 4.0, b, dtype=torch.float64), order=3)

        def fwd() -> None:
            with torch.no_grad():
                th.losses.torque_rate_penalty(model.inverse_dynamics(spline(t)))

        def fwd_bwd() -> None:
            th.losses.torque_rate_penalty(model.inverse_dynamics(spline(t))).backward()

        r = interleaved_min({"fwd": fwd, "fwd+bwd": fwd_bwd}, args.rounds, args.budget)
        ratio = r["fwd+bwd"] / r["fwd"]
        print(
            f"B={b:>6}  fwd {fmt_time(r['fwd'])}  fwd+bwd {fmt_time(r['fwd+bwd'])}  "
            f"ratio {ratio:.2f}x"
        )
        rows.append(
            {
                "B": b,
                "fwd": fmt_time(r["fwd"]),
                "fwd+bwd": fmt_time(r["fwd+bwd"]),
                "ratio": f"{ratio:.2f}x",
                "fwd_s": r["fwd"],
                "fwd_bwd_s": r["fwd+bwd"],
            }
        )
    cols = [("B", "B"), ("forward (no grad)", "fwd"), ("forward+backward", "fwd+bwd")]
    markdown = table(rows, cols + [("ratio", "ratio")])
    print(markdown)
    command = ("python benchmarks/bench_dynamics_grad.py " + " ".join(argv or sys.argv[1:])).strip()
    print(f"wrote {write_results('bench_dynamics_grad', rows, markdown=markdown, command=command)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
