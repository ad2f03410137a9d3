"""Exact snap gradients: forward + backward of an order-4 loss, torch_hyper vs the alternatives.

Tasks (issue 9):

* ``chain``: loss = sum_b |a_4|^2 + |Phi_4|^2 on the Table-I chain
  (``torch_hyper.robots.iiwa7_paper()``) along ``q_k(t) = delta_k sin t cos t`` at B time
  samples; gradient w.r.t. the trajectory parameters ``delta`` (7).
* ``kernel`` (only with ``--tasks kernel``): the chain part alone, ``theorem2_coeffs`` on
  random order-4 joint coefficients, cotangents on every output; gradient w.r.t. them.
* ``snap12`` / ``snap16``: the README's "Snap in a loss" pattern: iiwa 7 flange, septic
  clamped B-spline with 12 control points on 81 samples (``snap16``: 16 control points, 101
  samples), ``losses.snap_penalty(reduction="simpson")``; gradient w.r.t. the control points.

Methods (all compute the same loss and its gradient; each row is one (task, B, dtype)):

* ``fwd``: torch_hyper forward only, no grad (the reference for the ratios);
* ``hyper``: torch_hyper forward + backward (the hand-derived Theorem-2 adjoint);
* ``twin``: the same through the out-of-place autograd twin (the path before issue 9);
* ``fd``: 7-point central differences (step 0.02 s) of a plain batched torch POE (Rodrigues
  factors, 4x4 matmuls) on the same grid, same penalty, autograd backward;
* ``jvp``: four nested ``torch.func.jvp`` through the same plain FK, autograd backward;
* ``jax``: ``jax.experimental.jet`` through a plain jax FK, ``jit(value_and_grad)``
  (``chain`` task only; skipped with a message when jax is not importable).

Times: minimum over interleaved rounds of all methods in one process (``_common.interleaved_min``),
1 thread by default; in each round a call shorter than 10 ms is repeated back to back for about
10 ms and timed as the mean of that loop (what a loop of the call costs per call, garbage
collection included), five such loops per round. With one thread the time is the process's CPU
time, which on a shared machine leaves out the time other processes take (on a quiet one it is
the wall time). The timed call is the user's call only: the parameters are leaf tensors made
once and the hyper time before timing, as a user holds them (the B-spline basis is cached by
the warm-up call, as by a user's first call). Peak RSS: growth of the peak over the RSS
before the first call, one fresh process per (task, method, B, dtype)
(``_common.run_isolated``), from ``--rss-min`` on (default 1e4; small batches only show the
interpreter's noise). Nested jvp runs up to ``--jvp-max``
(default 1e4: at 1e5 its forward alone takes seconds and GBs). Ratios are method / ``fwd``
(for ``hyper``) and method / ``hyper`` (for the others).

Usage::

    python benchmarks/bench_grad.py                     # B = 1, 101, 1e4, 1e5; float64, float32
    python benchmarks/bench_grad.py --quick             # B = 1, 101; float64; no RSS processes
    python benchmarks/bench_grad.py --sizes 1 101 10000 --dtypes float64 --threads 1
    python benchmarks/bench_grad.py --breakdown --tasks snap16   # where the loss path's time goes

``--breakdown`` (snap tasks; printed, not written to the results): the README pattern's
forward + backward split into its parts by removing them one at a time, all variants timed
interleaved in one process (the parts' times in the loop of the whole call, caches as they are
there, which is more than each part timed alone): ``spline`` (B-spline basis contraction) =
whole - (joint coefficients as the leaf); ``penalty`` (fused snap penalty) = that - (a one-entry
loss instead of the penalty); ``wrapper`` (``ScrewChain.hyper_state`` around the kernel, and the
one-entry loss) = that - ``kernel`` (``theorem2_state`` alone, given the penalty's cotangents).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import (  # noqa: E402
    PeakRSS,
    describe,
    fmt_time,
    interleaved_min,
    run_isolated,
    set_threads,
    table,
    write_results,
)

SIZES = (1, 101, 10_000, 100_000)
DTYPES = ("float64", "float32")
METHODS = ("fwd", "hyper", "twin", "fd", "jvp", "jax")
SNAP_TASKS = {"snap12": (12, 81), "snap16": (16, 101)}
ORDER = 4
FD_STEP = 0.02
DURATION = 4.0  # s, of the B-spline tasks
#: each timed sample is the mean of back-to-back calls filling this many seconds (``timeit``'s
#: rule, ``_common.interleaved_min(loop_s=...)``), WINDOWS such samples per method and round: a
#: call of a millisecond timed alone between the other methods' calls pays their cold caches,
#: not what a loop of the call costs
LOOP_S = 0.01
WINDOWS = 5


def _jax_available() -> bool:
    try:
        import jax  # noqa: F401
        import jax.experimental.jet  # noqa: F401
    except Exception:
        return False
    return True


# -- plain forward kinematics (independent of torch_hyper's kernels) ----------------------------


def _twists(torch: Any, axes: Any, points: Any) -> Any:
    """(n, 4, 4) twist matrices of revolute joints with unit ``axes`` through ``points``."""
    n = axes.shape[0]
    s = torch.zeros(n, 4, 4, dtype=axes.dtype)
    for k in range(n):
        u = axes[k]
        s[k, :3, :3] = torch.stack(
            [
                torch.stack([u[0] * 0, -u[2], u[1]]),
                torch.stack([u[2], u[0] * 0, -u[0]]),
                torch.stack([-u[1], u[0], u[0] * 0]),
            ]
        )
        s[k, :3, 3] = torch.linalg.cross(points[k], u, dim=0)
    return s


def plain_fk_factory(torch: Any, axes: Any, points: Any, home: Any) -> Callable[[Any], Any]:
    """Batched plain POE ``q (N, n) -> g (N, 4, 4)``: Rodrigues factors and 4x4 matmuls."""
    s = _twists(torch, axes, points)
    s2 = s @ s
    eye = torch.eye(4, dtype=axes.dtype)

    def fk(q: Any) -> Any:
        g = None
        for k in range(s.shape[0]):
            sn = torch.sin(q[:, k])[:, None, None]
            omc = (1.0 - torch.cos(q[:, k]))[:, None, None]
            e = eye + sn * s[k] + omc * s2[k]
            g = e if g is None else g @ e
        return g @ home

    return fk


def _invariant_loss(torch: Any, derivs: list[Any]) -> Any:
    """sum |a_4|^2 + |Phi_4|^2 from pose derivatives [g, g', ..., g''''] (B, 4, 4)."""
    rot, r = derivs[0][:, :3, :3], derivs[0][:, :3, 3]
    phi = derivs[ORDER][:, :3, :3] @ rot.mT
    a = derivs[ORDER][:, :3, 3] - (phi @ r.unsqueeze(-1)).squeeze(-1)
    return a.pow(2).sum() + phi.pow(2).sum()


def _simpson(torch: Any, values: Any, dt: float) -> Any:
    n = values.shape[0]
    w = values.new_ones(n)
    w[1:-1:2] = 4.0
    w[2:-1:2] = 2.0
    return (values * w).sum() * (dt / 3.0)


# -- the tasks ----------------------------------------------------------------------------------


def make_chain_task(method: str, size: int, dtype_name: str) -> Callable[[], object]:
    """One call of ``method`` on the ``chain`` task (loss, and gradient unless ``fwd``)."""
    import torch

    import torch_hyper as th
    import torch_hyper.baselines
    from torch_hyper._series import scale_to_coeffs
    from torch_hyper.robots._paper import PAPER_DELTA

    dtype = getattr(torch, dtype_name)
    t64 = torch.linspace(0.0, math.pi, size, dtype=torch.float64) if size > 1 else None
    t64 = torch.tensor([0.7 * math.pi], dtype=torch.float64) if t64 is None else t64
    delta0 = torch.tensor(PAPER_DELTA, dtype=dtype)
    chain = th.robots.iiwa7_paper()

    if method == "jax":
        return _jax_chain(chain, t64, delta0, dtype_name)
    if method in ("fwd", "hyper", "twin"):
        # d^j/dt^j of (1/2) sin 2t = 2^(j-1) sin(2t + j pi/2), as normalised coefficients
        waves = torch.stack(
            [2.0 ** (j - 1) * torch.sin(2 * t64 + j * math.pi / 2) for j in range(ORDER + 1)]
        )
        base = scale_to_coeffs(waves).to(dtype)[:, :, None]  # (K+1, B, 1)

        def loss_of(delta: Any) -> Any:
            s = chain.hyper_state_coeffs(base * delta)
            return s.a(ORDER).pow(2).sum() + s.phi(ORDER).pow(2).sum()

        return _timed_call(loss_of, delta0, method)
    fk = plain_fk_factory(
        torch, chain.axes.to(dtype), chain.points.to(dtype), torch.eye(4, dtype=dtype)
    )
    t = t64.to(dtype)

    def derivs_of(delta: Any) -> list[Any]:
        def g(tt: Any) -> Any:
            return fk((0.5 * torch.sin(2 * tt))[:, None] * delta)

        if method == "fd":
            return th.baselines.central_difference_derivatives(g, t, ORDER, FD_STEP)
        return th.baselines.nested_jvp_derivatives(g, t, ORDER)

    delta = delta0.clone().requires_grad_(True)

    def plain() -> object:
        return torch.autograd.grad(_invariant_loss(torch, derivs_of(delta)), delta)

    return plain


def _jax_chain(chain: Any, t64: Any, delta0: Any, dtype_name: str) -> Callable[[], object]:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.experimental.jet import jet

    jax.config.update("jax_enable_x64", True)
    jdt = jnp.float64 if dtype_name == "float64" else jnp.float32
    axes = np.asarray(chain.axes, dtype=np.float64)
    points = np.asarray(chain.points, dtype=np.float64)
    n = axes.shape[0]
    s = np.zeros((n, 4, 4))
    for k in range(n):
        u = axes[k]
        s[k, :3, :3] = [[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]]
        s[k, :3, 3] = np.cross(points[k], u)
    sj, s2j, eye = jnp.asarray(s, jdt), jnp.asarray(s @ s, jdt), jnp.eye(4, dtype=jdt)
    t = jnp.asarray(t64.numpy(), jdt)

    def g_of_t(tt: Any, delta: Any) -> Any:
        q = (0.5 * jnp.sin(2 * tt))[:, None] * delta
        g = None
        for k in range(n):
            e = (
                eye
                + jnp.sin(q[:, k])[:, None, None] * sj[k]
                + (1 - jnp.cos(q[:, k]))[:, None, None] * s2j[k]
            )
            g = e if g is None else g @ e
        return g

    def loss(delta: Any) -> Any:
        ones = jnp.ones_like(t)
        zeros = jnp.zeros_like(t)
        g0, series = jet(lambda tt: g_of_t(tt, delta), (t,), ((ones,) + (zeros,) * (ORDER - 1),))
        g4 = series[ORDER - 1]  # jet's series terms are derivatives
        rot, r = g0[:, :3, :3], g0[:, :3, 3]
        phi = g4[:, :3, :3] @ jnp.swapaxes(rot, -1, -2)
        a = g4[:, :3, 3] - jnp.einsum("bij,bj->bi", phi, r)
        return jnp.sum(a**2) + jnp.sum(phi**2)

    step = jax.jit(jax.value_and_grad(loss))
    delta = jnp.asarray(delta0.double().numpy(), jdt)

    def run() -> object:
        value, grad = step(delta)
        return grad.block_until_ready()

    return run


def make_snap_task(task: str, method: str, dtype_name: str) -> Callable[[], object]:
    """One call of ``method`` on the README's snap-in-a-loss pattern."""
    import torch

    import torch_hyper as th
    import torch_hyper.baselines

    m, samples = SNAP_TASKS[task]
    dtype = getattr(torch, dtype_name)
    chain = th.robots.iiwa7(dtype).screw_chain
    s = torch.linspace(0.0, 2 * math.pi, m, dtype=dtype)[:, None]
    ctrl0 = 0.4 * torch.sin(s + torch.arange(7, dtype=dtype))
    times = torch.linspace(0.0, DURATION, samples, dtype=dtype)
    dt = DURATION / (samples - 1)

    if method in ("fwd", "hyper", "twin"):
        t = th.variable(times, order=ORDER)

        def loss_of(ctrl: Any) -> Any:
            spline = th.trajectory.BSpline(ctrl, degree=7, duration=DURATION)
            state = chain.hyper_state(spline(t))
            return th.losses.snap_penalty(state, reduction="simpson", dt=dt)

        return _timed_call(loss_of, ctrl0, method)
    home = chain.home.to(dtype)
    fk = plain_fk_factory(torch, chain.axes.to(dtype), chain.points.to(dtype), home)

    ctrl = ctrl0.clone().requires_grad_(True)

    def plain() -> object:
        spline = th.trajectory.BSpline(ctrl, degree=7, duration=DURATION, outside="extrapolate")

        def r_of_t(tt: Any) -> Any:
            return fk(spline(tt))[:, :3, 3]

        if method == "fd":
            derivs = th.baselines.central_difference_derivatives(r_of_t, times, ORDER, FD_STEP)
        else:
            derivs = th.baselines.nested_jvp_derivatives(r_of_t, times, ORDER)
        loss = _simpson(torch, derivs[ORDER].pow(2).sum(-1), dt)
        return torch.autograd.grad(loss, ctrl)

    return plain


def breakdown_calls(task: str, dtype_name: str) -> dict[str, Callable[[], object]]:
    """The variants of ``--breakdown`` for a snap task: name -> one forward + backward call."""
    import torch

    import torch_hyper as th
    import torch_hyper.chain._backward as backward

    m, samples = SNAP_TASKS[task]
    dtype = getattr(torch, dtype_name)
    chain = th.robots.iiwa7(dtype).screw_chain
    s = torch.linspace(0.0, 2 * math.pi, m, dtype=dtype)[:, None]
    ctrl = (0.4 * torch.sin(s + torch.arange(7, dtype=dtype))).requires_grad_(True)
    dt = DURATION / (samples - 1)
    t = th.variable(torch.linspace(0.0, DURATION, samples, dtype=dtype), order=ORDER)
    qc = th.trajectory.BSpline(ctrl, degree=7, duration=DURATION)(t).coeffs.detach()
    q = qc.clone().requires_grad_(True)
    axes, points, home, consts = chain._consts(dtype, torch.device("cpu"))
    bottom = chain._bottom_row(dtype, torch.device("cpu"))

    def whole() -> object:
        spline = th.trajectory.BSpline(ctrl, degree=7, duration=DURATION)
        state = chain.hyper_state(spline(t))
        return torch.autograd.grad(th.losses.snap_penalty(state, reduction="simpson", dt=dt), ctrl)

    def no_spline() -> object:
        state = chain.hyper_state(th.HyperTensor.from_coeffs(q))
        return torch.autograd.grad(th.losses.snap_penalty(state, reduction="simpson", dt=dt), q)

    def no_penalty() -> object:
        state = chain.hyper_state(th.HyperTensor.from_coeffs(q))
        return torch.autograd.grad(state.coeffs[ORDER, 0, 0, 3], q)

    st = chain.hyper_state(th.HyperTensor.from_coeffs(q))
    pen = th.losses.snap_penalty(st, reduction="simpson", dt=dt)
    cot = torch.autograd.grad(pen, (st.coeffs, st.pose))

    def kernel() -> object:
        hc, pose = backward.theorem2_state(
            q, axes, points, chain._revolute, home, bottom, consts=consts
        )
        return torch.autograd.grad((hc, pose), q, cot)

    return {"whole": whole, "no_spline": no_spline, "no_penalty": no_penalty, "kernel": kernel}


def run_breakdown(tasks: list[str], dtypes: list[str], budget: float, threads: int) -> None:
    """``--breakdown``: print the split of the snap tasks' forward + backward (see the module
    docstring)."""
    for task in [t for t in tasks if t in SNAP_TASKS]:
        for dtype_name in dtypes:
            times = interleaved_min(
                breakdown_calls(task, dtype_name),
                rounds=9,
                budget_s=budget,
                loop_s=LOOP_S,
                windows=WINDOWS,
                clock=_clock(threads),
            )
            whole = times["whole"]
            parts = {
                "kernel": times["kernel"],
                "wrapper": times["no_penalty"] - times["kernel"],
                "penalty": times["no_spline"] - times["no_penalty"],
                "spline": whole - times["no_spline"],
            }
            cells = ", ".join(f"{k} {fmt_time(v)} ({v / whole:.0%})" for k, v in parts.items())
            print(f"{task} {dtype_name}: fwd+bwd {fmt_time(whole)} = {cells}", flush=True)


def make_kernel_task(method: str, size: int, dtype_name: str) -> Callable[[], object]:
    """The chain part alone: ``theorem2_coeffs`` on random order-4 joint coefficients."""
    import torch

    import torch_hyper as th
    import torch_hyper.chain._backward as backward

    dtype = getattr(torch, dtype_name)
    chain = th.robots.iiwa7_paper()
    axes, points, _, consts = chain._consts(dtype, torch.device("cpu"))
    gen = torch.Generator().manual_seed(0)
    qc0 = (0.5 * torch.randn(ORDER + 1, size, 7, generator=gen, dtype=torch.float64)).to(dtype)
    w = torch.randn(ORDER + 1, size, 3, 4, generator=gen, dtype=torch.float64).to(dtype)

    def run(qc: Any) -> Any:
        return backward.theorem2_coeffs(qc, axes, points, chain._revolute, consts=consts)

    if method == "fwd":

        def fwd() -> object:
            with torch.no_grad():
                return run(qc0)

        return fwd

    def grad() -> object:
        backward.FAST_BACKWARD = method == "hyper"
        try:
            qc = qc0.clone().requires_grad_(True)
            hc, pose = run(qc)
            return torch.autograd.grad((hc * w).sum() + pose.sum(), qc)
        finally:
            backward.FAST_BACKWARD = True

    return grad


def make(task: str, method: str, size: int, dtype_name: str) -> Callable[[], object]:
    if task == "kernel":
        return make_kernel_task(method, size, dtype_name)
    if task == "chain":
        return make_chain_task(method, size, dtype_name)
    return make_snap_task(task, method, dtype_name)


def _timed_call(loss_of: Callable[[Any], Any], param0: Any, method: str) -> Callable[[], object]:
    """The timed call of a torch method: the loss without grad (``fwd``), or loss and gradient
    w.r.t. a parameter leaf made once outside the call (``hyper``: fast backward; ``twin``: the
    autograd twin)."""
    import torch

    import torch_hyper.chain._backward as backward

    if method == "fwd":

        def fwd() -> object:
            with torch.no_grad():
                return loss_of(param0)

        return fwd

    param = param0.clone().requires_grad_(True)  # the user's parameter, made once

    def grad() -> object:
        backward.FAST_BACKWARD = method == "hyper"
        try:
            return torch.autograd.grad(loss_of(param), param)
        finally:
            backward.FAST_BACKWARD = True

    return grad


def methods_for(task: str) -> list[str]:
    if task == "kernel":
        return ["fwd", "hyper", "twin"]
    out = [m for m in METHODS if task == "chain" or m != "jax"]
    if "jax" in out and not _jax_available():
        print("bench_grad: jax not importable, skipping the JAX jet baseline")
        out.remove("jax")
    return out


# -- workers and driver -------------------------------------------------------------------------


def rss_worker(task: str, method: str, size: int, dtype_name: str) -> dict[str, Any]:
    fn = make(task, method, size, dtype_name)
    if method == "jax":
        fn()  # XLA compilation is not the method's memory
    with PeakRSS() as rss:
        fn()
    return {"peak_mb": rss.growth_mb}


def time_row(
    task: str, size: int, dtype_name: str, methods: list[str], budget: float, threads: int
) -> dict[str, float]:
    """Interleaved minimum of the torch methods in this process; JAX in its own process.

    JAX runs apart because its compiler and thread pools disturb the torch timings when they
    share a process; its first call (tracing and XLA compilation) is excluded.
    """
    fns = {m: make(task, m, size, dtype_name) for m in methods if m != "jax"}
    times = interleaved_min(
        fns, rounds=7, budget_s=budget, loop_s=LOOP_S, windows=WINDOWS, clock=_clock(threads)
    )
    if "jax" in methods:
        args = ["--jax-time", task, str(size), dtype_name, str(budget), "--threads", str(threads)]
        times["jax"] = run_isolated(__file__, args)["time_s"]
    return times


def jax_time_worker(
    task: str, size: int, dtype_name: str, budget: float, threads: int
) -> dict[str, float]:
    fn = make(task, "jax", size, dtype_name)
    fn()  # trace + compile
    # wall time: XLA's runtime keeps helper threads busy even with one compute thread, so its
    # process CPU time (about 2x its wall time on 2 cores) would overstate what a caller waits
    best = interleaved_min(
        {"jax": fn},
        rounds=7,
        budget_s=budget,
        loop_s=LOOP_S,
        windows=WINDOWS,
        clock=time.perf_counter,
    )
    return {"time_s": best["jax"]}


def _clock(threads: int) -> Callable[[], float]:
    """CPU time for single-threaded runs (immune to other processes on a shared machine; one
    thread: equal to the wall time of a quiet one), wall time for multi-threaded ones."""
    return time.process_time if threads == 1 else time.perf_counter


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    p.add_argument("--dtypes", nargs="+", default=list(DTYPES), choices=DTYPES)
    p.add_argument("--tasks", nargs="+", default=["chain", *SNAP_TASKS])
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument("--threads", type=int, default=1, help="torch (and XLA) threads")
    p.add_argument(
        "--no-write",
        action="store_true",
        help="print only; do not overwrite benchmarks/results (implied by --quick)",
    )
    p.add_argument("--quick", action="store_true", help="B = 1, 101; float64; no RSS runs")
    p.add_argument("--no-rss", action="store_true", help="skip the isolated peak-RSS runs")
    p.add_argument(
        "--rss-min", type=int, default=10_000, help="measure peak RSS only from this B on"
    )
    p.add_argument(
        "--jvp-max", type=int, default=10_000, help="largest B for nested jvp (slow, GBs)"
    )
    p.add_argument("--budget", type=float, default=4.0, help="timing budget per row [s]")
    p.add_argument(
        "--breakdown",
        action="store_true",
        help="print where the snap tasks' forward + backward goes (spline, penalty, kernel)",
    )
    p.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    p.add_argument("--jax-time", nargs=4, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.threads == 1:
        os.environ.setdefault(
            "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
        )
    set_threads(args.threads)
    if args.worker:
        task, method, size, dtype_name = args.worker
        print(json.dumps(rss_worker(task, method, int(size), dtype_name)))
        return 0
    if args.jax_time:
        task, size, dtype_name, budget = args.jax_time
        print(json.dumps(jax_time_worker(task, int(size), dtype_name, float(budget), args.threads)))
        return 0
    if args.quick:
        args.sizes, args.dtypes, args.no_rss = [1, 101], ["float64"], True
    if args.breakdown:
        print(describe())
        run_breakdown(args.tasks, args.dtypes, args.budget, args.threads)
        return 0
    print("bench_grad: order-4 loss, forward + backward (gradient w.r.t. trajectory parameters)")
    print(describe())
    rows: list[dict[str, Any]] = []
    for task in args.tasks:
        methods = [m for m in methods_for(task) if m in args.methods]
        sizes = [SNAP_TASKS[task][1]] if task in SNAP_TASKS else args.sizes
        for dtype_name in args.dtypes:
            for size in sizes:
                row_methods = [m for m in methods if m != "jvp" or size <= args.jvp_max]
                if len(row_methods) < len(methods):
                    print(f"  (nested jvp skipped at B = {size} > --jvp-max {args.jvp_max})")
                times = time_row(task, size, dtype_name, row_methods, args.budget, args.threads)
                peaks: dict[str, float] = {}
                if not args.no_rss and size >= min(args.rss_min, sizes[-1]):
                    for m in row_methods:
                        extra = ["--threads", str(args.threads)]
                        res = run_isolated(
                            __file__, ["--worker", task, m, str(size), dtype_name, *extra]
                        )
                        peaks[m] = res["peak_mb"]
                row = _row(task, size, dtype_name, times, peaks)
                rows.append(row)
                print(_line(row, row_methods), flush=True)
    markdown = _markdown(rows)
    print()
    print(markdown)
    command = "python benchmarks/bench_grad.py " + " ".join(argv or sys.argv[1:])
    if args.quick or args.no_write:
        print("\n(not written: --quick / --no-write)")
        return 0
    name = "bench_grad_kernel" if args.tasks == ["kernel"] else "bench_grad"
    path = write_results(name, rows, markdown=markdown, command=command.strip())
    print(f"\nwrote {path}")
    return 0


def _row(
    task: str, size: int, dtype_name: str, times: dict[str, float], peaks: dict[str, float]
) -> dict[str, Any]:
    row: dict[str, Any] = {"task": task, "B": size, "dtype": dtype_name}
    for m, t in times.items():
        row[f"{m}_s"] = t
        row[m] = fmt_time(t)
    for m, mb in peaks.items():
        row[f"{m}_mb"] = round(mb, 1)
    hyper, fwd = times.get("hyper"), times.get("fwd")
    if hyper and fwd:
        row["hyper_over_fwd"] = f"{hyper / fwd:.2f}x"
    for m in ("twin", "fd", "jvp", "jax"):
        if hyper and m in times:
            row[f"{m}_over_hyper"] = f"{times[m] / hyper:.2f}x"
    return row


def _line(row: dict[str, Any], methods: list[str]) -> str:
    cells = [f"{row['task']:<6} B={row['B']:<6} {row['dtype']:<7}"]
    for m in methods:
        mb = row.get(f"{m}_mb")
        cells.append(f"{m} {row[m]}" + (f" ({mb:.0f} MB)" if mb is not None else ""))
    ratios = [f"hyper/fwd {row.get('hyper_over_fwd', '?')}"]
    ratios += [f"{m}/hyper {row[f'{m}_over_hyper']}" for m in methods if f"{m}_over_hyper" in row]
    return " | ".join(cells) + "\n    " + ", ".join(ratios)


def _markdown(rows: list[dict[str, Any]]) -> str:
    cols = [("task", "task"), ("B", "B"), ("dtype", "dtype"), ("fwd (no grad)", "fwd")]
    cols += [("hyper fwd+bwd", "hyper"), ("/fwd", "hyper_over_fwd")]
    cols += [("twin", "twin"), ("FD", "fd"), ("nested jvp", "jvp"), ("JAX jet", "jax")]
    cols += [("twin/hyper", "twin_over_hyper"), ("FD/hyper", "fd_over_hyper")]
    cols += [("jvp/hyper", "jvp_over_hyper"), ("jet/hyper", "jax_over_hyper")]
    cols += [("hyper MB", "hyper_mb"), ("twin MB", "twin_mb"), ("FD MB", "fd_mb")]
    cols += [("jet MB", "jax_mb")]
    return table(rows, cols)


if __name__ == "__main__":
    sys.exit(main())
