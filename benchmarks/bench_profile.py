"""Trajectories per second of ``torch-hyper profile`` on the iiwa 7, against nested jvp and FD.

Task: N joint trajectories of T samples (random sinusoids, dt = 10 ms) for the iiwa 7
(``torch_hyper.robots.iiwa7()``, float64, CPU); per trajectory the peak and RMS norm of the
flange's velocity, acceleration, jerk and snap.

Methods:

* ``profile``: :func:`torch_hyper._profile.profile` (what ``torch-hyper profile`` runs) on the
  joint derivative arrays q..qdddd, with 1 and 2 worker threads (``--threads``);
* ``profile-fit``: the same from the samples q and dt (quintic interpolating spline first);
* ``jvp``: four nested ``torch.func.jvp`` through pytorch-kinematics' real FK
  (``forward_kinematics_tensor(analytical_grad=False)``) of the joint Taylor polynomial at every
  sample (exact; the same input as ``profile``);
* ``fd``: pk's FK of the samples, then central finite differences along time (second-order
  stencils, 5 points for jerk and snap) of the positions (interior samples only; what cuRobo /
  PyRoki style code does). Its relative error in peak snap against ``profile`` is printed.

Each method runs in its own subprocess. Memory: the kernel's peak-RSS mark is reset just before
the first call (``/proc/self/clear_refs``, Linux; elsewhere ``ru_maxrss`` since start is used);
reported is the peak RSS during that call minus the RSS just before it: the method's
temporaries (for ``profile`` its chunk buffers and one-time lazy initialisation), not the input
arrays, created before. Time: best of ``--repeat`` later calls (the first is the warm-up); CPU
seconds beside wall seconds, since the machine may be shared (the load average is printed).

Usage::

    python benchmarks/bench_profile.py                     # N = 2000, T = 200
    python benchmarks/bench_profile.py --n 200 --t 100     # quick
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time

METHODS = ("profile", "profile-fit", "jvp", "fd")
DT = 0.01


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _reset_peak() -> bool:
    """Reset the kernel's peak-RSS mark (VmHWM) of this process; False if not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def _peak_mb(reset: bool) -> float:
    if reset:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux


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

    from torch_hyper._profile import ProfileInput, end_link_derivatives, profile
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
            # the joint Taylor polynomial at every sample, as a function of the time offset s
            q = coef[0] + s * (coef[1] + s * (coef[2] + s * (coef[3] + s * coef[4])))
            return chain.forward_kinematics_tensor(q, analytical_grad=False)[ee][:, :3, 3]

        def nested(f, k):
            if k == 0:
                return f
            inner = nested(f, k - 1)
            return lambda s: torch.func.jvp(inner, (s,), (torch.ones_like(s),))[1]

        derivs = [nested(position, k) for k in range(1, 5)]

        def run():
            s = torch.zeros(qs[0].shape[0], 1, dtype=torch.float64)
            norms = [torch.linalg.vector_norm(f(s), dim=-1).reshape(n, t) for f in derivs]
            return torch.stack(norms, -1).amax(1).numpy()

    elif method == "fd":
        q = torch.as_tensor(d[0].reshape(-1, 7))
        stencils = {
            1: ([-0.5, 0.0, 0.5], 1),
            2: ([1.0, -2.0, 1.0], 2),
            3: ([-0.5, 1.0, 0.0, -1.0, 0.5], 3),
            4: ([1.0, -4.0, 6.0, -4.0, 1.0], 4),
        }

        def run():
            with torch.no_grad():
                p = chain.forward_kinematics_tensor(q, analytical_grad=False)[ee][:, :3, 3]
            p = p.reshape(n, t, 3)
            peaks = []
            for _, (w, j) in stencils.items():
                h = len(w) // 2
                acc = sum(wi * p[:, i : t - 2 * h + i] for i, wi in enumerate(w) if wi != 0.0)
                acc = acc / DT**j
                acc = acc[:, 2 - h : acc.shape[1] - (2 - h)]  # the same interior for all orders
                peaks.append(torch.linalg.vector_norm(acc, dim=-1).amax(1))
            return torch.stack(peaks, -1).numpy()

    else:
        raise ValueError(method)

    # memory from the first call (allocations are then fresh, not reused from a warm-up; one-time
    # lazy initialisation, a few MB, is included), time from the best of the later calls
    reset = _reset_peak()
    base = _rss_mb()
    out = run()
    peak = _peak_mb(reset)
    best, cpu = float("inf"), float("inf")
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        out = run()
        w1, c1 = time.perf_counter() - w0, time.process_time() - c0
        best, cpu = min(best, w1), min(cpu, c1)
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
        "seconds": best,
        "cpu_seconds": cpu,
        "traj_per_s": n / best,
        "samples_per_s": n * t / best,
        "rss_growth_mb": max(0.0, peak - base),
        **extra,
    }


def _machine() -> str:
    import numpy
    from _common import describe

    return f"{describe()} | numpy {numpy.__version__}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000, help="trajectories")
    ap.add_argument("--t", type=int, default=200, help="samples per trajectory")
    ap.add_argument("--jvp-n", type=int, default=None, help="trajectories for jvp (default n/100)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--threads", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(_worker(args.worker, args.n, args.t, args.threads, args.repeat)))
        return
    print(_machine())
    print(f"task: N = {args.n} trajectories x T = {args.t} samples, iiwa 7, float64, CPU")
    jvp_n = args.jvp_n or max(1, args.n // 100)
    runs = [("profile", 1, args.n), ("profile", 2, args.n), ("profile-fit", 1, args.n)]
    runs += [("profile-fit", 2, args.n), ("jvp", 1, jvp_n), ("fd", 1, args.n)]
    print(
        f"{'method':<12} {'threads':>7} {'N':>6} {'wall s':>8} {'cpu s':>8} {'traj/s':>9} "
        f"{'samples/s':>10} {'peak RSS +MB':>12}"
    )
    for method, threads, n in runs:
        cmd = [sys.executable, __file__, "--worker", method, "--threads", str(threads)]
        cmd += ["--n", str(n), "--t", str(args.t), "--repeat", str(args.repeat)]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        r = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if r.returncode != 0:
            print(f"{method:<12} failed: {r.stderr.strip().splitlines()[-1]}")
            continue
        res = json.loads(r.stdout.strip().splitlines()[-1])
        print(
            f"{method:<12} {threads:>7} {n:>6} {res['seconds']:>8.3f} {res['cpu_seconds']:>8.3f} "
            f"{res['traj_per_s']:>9.1f} {res['samples_per_s']:>10.0f} "
            f"{res['rss_growth_mb']:>12.1f}"
        )
        if "fd_peak_snap_rel_err_max" in res:
            print(
                f"{'':<12} fd: max relative error of peak snap vs exact (interior samples, "
                f"dt = {DT}): {res['fd_peak_snap_rel_err_max']:.2e}"
            )


if __name__ == "__main__":
    main()
