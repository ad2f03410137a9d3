"""The lift route (pk's own FK on HyperTensors) against the tree kernel: time per sample vs B.

For B time samples of a smooth joint trajectory (order 4, float64, CPU, 1 thread by default)
and two robots, the iiwa 7 (``torch_hyper.robots.iiwa7()``, 9 frames) and a branched URDF tree
(``torch_hyper.robots._generate.branched_tree_urdf(0)``, 29 frames), it times

  lift fwd: ``torch_hyper.pk.forward_kinematics(chain, q, method="lift")``, every frame;
  lift f+b: the same, forward plus backward of the sum of all coefficients of all frames;
  tree fwd / tree f+b: the same with the frame-tree kernel (the default method);

and prints each one's time per sample. The lift route is the reference and the fallback of
the tree kernel; its time per sample should not grow with B (it once did: its backward wrote
one gradient of pk's whole frame buffer per coefficient, per tree level and per frame, and a
large batch ran as one buffer too large for the caches).

Times are the minimum of interleaved repeats over ``--passes`` sweeps of every robot and size.
``--clock cpu`` (the default) measures this process's CPU time: on a shared machine a
single-threaded call's wall time includes what other processes take from it. To time another
copy of the package (a baseline), put it first on PYTHONPATH; the header names the one timed.

Usage: python benchmarks/bench_lift.py [--sizes 1 101 1000 3000] [--threads 1] [--passes 2]
       [--clock cpu|wall] [--name bench_lift]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import torch
from _common import describe, fmt_time, interleaved_min, set_threads, table, write_results

try:
    import torch_hyper
except ImportError:  # not installed: the checkout's package
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import torch_hyper

import torch_hyper.pk as thpk  # noqa: E402
from torch_hyper import HyperTensor  # noqa: E402
from torch_hyper.robots import iiwa7  # noqa: E402
from torch_hyper.robots._generate import branched_tree_urdf  # noqa: E402

ORDER = 4


def _coeffs(n: int, b: int) -> torch.Tensor:
    """(K+1, B, n) normalised Taylor coefficients of q(t) = amp sin(om t + 0.3) at B times."""
    t = torch.linspace(0.0, 2.0, b, dtype=torch.float64)
    amp = torch.linspace(0.4, 1.1, n, dtype=torch.float64)
    om = torch.linspace(0.7, 1.9, n, dtype=torch.float64)
    out = []
    for j in range(ORDER + 1):
        s = torch.sin(om * t.unsqueeze(-1) + 0.3 + j * math.pi / 2)
        out.append(amp * om**j * s / math.factorial(j))
    return torch.stack(out)


def robots() -> dict[str, object]:
    return {
        "iiwa7": iiwa7().chain,
        "branched tree": thpk.build_chain_from_urdf(branched_tree_urdf(0)),
    }


def candidates(chain: object, b: int) -> dict[str, Callable[[], object]]:
    qc = _coeffs(chain.n_joints, b)  # type: ignore[attr-defined]

    def fwd(method: str) -> Callable[[], object]:
        return lambda: thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qc), method=method)

    def fb(method: str) -> Callable[[], object]:
        def run() -> None:
            q = HyperTensor.from_coeffs(qc.clone().requires_grad_(True))
            out = thpk.forward_kinematics(chain, q, method=method)
            sum(v.coeffs.sum() for v in out.values()).backward()  # type: ignore[union-attr]

        return run

    return {
        "lift_fwd": fwd("lift"),
        "lift_fb": fb("lift"),
        "tree_fwd": fwd("tree"),
        "tree_fb": fb("tree"),
    }


def measure(sizes: list[int], passes: int, clock: Callable[[], float]) -> list[dict]:
    chains = robots()
    cases = [(name, chain, b) for name, chain in chains.items() for b in sizes]
    fns = [candidates(chain, b) for _, chain, b in cases]
    best: list[dict[str, float]] = [{} for _ in cases]
    for p in range(passes):
        for (name, _, b), f, got in zip(cases, fns, best):
            rounds = max(2, -(-(20 if b <= 101 else 4) // passes))
            times = interleaved_min(f, rounds=rounds, budget_s=30.0 / passes, clock=clock)
            for k, v in times.items():
                got[k] = min(v, got.get(k, v))
            print(f"pass {p + 1}/{passes}: {name} B={b}", flush=True)
    rows = []
    for (name, chain, b), got in zip(cases, best):
        row: dict = {"robot": name, "B": b, "frames": chain._num_frames}  # type: ignore[attr-defined]
        for k, v in got.items():
            row[k] = fmt_time(v)
            row[k + "_s"] = v
            row[k + "_per_sample"] = fmt_time(v / b)
        row["lift/tree fwd"] = f"{got['lift_fwd'] / got['tree_fwd']:.1f}"
        row["lift/tree f+b"] = f"{got['lift_fb'] / got['tree_fb']:.1f}"
        rows.append(row)
    return rows


COLUMNS = [
    ("robot", "robot"),
    ("B", "B"),
    ("lift fwd", "lift_fwd"),
    ("lift f+b", "lift_fb"),
    ("tree fwd", "tree_fwd"),
    ("tree f+b", "tree_fb"),
    ("lift fwd /sample", "lift_fwd_per_sample"),
    ("lift f+b /sample", "lift_fb_per_sample"),
    ("tree fwd /sample", "tree_fwd_per_sample"),
    ("tree f+b /sample", "tree_fb_per_sample"),
    ("lift/tree fwd", "lift/tree fwd"),
    ("lift/tree f+b", "lift/tree f+b"),
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 101, 1000, 3000])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--passes", type=int, default=2, help="sweeps of all cases; each time is their minimum"
    )
    ap.add_argument(
        "--clock", choices=["cpu", "wall"], default="cpu", help="process CPU time or wall time"
    )
    ap.add_argument("--name", default="bench_lift", help="results file benchmarks/results/NAME")
    args = ap.parse_args()
    set_threads(args.threads)
    warnings.simplefilter("ignore")  # URDF reader notices
    print("bench_lift: every frame at order 4, float64, CPU; lift route vs tree kernel")
    print(describe())
    print(f"torch_hyper: {torch_hyper.__file__}; clock: {args.clock}")
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    rows = measure(args.sizes, args.passes, clock)
    md = table(rows, COLUMNS)
    print()
    print(md)
    command = "python benchmarks/bench_lift.py " + " ".join(
        ["--sizes", *map(str, args.sizes), "--threads", str(args.threads)]
        + ["--passes", str(args.passes), "--clock", args.clock]
    )
    path = write_results(
        args.name, rows, markdown=md, command=command, package=torch_hyper.__file__
    )
    print(f"\nwritten {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
