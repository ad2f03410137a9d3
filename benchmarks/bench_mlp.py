"""Snap of a neural trajectory in a training loop: an MLP of time evaluated at hyper time.

``q(t) = mlp(t)``, ``mlp = Linear(1, 64) - SiLU - Linear(64, 64) - Tanh - Linear(64, 7)`` in
float64 (seed 0), t on a uniform grid of B samples in [0, 1], order K = 4, and the snap penalty
``loss = mean_b |d^4 q / dt^4 (t_b)|^2``, whose gradient w.r.t. the MLP's parameters is what a
training loop pays per step. For each B it times, in this process (minimum of interleaved
rounds, ``_common.interleaved_min``; calls under 10 ms repeated back to back for about 10 ms and
timed as the mean of that loop, wall clock):

* ``hyper fwd``: ``mlp(torch_hyper.variable(t, 4)).derivative(4)``, no grad;
* ``hyper f+b``: the loss from it, forward + backward to the parameters;
* ``jvp f+b``: the same snap by four nested ``torch.func.jvp`` through the plain MLP (the
  nesting of ``torch_hyper.baselines.nested_jvp_derivatives``, evaluated for the 4th order
  only: the helper also evaluates orders 0-3, about twice the work), forward + backward;
* ``plain f+b``: the plain MLP's forward + backward of ``mean_b |q(t_b)|^2`` (no derivatives:
  the floor);
* ``fd f+b``: the snap by the 5-point central stencil ``[1, -4, 6, -4, 1] / dt^4`` of the
  plain MLP on the grid itself (dt = grid spacing, interior samples only; none for B < 5),
  forward + backward;
* ``jax jet f+b``: ``jax.experimental.jet`` through the same MLP in jax (the same weights,
  float64), ``jax.jit(jax.grad(loss))``, compilation excluded (warm-up calls first); skipped
  with a message when jax is not importable. With ``--threads 1`` XLA gets one thread too.
  It runs in this process, interleaved with the torch calls (``bench_grad.py`` gives JAX its
  own process instead), so every candidate is timed on the wall clock: process CPU time would
  count XLA's helper threads.

The hyper time and the grid are made once, before timing, as a training loop holds them. Every
candidate gets one untimed call first (nested jvp's first call at B = 1e4 takes several times
its later ones). It checks that the snaps of hyper, nested jvp and jet agree to 1e-9 relative
(max |difference| / max |hyper snap|; exit 1 otherwise), prints that error, the gradients'
agreement, and the stencil's error (not exact: the point of the comparison), prints a table
and writes ``benchmarks/results/bench_mlp.json`` (not with ``--quick``).

Run: ``python benchmarks/bench_mlp.py --sizes 1 101 10000 --threads 1 [--quick]``.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
from _common import (  # noqa: E402
    describe,
    fmt_time,
    interleaved_min,
    set_threads,
    table,
    write_results,
)
from torch import nn  # noqa: E402

import torch_hyper as th  # noqa: E402
from torch_hyper.baselines import central_weights  # noqa: E402

K = 4
SIZES = (1, 101, 10_000)
TOL = 1e-9
LOOP_S = 0.01
METHODS = ("hyper_fwd", "hyper", "jvp", "plain", "fd", "jax")
LABELS = {
    "hyper_fwd": "hyper fwd",
    "hyper": "hyper f+b",
    "jvp": "jvp f+b",
    "plain": "plain f+b",
    "fd": "fd f+b",
    "jax": "jax jet f+b",
}


def make_mlp() -> nn.Sequential:
    """The benchmark's MLP, float64, fixed weights (seed 0)."""
    torch.manual_seed(0)
    return nn.Sequential(
        nn.Linear(1, 64), nn.SiLU(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, 7)
    ).double()


def penalty(snap: torch.Tensor) -> torch.Tensor:
    """mean over samples of |snap|^2; snap: (B, 7)."""
    return snap.pow(2).sum(-1).mean()


def jvp_snap(f: Callable[[torch.Tensor], torch.Tensor], t: torch.Tensor) -> torch.Tensor:
    """d^K f / dt^K at the (B,) times ``t`` by K nested ``torch.func.jvp`` (samples independent,
    so a tangent of ones gives every sample's derivative at once)."""
    ones = torch.ones_like(t)
    g = f
    for _ in range(K):
        g = (lambda h: lambda s: torch.func.jvp(h, (s,), (ones,))[1])(g)
    return g(t)


def fd_snap(q: torch.Tensor, dt: float) -> torch.Tensor:
    """The 5-point central 4th difference of q: (B, 7) on the grid -> (B - 4, 7) interior."""
    w = central_weights(K, 5)  # [1, -4, 6, -4, 1]
    n = q.shape[0] - 4
    return sum(wi * q[i : i + n] for i, wi in enumerate(w)) / dt**K


def torch_candidates(
    mlp: nn.Sequential, t: torch.Tensor
) -> tuple[dict[str, Callable[[], object]], dict[str, Callable[[], Any]]]:
    """The timed torch calls, and the calls that give each method's snap and gradient."""
    params = list(mlp.parameters())
    x = th.variable(t, K).unsqueeze(-1)  # (B, 1) hyper time, held by the training loop
    tp = t.unsqueeze(-1)
    b = t.numel()
    dt = 1.0 / (b - 1) if b > 1 else 0.0

    def plain_mlp(s: torch.Tensor) -> torch.Tensor:
        return mlp(s.unsqueeze(-1))

    def grad(loss: torch.Tensor) -> tuple[torch.Tensor, ...]:
        # the last bias does not reach the snap: a zero gradient, as hyper's
        return torch.autograd.grad(loss, params, allow_unused=True, materialize_grads=True)

    snaps: dict[str, Callable[[], torch.Tensor]] = {
        "hyper": lambda: mlp(x).derivative(K),
        "jvp": lambda: jvp_snap(plain_mlp, t),
    }
    if b >= 5:
        snaps["fd"] = lambda: fd_snap(mlp(tp), dt)

    def hyper_fwd() -> object:
        with torch.no_grad():
            return mlp(x).derivative(K)

    fns: dict[str, Callable[[], object]] = {
        "hyper_fwd": hyper_fwd,
        "hyper": lambda: grad(penalty(snaps["hyper"]())),
        "jvp": lambda: grad(penalty(snaps["jvp"]())),
        "plain": lambda: grad(penalty(mlp(tp))),
    }
    if "fd" in snaps:
        fns["fd"] = lambda: grad(penalty(snaps["fd"]()))
    checks = {m: (lambda m=m: (snaps[m]().detach(), fns[m]())) for m in snaps}
    return fns, checks


def jax_available() -> bool:
    try:
        import jax  # noqa: F401
        import jax.experimental.jet  # noqa: F401
    except ImportError:
        return False
    return True


def jax_candidate(mlp: nn.Sequential, t: torch.Tensor) -> tuple[Callable[[], object], Callable]:
    """``jit(grad(loss))`` of the jet snap through the same MLP in jax, and a (snap, grads)
    check call. The first call compiles."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.experimental.jet import jet

    jax.config.update("jax_enable_x64", True)
    params = tuple(jnp.asarray(p.detach().numpy()) for p in mlp.parameters())
    tj = jnp.asarray(t.numpy())
    ones, zeros = jnp.ones_like(tj), jnp.zeros_like(tj)

    def f(p: Any, s: Any) -> Any:
        w1, b1, w2, b2, w3, b3 = p
        h = jax.nn.silu(s[:, None] @ w1.T + b1)
        h = jnp.tanh(h @ w2.T + b2)
        return h @ w3.T + b3

    def snap(p: Any) -> Any:
        _, series = jet(lambda s: f(p, s), (tj,), ((ones,) + (zeros,) * (K - 1),))
        return series[K - 1]  # jet's series terms are derivatives, not coefficients

    def loss(p: Any) -> Any:
        return jnp.mean(jnp.sum(snap(p) ** 2, -1))

    step = jax.jit(jax.grad(loss))
    snap_j = jax.jit(snap)

    def run() -> object:
        return jax.block_until_ready(step(params))

    def check() -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        def to(a: Any) -> torch.Tensor:
            return torch.from_numpy(np.array(a))

        return to(snap_j(params)), tuple(to(g) for g in step(params))

    return run, check


def rel_err(got: torch.Tensor, want: torch.Tensor) -> float:
    return ((got - want).abs().max() / want.abs().max().clamp_min(1e-300)).item()


def grad_err(got: tuple[torch.Tensor, ...], want: tuple[torch.Tensor, ...]) -> float:
    """Max over parameters of max |difference| / max |hyper gradient| (all-zero ones skipped)."""
    return max(rel_err(g, w) for g, w in zip(got, want) if w.abs().max() > 0)


def run_size(b: int, use_jax: bool, quick: bool, budget: float) -> dict[str, Any]:
    mlp = make_mlp()
    t = torch.linspace(0.0, 1.0, b, dtype=torch.float64)
    fns, checks = torch_candidates(mlp, t)
    if use_jax:
        fns["jax"], checks["jax"] = jax_candidate(mlp, t)
    fns = {m: fns[m] for m in METHODS if m in fns}

    # correctness first (this also compiles jax and warms every path up)
    ref_snap, ref_grad = checks["hyper"]()
    errs: dict[str, float] = {}
    gerrs: dict[str, float] = {}
    for m, check in checks.items():
        if m == "hyper":
            continue
        snap, grads = check()
        want = ref_snap[2:-2] if m == "fd" else ref_snap
        errs[m] = rel_err(snap, want)
        if m != "fd":
            gerrs[m] = grad_err(grads, ref_grad)
    for f in fns.values():
        f()

    times = interleaved_min(
        fns,
        rounds=2 if quick else 7,
        budget_s=budget,
        loop_s=LOOP_S,
        windows=5 if b <= 1000 else 1,  # a 2.6 s jvp call five times a round is too long
    )
    row: dict[str, Any] = {"B": b}
    for m in METHODS:
        if m in times:
            row[f"{m}_s"] = times[m]
            row[m] = fmt_time(times[m])
    for key, num, den in (
        ("jvp/hyper", "jvp", "hyper"),
        ("jet/hyper", "jax", "hyper"),
        ("hyper/plain", "hyper", "plain"),
        ("fd/hyper", "fd", "hyper"),
    ):
        if num in times:
            row[key] = f"{times[num] / times[den]:.2f}x"
    for m, e in errs.items():
        row[f"{m}_err"] = f"{e:.1e}"
    for m, e in gerrs.items():
        row[f"{m}_grad_err"] = f"{e:.1e}"
    row["_bad"] = [m for m in ("jvp", "jax") if m in errs and not errs[m] <= TOL]
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="grid sizes B")
    ap.add_argument("--threads", type=int, default=1, help="torch (and XLA) threads")
    ap.add_argument("--budget", type=float, default=15.0, help="timing budget per B [s]")
    ap.add_argument("--quick", action="store_true", help="B = 1, 11, two rounds, not written")
    args = ap.parse_args(argv)
    if args.threads == 1:  # before jax is imported
        os.environ.setdefault(
            "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
        )
    set_threads(args.threads)
    if args.quick:
        args.sizes, args.budget = [1, 11], 1.0
    if any(b < 1 for b in args.sizes):
        ap.error("--sizes must be >= 1")
    use_jax = jax_available()
    if not use_jax:
        print("bench_mlp: jax not importable, skipping the JAX jet baseline")
    print(f"bench_mlp: snap penalty of an MLP trajectory, K={K}, float64, gradient w.r.t. weights")
    print(f"machine: {describe()}")
    rows = []
    for b in args.sizes:
        row = run_size(b, use_jax, args.quick, args.budget)
        rows.append(row)
        cells = [f"{LABELS[m]} {row[m]}" for m in METHODS if m in row]
        errs = [
            f"{m} snap err {row[f'{m}_err']}" for m in ("jvp", "jax", "fd") if f"{m}_err" in row
        ]
        gerrs = [
            f"{m} grad err {row[f'{m}_grad_err']}" for m in ("jvp", "jax") if f"{m}_grad_err" in row
        ]
        print(f"B={b:<6} " + " | ".join(cells), flush=True)
        print("         " + ", ".join(errs + gerrs))
        if b < 5:
            print("         (fd: no interior sample for B < 5)")
    bad = [(r["B"], m) for r in rows for m in r.pop("_bad")]
    cols = [("B", "B")]
    cols += [(LABELS[m], m) for m in METHODS]
    cols += [(k, k) for k in ("jvp/hyper", "jet/hyper", "hyper/plain", "fd/hyper")]
    cols += [("jvp err", "jvp_err"), ("jet err", "jax_err"), ("fd err", "fd_err")]
    md = table(rows, cols)
    print()
    print(md)
    print(
        "\nf+b: loss forward + backward to the MLP weights. plain: no derivatives (the floor). "
        "err: max |snap - hyper snap| / max |hyper snap| (fd: interior samples, its own dt^2 "
        "truncation and dt^-4 rounding error). ratios > 1 mean the left-hand one is slower."
    )
    if bad:
        print(f"bench_mlp: snaps disagree with hyper beyond {TOL:g}: {bad}")
        return 1
    if args.quick:
        print("(not written: --quick)")
        return 0
    cmd = "python benchmarks/bench_mlp.py " + " ".join(sys.argv[1:] if argv is None else argv)
    path = write_results("bench_mlp", rows, markdown=md, command=cmd.strip(), order=K)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
