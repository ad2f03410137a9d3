"""Order-4 hyper-state of the 7-joint paper chain: torch_hyper vs nested jvp vs finite differences.

Task (issue 3): for B time samples t_b of the paper's trajectory q_k(t) = delta_k sin t cos t,
compute Phi_j(t_b) and a_j(t_b), j = 1..4, of the end effector of
``torch_hyper.robots.iiwa7_paper()`` in float64 on the CPU.

Methods (all start from the time samples and end with Phi_j (B, 3, 3), a_j (B, 3)):

* ``hyper``: ``chain.hyper_state(q)`` (Theorem 2, eq. (48)) on the hyper joint values.
* ``jvp``: four nested ``torch.func.jvp`` through a plain batched torch POE forward kinematics
  (Rodrigues factors, 4x4 matmuls), then Phi_j = g^(j)_R R^T, a_j = r^(j) - Phi_j r.
* ``fd``: 9-point central finite differences of the same plain FK (one batched call on 9B
  samples), step 0.02 s.

Times depend strongly on other load: on a shared 2-core machine run with ``--threads 1``
(torch's OpenMP threads degrade badly when the cores are oversubscribed) and read the CPU-time
column; the load average is printed.

Each (method, B) runs in its own subprocess so that peak memory can be read from
``resource.getrusage(RUSAGE_SELF).ru_maxrss``: reported is the growth of the peak RSS over the
RSS just before the first call (an upper bound of the method's extra memory). Times are the
best of several calls after one warm-up call (for calls over 5 s, the warm-up itself).
JAX is not used; its numbers are quoted from issue 3 as a reference only.

Usage::

    python benchmarks/bench_chain.py                 # B = 1, 1e2, 1e4, 1e5
    python benchmarks/bench_chain.py --sizes 1 100   # quick
    python benchmarks/bench_chain.py --threads 1
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time

SIZES = (1, 100, 10_000, 100_000)
METHODS = ("hyper", "jvp", "fd")
ORDER = 4
# measured earlier on this machine kind (issue 3); not run here
REFERENCE = {
    "jvp": {1: 0.30, 10_000: 0.89, 100_000: 6.4},
    "jax_jet": {10_000: 0.056, 100_000: 0.50},
}


def _setup(threads: int | None):
    import torch

    if threads:
        torch.set_num_threads(threads)
    torch.set_default_dtype(torch.float64)
    return torch


def _plain_fk_factory(torch):
    """Plain batched POE FK of the paper chain (independent of torch_hyper's kernels)."""
    from torch_hyper.robots._paper import _AXES, _POINTS_MM

    axes = torch.tensor(_AXES)
    points = torch.tensor(_POINTS_MM)
    s = torch.zeros(7, 4, 4)
    for k in range(7):
        u = axes[k]
        s[k, :3, :3] = torch.tensor([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
        s[k, :3, 3] = torch.linalg.cross(points[k], u, dim=0)
    s2 = s @ s
    eye = torch.eye(4)

    def fk(q):  # (B, 7) -> (B, 4, 4)
        g = None
        for k in range(7):
            sn = torch.sin(q[:, k])[:, None, None]
            omc = (1.0 - torch.cos(q[:, k]))[:, None, None]
            e = eye + sn * s[k] + omc * s2[k]
            g = e if g is None else g @ e
        return g

    return fk


def _trajectory(torch, t):
    from torch_hyper.robots._paper import PAPER_DELTA

    delta = torch.tensor(PAPER_DELTA)
    return (torch.sin(t) * torch.cos(t))[:, None] * delta


def _invariants_from_derivs(torch, derivs):
    rot, r = derivs[0][:, :3, :3], derivs[0][:, :3, 3]
    phis, avs = [], []
    for d in derivs[1:]:
        phi = d[:, :3, :3] @ rot.mT
        phis.append(phi)
        avs.append(d[:, :3, 3] - (phi @ r.unsqueeze(-1)).squeeze(-1))
    return torch.stack(phis), torch.stack(avs)


def make_method(name: str, torch):
    """Returns f(t) -> (Phi (4, B, 3, 3), a (4, B, 3))."""
    if name == "hyper":
        from torch_hyper.robots._paper import iiwa7_paper, paper_trajectory

        chain = iiwa7_paper()

        def hyper(t):
            return chain.hyper_state(paper_trajectory(t, ORDER)).invariants()

        return hyper
    fk = _plain_fk_factory(torch)

    def g(t):
        return fk(_trajectory(torch, t))

    if name == "jvp":

        def nested(f, t, order):
            if order == 0:
                return (f(t),)

            def inner(tt):
                return nested(f, tt, order - 1)

            primal, tangent = torch.func.jvp(inner, (t,), (torch.ones_like(t),))
            return tuple(primal) + (tangent[-1],)

        def jvp(t):
            return _invariants_from_derivs(torch, nested(g, t, ORDER))

        return jvp
    if name == "fd":
        import numpy as np

        h = 0.02
        offsets = np.arange(-4, 5)
        # weights w[d, m]: f^(d)(t) ~ sum_m w[d, m] f(t + m h) / h^d (exact for degree <= 8)
        vander = np.vander(offsets, increasing=True).T.astype(float)
        weights = []
        for d in range(ORDER + 1):
            rhs = np.zeros(len(offsets))
            rhs[d] = math.factorial(d)
            weights.append(np.linalg.solve(vander, rhs) / h**d)
        w = torch.tensor(np.array(weights))  # (5, 9)
        off = torch.tensor(offsets * h, dtype=torch.float64)

        def fd(t):
            ts = (t[None, :] + off[:, None]).reshape(-1)
            gs = g(ts).reshape(len(off), -1, 4, 4)
            derivs = torch.einsum("dm,mbij->dbij", w, gs)
            derivs = [gs[4]] + [derivs[d] for d in range(1, ORDER + 1)]
            return _invariants_from_derivs(torch, derivs)

        return fd
    raise ValueError(f"unknown method {name!r}")


def _times(torch, size: int):
    return torch.linspace(0.0, math.pi, size) if size > 1 else torch.tensor([0.7 * math.pi])


def _rss_kb() -> int:
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") // 1024


def worker(name: str, size: int, threads: int | None) -> dict:
    torch = _setup(threads)
    f = make_method(name, torch)
    t = _times(torch, size)
    before = _rss_kb()
    t0, c0 = time.perf_counter(), time.process_time()
    f(t)
    first, first_cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux
    runs, cpus = [], []
    if first < 5.0:
        budget = time.perf_counter() + max(1.0, 3 * first)
        while len(runs) < 7 and (len(runs) < 2 or time.perf_counter() < budget):
            t0, c0 = time.perf_counter(), time.process_time()
            f(t)
            runs.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
    return {
        "method": name,
        "B": size,
        "time_s": min(runs) if runs else first,
        "cpu_s": min(cpus) if cpus else first_cpu,
        "first_s": first,
        "runs": len(runs),
        "peak_mb": max(0, peak - before) / 1024.0,
        "threads": torch.get_num_threads(),
    }


def accuracy(threads: int | None, size: int = 1000) -> dict:
    """Max |X - X_jvp| / max |X_jvp| per order for Phi_j and a_j on `size` samples."""
    torch = _setup(threads)
    t = _times(torch, size)
    ref = make_method("jvp", torch)(t)
    out = {}
    for name in ("hyper", "fd"):
        val = make_method(name, torch)(t)
        errs = []
        for j in range(ORDER):
            e_phi = ((val[0][j] - ref[0][j]).abs().max() / ref[0][j].abs().max()).item()
            e_a = ((val[1][j] - ref[1][j]).abs().max() / ref[1][j].abs().max()).item()
            errs.append((e_phi, e_a))
        out[name] = errs
    return out


def _machine(threads: int | None) -> str:
    import torch

    if threads:
        torch.set_num_threads(threads)
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return (
        f"machine: {platform.platform()}, {platform.machine()}, "
        f"{platform.processor() or 'cpu'}, cpu_count={os.cpu_count()}\n"
        f"python {platform.python_version()}, torch {torch.__version__}, "
        f"torch threads={torch.get_num_threads()}, load average at start="
        f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    p.add_argument("--worker", nargs=2, metavar=("METHOD", "B"), help=argparse.SUPPRESS)
    p.add_argument("--accuracy-only", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker[0], int(args.worker[1]), args.threads)))
        return 0
    if args.accuracy_only:
        print(json.dumps(accuracy(args.threads)))
        return 0

    print("bench_chain: order-4 hyper-state of the 7-joint paper chain, float64, CPU")
    print(_machine(args.threads))
    print(
        "time = best wall-clock of repeated calls after a warm-up (warm-up alone if > 5 s); "
        "cpu time = best process CPU time of the same calls (less sensitive to other load); "
        "peak MB = growth of ru_maxrss over the RSS before the first call, one subprocess per "
        "row"
    )
    results: dict[tuple[str, int], dict] = {}
    extra = ["--threads", str(args.threads)] if args.threads else []
    for size in args.sizes:
        for name in args.methods:
            cmd = [sys.executable, __file__, "--worker", name, str(size), *extra]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                print(f"{name} B={size}: failed: {r.stderr.strip().splitlines()[-1:]}")
                continue
            results[(name, size)] = json.loads(r.stdout.strip().splitlines()[-1])

    print()
    head = (
        f"{'B':>7} {'method':<7} {'time':>10} {'cpu time':>10} {'samples/s':>11} "
        f"{'peak MB':>8}  ratios (of cpu times)"
    )
    print(head)
    print("-" * len(head) + "-" * 40)
    for size in args.sizes:
        hyper = results.get(("hyper", size))
        for name in args.methods:
            r = results.get((name, size))
            if r is None:
                continue
            tm, cpu = r["time_s"], r["cpu_s"]
            line = (
                f"{size:>7} {name:<7} {_fmt_time(tm):>10} {_fmt_time(cpu):>10} "
                f"{size / tm:>11.3g} {r['peak_mb']:>8.1f}  "
            )
            if name == "hyper":
                parts = []
                for other in ("jvp", "fd"):
                    o = results.get((other, size))
                    if o is not None:
                        parts.append(f"{o['cpu_s'] / cpu:.1f}x faster than {other}")
                ref = REFERENCE["jax_jet"].get(size)
                if ref is not None:
                    parts.append(f"{ref / cpu:.1f}x vs JAX jet reference ({_fmt_time(ref)})")
                line += ", ".join(parts)
            elif hyper is not None:
                line += f"{cpu / hyper['cpu_s']:.1f}x the hyper time"
            print(line)
    print()
    print("reference, measured earlier on this machine kind (issue 3), not run here:")
    print(
        "  nested jvp 0.30 s @ B=1, 0.89 s @ 1e4, 6.4 s and 3.4 GB @ 1e5; "
        "JAX jet (jit) 56 ms @ 1e4, 0.50 s @ 1e5"
    )

    cmd = [sys.executable, __file__, "--accuracy-only", *extra]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode == 0:
        acc = json.loads(r.stdout.strip().splitlines()[-1])
        print()
        print("accuracy on B=1000 samples, max|X - X_jvp| / max|X_jvp| per order (Phi_j, a_j):")
        for name, errs in acc.items():
            cells = "  ".join(f"j={j + 1}: {e[0]:.1e}, {e[1]:.1e}" for j, e in enumerate(errs))
            print(f"  {name:<6} {cells}")
    return 0


def _fmt_time(s: float) -> str:
    if s < 1e-3:
        return f"{s * 1e6:.0f} us"
    if s < 1.0:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


if __name__ == "__main__":
    sys.exit(main())
