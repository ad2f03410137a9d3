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

Each (method, B) runs in its own subprocess (``_common.run_isolated``) so that its peak memory
is its own (``_common.PeakRSS``: growth of the peak RSS over the RSS before the first call).
Times are the minimum of repeated calls after one warm-up call (``_common.best_time``; for calls
over the budget, the warm-up itself). JAX is not used; its numbers are quoted from issue 3 as a
reference only. Results go to ``benchmarks/results/bench_chain.json`` (``_common.write_results``).

Usage::

    python benchmarks/bench_chain.py                 # B = 1, 1e2, 1e4, 1e5
    python benchmarks/bench_chain.py --sizes 1 100   # quick
    python benchmarks/bench_chain.py --threads 1
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    PeakRSS,
    best_time,
    describe,
    fmt_time,
    run_isolated,
    set_threads,
    table,
    write_results,
)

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

    set_threads(threads)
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

    from torch_hyper.baselines import central_difference_derivatives, nested_jvp_derivatives

    if name == "jvp":

        def jvp(t):
            return _invariants_from_derivs(torch, nested_jvp_derivatives(g, t, ORDER))

        return jvp
    if name == "fd":
        # 9-point central stencils, step 0.02 s, one batched FK call on 9B samples
        def fd(t):
            derivs = central_difference_derivatives(g, t, ORDER, step=0.02, points=9)
            return _invariants_from_derivs(torch, derivs)

        return fd
    raise ValueError(f"unknown method {name!r}")


def _times(torch, size: int):
    return torch.linspace(0.0, math.pi, size) if size > 1 else torch.tensor([0.7 * math.pi])


def worker(name: str, size: int, threads: int | None) -> dict:
    torch = _setup(threads)
    f = make_method(name, torch)
    t = _times(torch, size)
    with PeakRSS() as rss:
        t0, c0 = time.perf_counter(), time.process_time()
        f(t)
        first, first_cpu = time.perf_counter() - t0, time.process_time() - c0
    budget = 5.0
    if first < budget:
        wall = best_time(lambda: f(t), rounds=7, budget_s=max(1.0, 3 * first))
        cpu = _best_cpu(lambda: f(t), rounds=3)
    else:
        wall, cpu = first, first_cpu
    return {
        "method": name,
        "B": size,
        "time_s": wall,
        "cpu_s": cpu,
        "first_s": first,
        "peak_mb": rss.growth_mb,
        "threads": torch.get_num_threads(),
    }


def _best_cpu(fn, rounds: int) -> float:
    best = math.inf
    for _ in range(rounds):
        c0 = time.process_time()
        fn()
        best = min(best, time.process_time() - c0)
    return best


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

    set_threads(args.threads)
    print("bench_chain: order-4 hyper-state of the 7-joint paper chain, float64, CPU")
    print(describe())
    print(
        "time = best wall-clock of repeated calls after a warm-up (warm-up alone if > 5 s); "
        "cpu time = best process CPU time of the same calls (less sensitive to other load); "
        "peak MB = growth of the peak RSS over the RSS before the first call, one subprocess "
        "per row"
    )
    results: dict[tuple[str, int], dict] = {}
    extra = ["--threads", str(args.threads)] if args.threads else []
    for size in args.sizes:
        for name in args.methods:
            try:
                args_w = ["--worker", name, str(size), *extra]
                results[(name, size)] = run_isolated(__file__, args_w)
            except RuntimeError as err:
                print(f"{name} B={size}: failed: {str(err).strip().splitlines()[-1:]}")

    print()
    head = (
        f"{'B':>7} {'method':<7} {'time':>10} {'cpu time':>10} {'samples/s':>11} "
        f"{'peak MB':>8}  ratios (of cpu times)"
    )
    print(head)
    print("-" * len(head) + "-" * 40)
    rows = []
    for size in args.sizes:
        hyper = results.get(("hyper", size))
        for name in args.methods:
            r = results.get((name, size))
            if r is None:
                continue
            tm, cpu = r["time_s"], r["cpu_s"]
            line = (
                f"{size:>7} {name:<7} {fmt_time(tm):>10} {fmt_time(cpu):>10} "
                f"{size / tm:>11.3g} {r['peak_mb']:>8.1f}  "
            )
            ratio = ""
            if name == "hyper":
                parts = []
                for other in ("jvp", "fd"):
                    o = results.get((other, size))
                    if o is not None:
                        parts.append(f"{o['cpu_s'] / cpu:.1f}x faster than {other}")
                ref = REFERENCE["jax_jet"].get(size)
                if ref is not None:
                    parts.append(f"{ref / cpu:.1f}x vs JAX jet reference ({fmt_time(ref)})")
                line += ", ".join(parts)
            elif hyper is not None:
                ratio = f"{cpu / hyper['cpu_s']:.1f}x"
                line += f"{ratio} the hyper time"
            print(line)
            rows.append(
                {
                    **r,
                    "time": fmt_time(tm),
                    "cpu": fmt_time(cpu),
                    "peak": f"{r['peak_mb']:.1f}",
                    "vs_hyper": ratio or "1.0x",
                }
            )
    print()
    print("reference, measured earlier on this machine kind (issue 3), not run here:")
    print(
        "  nested jvp 0.30 s @ B=1, 0.89 s @ 1e4, 6.4 s and 3.4 GB @ 1e5; "
        "JAX jet (jit) 56 ms @ 1e4, 0.50 s @ 1e5"
    )

    acc = run_isolated(__file__, ["--accuracy-only", *extra])
    print()
    print("accuracy on B=1000 samples, max|X - X_jvp| / max|X_jvp| per order (Phi_j, a_j):")
    for name, errs in acc.items():
        cells = "  ".join(f"j={j + 1}: {e[0]:.1e}, {e[1]:.1e}" for j, e in enumerate(errs))
        print(f"  {name:<6} {cells}")
    cols = [("B", "B"), ("method", "method"), ("time", "time"), ("CPU time", "cpu")]
    cols += [("peak MB", "peak"), ("CPU time / hyper", "vs_hyper")]
    markdown = table(rows, cols)
    command = "python benchmarks/bench_chain.py " + " ".join(argv or sys.argv[1:])
    path = write_results("bench_chain", rows, markdown=markdown, command=command.strip())
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
