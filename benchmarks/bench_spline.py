"""B-spline at a fixed time grid: the banded basis, the dense basis and hyper arithmetic.

``q = spl(variable(times, K))`` for a clamped B-spline with ``m`` control points of ``n`` joints,
three ways (all give the same values up to rounding):

* ``hyper``: ``spl(t, method="hyper")``, the family's formula in hyper arithmetic;
* ``dense``: the dense basis ``(K+1, T, m)`` contracted with the control points (one matrix
  product), the basis built beforehand (as cached; at large T it exceeds the cache bound and
  ``method="auto"`` used to take ``hyper`` there);
* ``banded``: the banded basis (``d+1`` weights per sample, :mod:`torch_hyper.trajectory._banded`)
  contracted with the control points, built beforehand (as cached);
* ``auto``: ``spl(t)``, what a user gets (the cache lookup included; warm after the first call
  where the basis fits the cache).

Timed: ``fwd`` (no grad) and ``f+b`` (forward and the gradient of ``sum(q.coeffs * w)`` w.r.t.
the control points), minimum over interleaved rounds (``_common.interleaved_min``, calls under
10 ms looped for 10 ms), 1 thread, float64 by default. Also printed: the one-off build time of
each basis per grid (what a first call or a new grid pays), their sizes, and with ``--rss``
(at the largest size) the peak-RSS growth of one ``f+b`` call per route in a fresh process
(after a warm-up call and ``malloc_trim``; the prebuilt bases are not counted).

Usage::

    python benchmarks/bench_spline.py                              # B = 101, 1e4, 1e5, d = 7, 3
    python benchmarks/bench_spline.py --sizes 101 10000 --degrees 7 --m 16 --rss
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import PeakRSS, describe, fmt_time, interleaved_min, run_isolated  # noqa: E402

import torch_hyper as th  # noqa: E402
from torch_hyper.trajectory import BSpline  # noqa: E402
from torch_hyper.trajectory._banded import build_banded, contract_banded  # noqa: E402

ROUTES = ("hyper", "dense", "banded", "auto")


def _setup(size: int, degree: int, m: int, n: int, order: int, dtype: torch.dtype):
    g = torch.Generator().manual_seed(0)
    cp = torch.randn(m, n, dtype=dtype, generator=g).requires_grad_(True)
    spl = BSpline(cp, degree, 2.0)
    t = th.variable(torch.linspace(0.0, 2.0, size, dtype=dtype), order)
    w = torch.randn(order + 1, size, n, dtype=dtype, generator=g)
    return cp, spl, t, w


def _routes(spl: BSpline, t: th.HyperTensor, dense: torch.Tensor, banded):
    cp = spl.control_points
    return {
        "hyper": lambda: spl(t, method="hyper").coeffs,
        "dense": lambda: torch.matmul(dense, cp),
        "banded": lambda: contract_banded(banded, cp, t.coeffs.shape),
        "auto": lambda: spl(t).coeffs,
    }


def _loss_grad(f, cp, w):
    def run():
        return torch.autograd.grad((f() * w).sum(), cp)

    return run


def _one_rss(args: argparse.Namespace) -> None:
    """Child process: peak-RSS growth of one f+b call of one route (after a warm-up)."""
    dtype = getattr(torch, args.dtype)
    cp, spl, t, w = _setup(args.sizes[0], args.degrees[0], args.m, args.n, args.order, dtype)
    with torch.no_grad():
        dense = spl._build_basis(t) if args.rss_route == "dense" else None
        banded = build_banded(spl, t) if args.rss_route == "banded" else None
    run = _loss_grad(_routes(spl, t, dense, banded)[args.rss_route], cp, w)
    run()
    gc.collect()
    ctypes.CDLL("libc.so.6").malloc_trim(0)  # hand freed blocks back: the peak is this call's
    with PeakRSS() as peak:
        run()
    print(json.dumps({"growth_mb": peak.growth_mb}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[101, 10_000, 100_000])
    ap.add_argument("--degrees", type=int, nargs="+", default=[7, 3])
    ap.add_argument("--m", type=int, default=16, help="control points")
    ap.add_argument("--n", type=int, default=7, help="joints")
    ap.add_argument("--order", type=int, default=4)
    ap.add_argument("--dtype", default="float64")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--budget", type=float, default=6.0, help="seconds per timing set")
    ap.add_argument("--rss", action="store_true", help="peak RSS at the largest size")
    ap.add_argument("--rss-route", choices=ROUTES, help=argparse.SUPPRESS)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.rss_route:
        _one_rss(args)
        return
    dtype = getattr(torch, args.dtype)
    print(describe())
    print(f"m = {args.m} control points, n = {args.n} joints, order K = {args.order}, {args.dtype}")
    for degree in args.degrees:
        for size in args.sizes:
            cp, spl, t, w = _setup(size, degree, args.m, args.n, args.order, dtype)
            with torch.no_grad():
                t0 = time.perf_counter()
                dense = spl._build_basis(t)
                t1 = time.perf_counter()
                banded = build_banded(spl, t)
                t2 = time.perf_counter()
            fns = _routes(spl, t, dense, banded)
            with torch.no_grad():
                ref = fns["hyper"]()
                for name in ("dense", "banded", "auto"):
                    err = float((fns[name]() - ref).abs().max() / (1 + ref.abs().max()))
                    if err > 1e-10:
                        raise RuntimeError(f"{name} differs from hyper by {err:.1e}")
                fwd = interleaved_min(fns, budget_s=args.budget, loop_s=0.01, windows=3)
            fb = interleaved_min(
                {k: _loss_grad(f, cp, w) for k, f in fns.items()},
                budget_s=args.budget,
                loop_s=0.01,
                windows=3,
            )
            sizes = f"dense {dense.numel():.2e}, banded {sum(x.numel() for x in banded):.2e} el."
            print(
                f"\nd = {degree}, B = {size}: build dense {fmt_time(t1 - t0)}, "
                f"banded {fmt_time(t2 - t1)}; {sizes}"
            )
            for label, res in (("fwd", fwd), ("f+b", fb)):
                cells = ", ".join(f"{k} {fmt_time(res[k])}" for k in ROUTES)
                ratios = (
                    f"hyper/banded {res['hyper'] / res['banded']:.1f}x, "
                    f"dense/banded {res['dense'] / res['banded']:.2f}x"
                )
                print(f"  {label}: {cells} | {ratios}")
            if args.rss and size == max(args.sizes):
                script = str(Path(__file__).resolve())
                common = ["--sizes", str(size), "--degrees", str(degree), "--m", str(args.m)]
                common += ["--n", str(args.n), "--order", str(args.order), "--dtype", args.dtype]
                growth = {
                    r: run_isolated(script, [*common, "--rss-route", r])["growth_mb"]
                    for r in ROUTES
                }
                print(
                    "  peak RSS growth, one f+b: "
                    + ", ".join(f"{r} {growth[r]:.0f} MB" for r in ROUTES)
                )


if __name__ == "__main__":
    main()
