"""Benchmark of single order-4 hyper ops against plain torch and nested ``torch.func.jvp``.

For each op (elementwise multiply of B numbers, matmul of B 4x4 matrices, sin of B numbers,
tanh of B numbers, indexing + reshape of B numbers) and B in 1, 1e3, 1e5 it times, in this
process and on this machine (minimum of interleaved repeats, ``_common.interleaved_min``; the
fast candidates are timed over 200 (B <= 1e3) or 5 back-to-back calls and divided):

* ``plain``: the real op on the primals (no derivatives at all: the floor),
* ``hyper``: the HyperTensor op giving value and derivatives 1..4,
* ``jvp``: the same four derivatives by four nested ``torch.func.jvp`` through the op applied
  to the polynomial curves whose Taylor coefficients are the hyper inputs
  (``torch_hyper.baselines.nested_jvp_derivatives``, which computes all orders).

It checks that ``hyper`` and ``jvp`` agree (max relative error of the 4th derivative), prints a
table and writes ``benchmarks/results/ops.json``.
Run: ``python benchmarks/bench_ops.py --threads 1 [--quick]``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

import torch
from _common import describe, fmt_time, interleaved_min, set_threads, table, write_results

import torch_hyper as th
from torch_hyper.baselines import nested_jvp_derivatives

K = 4


def curve(c: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    """x(t) = sum_j c_j t^j: the real curve whose Taylor coefficients at 0 are ``c``."""
    return lambda t: sum(c[j] * t**j for j in range(c.shape[0]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="B up to 1e3 and fewer repeats")
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    args = ap.parse_args()
    set_threads(args.threads)
    torch.manual_seed(0)
    dtype = torch.float64
    sizes = [1, 1000] if args.quick else [1, 1000, 100_000]
    print(f"machine: {describe()} | dtype=float64 | K={K}")

    def vec(b: int) -> tuple[torch.Tensor, ...]:
        return (torch.randn(K + 1, b, dtype=dtype),)

    ops: dict[str, tuple[Callable, Callable[[int], tuple[torch.Tensor, ...]]]] = {
        "mul": (torch.mul, lambda b: vec(b) + vec(b)),
        "matmul (B,4,4)": (
            torch.matmul,
            lambda b: (
                torch.randn(K + 1, b, 4, 4, dtype=dtype),
                torch.randn(K + 1, b, 4, 4, dtype=dtype),
            ),
        ),
        "sin": (torch.sin, vec),
        "tanh": (torch.tanh, vec),
        "index+reshape": (lambda x: x[..., ::2].reshape(-1, 1), vec),
    }
    rows = []
    for name, (op, make) in ops.items():
        for b in sizes:
            coeffs = make(b)
            hyp = [th.HyperTensor.from_coeffs(c) for c in coeffs]
            prim = [c[0] for c in coeffs]
            curves = [curve(c) for c in coeffs]
            t0 = torch.zeros((), dtype=dtype)

            def jvp4(curves=curves, op=op, t0=t0) -> list[torch.Tensor]:
                return nested_jvp_derivatives(lambda t: op(*[x(t) for x in curves]), t0, K)

            rounds = 3 if args.quick else 7
            # Fast candidates run `inner` times per timed call (a single ~10 us call right after
            # a 0.3 s jvp call is dominated by allocator/GC noise); times are per op call.
            inner = 200 if b <= 1000 else 5

            def repeat(f: Callable[[], object], n: int = inner) -> Callable[[], None]:
                return lambda: [f() for _ in range(n)] and None

            best = interleaved_min(
                {
                    "plain": repeat(lambda: op(*prim)),
                    "hyper": repeat(lambda: op(*hyp)),
                    "jvp": jvp4,
                },
                rounds=rounds,
                budget_s=5.0 if args.quick else 20.0,
            )
            best["plain"] /= inner
            best["hyper"] /= inner
            want = jvp4()[K]
            got = op(*hyp).derivative(K)
            err = ((got - want).abs().max() / want.abs().max().clamp_min(1e-300)).item()
            rows.append(
                {
                    "op": name,
                    "B": b,
                    "plain": fmt_time(best["plain"]),
                    "hyper": fmt_time(best["hyper"]),
                    "jvp x4": fmt_time(best["jvp"]),
                    "hyper/plain": f"{best['hyper'] / best['plain']:.1f}x",
                    "jvp/hyper": f"{best['jvp'] / best['hyper']:.1f}x",
                    "max rel err": f"{err:.1e}",
                    "plain_s": best["plain"],
                    "hyper_s": best["hyper"],
                    "jvp_s": best["jvp"],
                }
            )
            r = rows[-1]
            print(
                f"{name:<16}{b:>8}{r['plain']:>12}{r['hyper']:>12}{r['jvp x4']:>12}"
                f"{r['hyper/plain']:>12}{r['jvp/hyper']:>11}{r['max rel err']:>11}"
            )
    cols = [
        ("op", "op"),
        ("B", "B"),
        ("plain", "plain"),
        ("hyper", "hyper"),
        ("jvp x4", "jvp x4"),
        ("hyper/plain", "hyper/plain"),
        ("jvp/hyper", "jvp/hyper"),
        ("max rel err", "max rel err"),
    ]
    md = table(rows, cols)
    cmd = "python benchmarks/bench_ops.py " + " ".join(sys.argv[1:])
    path = write_results("ops", rows, markdown=md, command=cmd.strip(), order=K)
    print(
        "\nplain: real op only (no derivatives). hyper: value + 4 derivatives. jvp x4: 4 nested "
        "torch.func.jvp giving all 4 derivatives. ratios > 1 mean the right-hand one is slower."
        f"\nwrote {path}"
    )


if __name__ == "__main__":
    main()
