"""Trajectories per second of ``torch-hyper profile`` on the iiwa 7, against nested jvp and FD.

Task: N joint trajectories of T samples (random sinusoids, dt = 10 ms) for the iiwa 7
(``torch_hyper.robots.iiwa7()``, float64, CPU); per trajectory the peak and RMS norm of the
flange's velocity, acceleration, jerk and snap.

Methods:

* ``profile``: :func:`torch_hyper.profile.profile` (what ``torch-hyper profile`` runs) on the
  joint derivative arrays q..qdddd, with 1 and 2 worker threads (``--threads``);
* ``profile-fit``: the same from the samples q and dt (quintic interpolating spline first);
* ``jvp``: four nested ``torch.func.jvp`` (:func:`torch_hyper.baselines.nested_jvp_derivatives`)
  through pytorch-kinematics' real FK (``forward_kinematics_tensor(analytical_grad=False)``) of
  the joint Taylor polynomial at every sample (exact; the same input as ``profile``);
* ``fd``: pk's FK of the samples, then central finite differences along time
  (:func:`torch_hyper.baselines.central_weights`: 3 points for velocity and acceleration, 5 for
  jerk and snap) of the positions (interior samples only; what cuRobo / PyRoki style code does).
  Its relative error in peak snap against ``profile`` is printed.

Each method runs in its own subprocess (``_common.run_isolated``), torch with 1 intra-op thread.
Memory: ``_common.PeakRSS`` around the first call (the method's temporaries and one-time lazy
initialisation, not the input arrays, created before). Time: ``_common.best_time`` (minimum of
the later calls). Results: ``benchmarks/results/profile.json`` (the README table).

Usage::

    python benchmarks/bench_profile.py                     # N = 2000, T = 200
    python benchmarks/bench_profile.py --n 200 --t 100     # quick
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import PeakRSS, best_time, describe, run_isolated, table, write_results  # noqa: E402

DT = 0.01


def _trajectories(n: int, t: int, seed: int = 0):
    import numpy as np

    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.2, 0.6, (n, 1, 7))
    om = rng.uniform(0.5, 3.0, (n, 1, 7))
    ph = rng.uniform(-math.pi, math.pi, (n, 1, 7))
    arg = om * (np.arange(t) * DT)[None, :, None] + ph
    return [amp * om**j * np.sin(arg + j * math.pi / 2) for j in range(5)]


def _worker(method: str, n: int, t: int, threads: int, repeat: int) -> dict:
    import numpy as np
    import torch

    from torch_hyper.baselines import central_weights, nested_jvp_derivatives
    from torch_hyper.profile import ProfileInput, end_link_derivatives, profile
    from torch_hyper.robots import iiwa7

    torch.set_num_threads(1)  # every method single-threaded inside; profile adds worker threads
    robot = iiwa7()
    d = _trajectories(n, t)
    chain = robot.chain
    ee = chain.frame_to_idx["iiwa_link_ee"]
    extra: dict = {}

    if method in ("profile", "profile-fit"):
        data = ProfileInput("bench", d[0], d[1:] if method == "profile" else None, DT)

        def run():
            return profile(robot.screw_chain, data, threads=threads).peak

    elif method == "jvp":
        qs = [torch.as_tensor(a.reshape(-1, 7)) for a in d]
        coef = [q / math.factorial(j) for j, q in enumerate(qs)]

        def position(s):
            # the joint Taylor polynomial at every sample, as a function of its time offset s
            s = s[:, None]
            q = coef[0] + s * (coef[1] + s * (coef[2] + s * (coef[3] + s * coef[4])))
            return chain.forward_kinematics_tensor(q, analytical_grad=False)[ee][:, :3, 3]

        def run():
            s = torch.zeros(qs[0].shape[0], dtype=torch.float64)
            derivs = nested_jvp_derivatives(position, s, 4)[1:]
            norms = [torch.linalg.vector_norm(g, dim=-1).reshape(n, t) for g in derivs]
            return torch.stack(norms, -1).amax(1).detach().numpy()

    elif method == "fd":
        q = torch.as_tensor(d[0].reshape(-1, 7))
        stencils = [(j, central_weights(j, 3 if j <= 2 else 5)) for j in range(1, 5)]

        def run():
            with torch.no_grad():
                p = chain.forward_kinematics_tensor(q, analytical_grad=False)[ee][:, :3, 3]
            p = p.reshape(n, t, 3)
            peaks = []
            for j, w in stencils:
                h = len(w) // 2
                acc = sum(wi * p[:, i : t - 2 * h + i] for i, wi in enumerate(w) if wi != 0.0)
                acc = acc / DT**j
                acc = acc[:, 2 - h : acc.shape[1] - (2 - h)]  # the same interior for all orders
                peaks.append(torch.linalg.vector_norm(acc, dim=-1).amax(1))
            return torch.stack(peaks, -1).numpy()

    else:
        raise ValueError(method)

    # memory from the first call (allocations are then fresh, not reused from a warm-up)
    with PeakRSS() as mem:
        c0 = time.process_time()
        out = run()
        first_cpu = time.process_time() - c0
    seconds = best_time(run, rounds=repeat, budget_s=30.0)
    if method == "fd":
        # exact snap on the same interior samples (t = 2 .. T-3)
        dr = end_link_derivatives(robot.screw_chain, torch.as_tensor(np.stack(d))[:, :, 2 : t - 2])
        exact = torch.linalg.vector_norm(dr[4], dim=-1).amax(1).numpy()
        extra["fd_peak_snap_rel_err_max"] = float(np.max(np.abs(out[:, 3] - exact) / exact))
    return {
        "method": method,
        "threads": threads,
        "n": n,
        "t": t,
        "seconds": seconds,
        "first_call_cpu_seconds": first_cpu,
        "traj_per_s": n / seconds,
        "samples_per_s": n * t / seconds,
        "rss_growth_mb": mem.growth_mb,
        **extra,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="trajectories")
    ap.add_argument("--t", type=int, default=200, help="samples per trajectory")
    ap.add_argument("--jvp-n", type=int, default=None, help="trajectories for jvp (default n/100)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(_worker(args.worker, args.n, args.t, args.threads, args.repeat)))
        return
    import numpy

    print(f"{describe()} | numpy {numpy.__version__}")
    print(f"task: N = {args.n} trajectories x T = {args.t} samples, iiwa 7, float64, CPU")
    jvp_n = args.jvp_n or max(1, args.n // 100)
    runs = [("profile", 1, args.n), ("profile", 2, args.n), ("profile-fit", 1, args.n)]
    runs += [("profile-fit", 2, args.n), ("jvp", 1, jvp_n), ("fd", 1, args.n)]
    os.environ["OMP_NUM_THREADS"] = "1"
    rows = []
    for method, threads, n in runs:
        wargs = ["--worker", method, "--threads", str(threads), "--n", str(n)]
        wargs += ["--t", str(args.t), "--repeat", str(args.repeat)]
        try:
            res = run_isolated(__file__, wargs)
        except RuntimeError as exc:
            print(f"{method:<12} failed: {str(exc).strip().splitlines()[-1]}")
            continue
        rows.append(res)
    base = {r["method"]: r["traj_per_s"] for r in rows if r["threads"] == 1}
    for r in rows:
        r["wall s"] = f"{r['seconds']:.3f}"
        r["traj/s"] = f"{r['traj_per_s']:.1f}"
        r["samples/s"] = f"{r['samples_per_s']:.0f}"
        r["peak RSS +MB"] = f"{r['rss_growth_mb']:.1f}"
        r["vs jvp"] = f"{r['traj_per_s'] / base['jvp']:.0f}x" if "jvp" in base else ""
    columns = [("method", "method"), ("threads", "threads"), ("N", "n"), ("wall s", "wall s")]
    columns += [("traj/s", "traj/s"), ("samples/s", "samples/s"), ("vs jvp", "vs jvp")]
    columns += [("peak RSS +MB", "peak RSS +MB")]
    markdown = table(rows, columns)
    print(markdown)
    fd = [r for r in rows if "fd_peak_snap_rel_err_max" in r]
    note = ""
    if fd:
        note = (
            f"fd: max relative error of peak snap vs exact (interior samples, dt = {DT}): "
            f"{fd[0]['fd_peak_snap_rel_err_max']:.2e}"
        )
        print(note)
    command = "python benchmarks/bench_profile.py" + (" " + " ".join(argv) if argv else "")
    if argv is None and len(sys.argv) > 1:
        command = "python benchmarks/bench_profile.py " + " ".join(sys.argv[1:])
    path = write_results(
        "profile",
        rows,
        markdown=markdown + ("\n\n" + note if note else ""),
        command=command,
        task=f"N = {args.n} x T = {args.t}, iiwa 7, float64, CPU",
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
