"""Benchmark of single order-4 hyper ops against plain torch and nested ``torch.func.jvp``.

For each op (elementwise multiply of B numbers, matmul of B 4x4 matrices, sin of B numbers) and
B in 1, 1e3, 1e5 it times, in this process and on this machine:

* ``plain``: the real op on the primals (no derivatives at all: the floor),
* ``hyper``: the HyperTensor op giving value and derivatives 1..4,
* ``jvp``: the same four derivatives by four nested ``torch.func.jvp`` through the op applied
  to the polynomial curves whose Taylor coefficients are the hyper inputs (only the 4th-order
  nesting is timed; it computes the lower orders internally, so this favours jvp).

It checks that ``hyper`` and ``jvp`` agree (max relative error of the 4th derivative) and prints
a table of median times and ratios. Run: ``python benchmarks/bench_ops.py [--quick]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from _common import describe

import torch_hyper as th

K = 4


def timeit(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def curve(c: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    """x(t) = sum_j c_j t^j: the real curve whose Taylor coefficients at 0 are ``c``."""
    return lambda t: sum(c[j] * t**j for j in range(c.shape[0]))


def nested_jvp(f: Callable[[torch.Tensor], torch.Tensor], order: int):
    g = f
    for _ in range(order):
        g = (lambda h: lambda t: torch.func.jvp(h, (t,), (torch.ones_like(t),))[1])(g)
    return g


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="B up to 1e3 and fewer repeats")
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    dtype = torch.float64
    sizes = [1, 1000] if args.quick else [1, 1000, 100_000]
    print(f"machine: {describe()} | dtype=float64 | K={K}")
    ops: dict[str, tuple[Callable, Callable[[int], tuple[torch.Tensor, ...]]]] = {
        "mul": (
            torch.mul,
            lambda b: (
                (torch.randn(K + 1, b, dtype=dtype),) * 1 + (torch.randn(K + 1, b, dtype=dtype),)
            ),
        ),
        "matmul (B,4,4)": (
            torch.matmul,
            lambda b: (
                torch.randn(K + 1, b, 4, 4, dtype=dtype),
                torch.randn(K + 1, b, 4, 4, dtype=dtype),
            ),
        ),
        "sin": (torch.sin, lambda b: (torch.randn(K + 1, b, dtype=dtype),)),
    }
    header = (
        f"{'op':<16}{'B':>8}{'plain':>12}{'hyper':>12}{'jvp x4':>12}"
        f"{'hyper/plain':>13}{'jvp/hyper':>11}{'max rel err':>13}"
    )
    print(header)
    print("-" * len(header))
    for name, (op, make) in ops.items():
        for b in sizes:
            coeffs = make(b)
            hyp = [th.HyperTensor.from_coeffs(c) for c in coeffs]
            prim = [c[0] for c in coeffs]
            rep = 20 if b <= 1000 else 5
            if args.quick:
                rep = 3
            t_plain = timeit(lambda: op(*prim), rep)
            t_hyper = timeit(lambda: op(*hyp), rep)
            curves = [curve(c) for c in coeffs]
            f4 = nested_jvp(lambda t: op(*[x(t) for x in curves]), K)
            t0 = torch.zeros((), dtype=dtype)
            t_jvp = timeit(lambda: f4(t0), 1 if b > 1000 else rep)
            want = f4(t0)
            got = op(*hyp).derivative(K)
            err = ((got - want).abs().max() / want.abs().max().clamp_min(1e-300)).item()
            print(
                f"{name:<16}{b:>8}{t_plain * 1e3:>10.3f}ms{t_hyper * 1e3:>10.3f}ms"
                f"{t_jvp * 1e3:>10.2f}ms{t_hyper / t_plain:>12.1f}x{t_jvp / t_hyper:>10.1f}x"
                f"{err:>13.1e}"
            )
    print(
        "\nplain: real op only (no derivatives). hyper: value + 4 derivatives. jvp x4: 4 nested "
        "torch.func.jvp giving the 4th derivative. ratios > 1 mean the right-hand one is slower."
    )


if __name__ == "__main__":
    main()
