"""Forward vs forward+backward of a torque-rate loss (issue 11's fast-backward standard).

Loss: ``torque_rate_penalty`` of the iiwa 7's hyper torques along a degree-7 B-spline (12 control
points) sampled at B times, order 3; gradient w.r.t. the control points. Three candidates,
interleaved in one process: the no-grad forward, forward+backward through the hand-written
chunk adjoint (``torch_hyper/dynamics/_adjoint.py``, the default) and, as the A/B baseline,
forward+backward with every op recorded by autograd (``_rnea.USE_ADJOINT = False``, the
previous implementation). Prints the minimum of interleaved repeats (25 rounds by default: the
ratio of two minima needs many samples on a loaded machine), 1 thread.

Usage::

    python benchmarks/bench_dynamics_grad.py [--sizes 101 10000] [--dtypes float64 float32]
        [--clock process]
"""

from __future__ import annotations

import argparse
import sys
import time

import torch
from _common import describe, fmt_time, interleaved_min, set_threads, table, write_results

import torch_hyper as th
from torch_hyper.dynamics import _rnea


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[101, 10_000])
    ap.add_argument("--dtypes", nargs="+", default=["float64", "float32"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=25, help="interleaved rounds (minimum kept)")
    ap.add_argument("--budget", type=float, default=20.0, help="seconds per size")
    ap.add_argument(
        "--clock",
        choices=["wall", "process"],
        default="wall",
        help="wall time, or this process's CPU time (a machine shared with other jobs)",
    )
    args = ap.parse_args(argv)
    set_threads(args.threads)
    clock = time.perf_counter if args.clock == "wall" else time.process_time
    print(describe())
    rows = []
    for name in args.dtypes:
        dtype = getattr(torch, name)
        model = th.dynamics.from_urdf(th.robots.iiwa7().urdf_path, dtype=dtype)
        s = torch.linspace(0, 6, 12, dtype=dtype)[:, None]
        ctrl = (0.4 * torch.sin(s + torch.arange(7))).requires_grad_()
        spline = th.trajectory.BSpline(ctrl, degree=7, duration=4.0)
        for b in args.sizes:
            t = th.variable(torch.linspace(0.0, 4.0, b, dtype=dtype), order=3)

            def fwd() -> None:
                with torch.no_grad():
                    th.losses.torque_rate_penalty(model.inverse_dynamics(spline(t)))

            def fwd_bwd(adjoint: bool) -> None:
                _rnea.USE_ADJOINT = adjoint
                try:
                    th.losses.torque_rate_penalty(model.inverse_dynamics(spline(t))).backward()
                finally:
                    _rnea.USE_ADJOINT = True

            r = interleaved_min(
                {
                    "fwd": fwd,
                    "fwd+bwd": lambda: fwd_bwd(True),
                    "recorded": lambda: fwd_bwd(False),
                },
                args.rounds,
                args.budget,
                clock=clock,
            )
            ratio = r["fwd+bwd"] / r["fwd"]
            old = r["recorded"] / r["fwd"]
            print(
                f"{name} B={b:>6}  fwd {fmt_time(r['fwd'])}  fwd+bwd {fmt_time(r['fwd+bwd'])} "
                f"({ratio:.2f}x)  recorded-ops fwd+bwd {fmt_time(r['recorded'])} ({old:.2f}x)"
            )
            rows.append(
                {
                    "dtype": name,
                    "B": b,
                    "fwd": fmt_time(r["fwd"]),
                    "fwd+bwd": fmt_time(r["fwd+bwd"]),
                    "ratio": f"{ratio:.2f}x",
                    "recorded": fmt_time(r["recorded"]),
                    "recorded_ratio": f"{old:.2f}x",
                    "fwd_s": r["fwd"],
                    "fwd_bwd_s": r["fwd+bwd"],
                    "recorded_s": r["recorded"],
                }
            )
    cols = [
        ("dtype", "dtype"),
        ("B", "B"),
        ("forward (no grad)", "fwd"),
        ("forward+backward", "fwd+bwd"),
        ("ratio", "ratio"),
        ("fwd+bwd, all ops recorded", "recorded"),
        ("its ratio", "recorded_ratio"),
    ]
    markdown = table(rows, cols)
    print(markdown)
    command = ("python benchmarks/bench_dynamics_grad.py " + " ".join(argv or sys.argv[1:])).strip()
    print(f"wrote {write_results('bench_dynamics_grad', rows, markdown=markdown, command=command)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
