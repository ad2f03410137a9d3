"""Minimum-snap Cartesian waypoint passing for the KUKA iiwa 7 with an exact snap penalty.

The iiwa 7 R800 (``torch_hyper.robots.iiwa7()``, datasheet geometry, metres) starts at rest in
one joint configuration, must pass its flange through three Cartesian waypoints at fixed times
and end at rest in another configuration, all in T seconds. The trajectory is a septic
(degree 7) clamped B-spline whose first and last four control points are pinned (rest up to
jerk at both ends); the free control points are optimised for

    loss = sum_i |p(t_i) - w_i|^2 / sigma^2  +  w * int_0^T |d^4 p / dt^4|^2 dt  (+ limit hinges)

with Adam, then L-BFGS. The snap integral is computed exactly: the spline is evaluated on hyper
time ``t + e`` (order 4), the flange hyper-state comes from Theorem 2 (``ScrewChain`` fast path,
eq. (48)) and its snap is coefficient 4 of the hyper position (eq. (46)), integrated by
Simpson's rule on a time grid.

Compared, at the same waypoint weight (the table reports the waypoint error reached):

* ``start``: per-waypoint IK configurations interpolated by the spline (what a user has before
  optimising);
* ``exact``: the loss above (torch_hyper);
* ``fd``: the same loss, snap from 4th-order finite differences of positions sampled by plain
  FK on the same grid (how cuRobo and PyRoki compute jerk);
* ``fd-fine``: the same on a grid 16 times finer (``--fd-fine-samples``): what finite
  differences cost when their penalty is to come nearer the exact one (their error falls only
  as 1/N, the stencil missing the ends);
* ``joint``: joint-space snap minimisation, ``int |q''''|^2 dt`` instead of the Cartesian term;
* ``nested-jvp``: the exact penalty by four nested ``torch.func.jvp`` through plain FK (same
  values; only its time per iteration is measured, on a few Adam steps).

Every result is then scored with the TRUE flange jerk and snap (exact, torch_hyper, on a dense
grid): peak and RMS. Writes ``ee_jerk_snap.png``, ``joints.png`` and ``results.json`` to
``--out`` and prints the table; the last line is ``RESULT <json>``.

The spline is linear in its control points, so on the fixed grid it is one matrix product with
a cached basis (``BSpline.basis``) for every method; the methods differ in how they get the snap.
The grid, its hyper time and the waypoints' places on it are built once. Each method takes the
waypoint positions from the flange positions it computes on the grid anyway (the hyper-state's
plain pose for ``exact``, the sampled FK for ``fd``; ``joint`` has none and calls FK at the
waypoint times) and the limit hinges from its own joint sample. The table's ``chain ms`` is the
chain call alone (forward + backward); the rest of an iteration (spline, penalty, hinges,
waypoint term, optimiser step) is the same kind of work for every method, so the difference in
ms/iter between ``exact`` and ``fd`` is about the difference in chain ms. What each chain call
computes on its grid: ``exact`` the order-4 hyper-state by Theorem 2 (coefficients 1..4 of the
top rows of ``h``, eq. (48), and the plain pose) and its hand-derived adjoint; ``fd`` the plain
pose alone (the same kernel at order 0) and its adjoint; ``joint`` the plain pose at the
waypoint times. ``exact`` calls no FK besides its hyper-state and asks for the order the snap
needs (4): the gap in chain ms is the cost of orders 1..4 in the kernel.

The finite-difference snap needs a fine grid (its stencil error falls as dt^2, and it cannot
reach the two samples at each end); the exact snap is exact at every sample, so its grid only
has to carry Simpson's rule. ``--exact-samples`` gives the exact method a grid of its own
(default: the shared ``--samples`` grid, so that by default every method sees the same grid).

Usage::

    python examples/optimize_trajectory.py --out out/          # about a minute or two
    python examples/optimize_trajectory.py --quick --out out/  # CI: well under a minute

Plots need matplotlib and the progress bar tqdm (``pip install -e '.[examples]'``); without
them the script still runs and says what it skipped.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from torch_hyper import losses, variable
from torch_hyper.baselines import nested_jvp_derivatives
from torch_hyper.robots import iiwa7
from torch_hyper.trajectory import BSpline

DTYPE = torch.float64
DEGREE = 7
PINNED = 4  # equal first/last 4 control points: zero velocity, acceleration, jerk at the ends

Q_START = [0.0, 0.6, 0.0, -1.3, 0.0, 0.9, 0.0]
Q_END = [1.3, 0.2, 0.3, -1.6, 0.4, 1.1, 0.6]
# joint configurations whose flange positions are the Cartesian waypoints (their "IK")
Q_WAY = [
    [0.5, 1.0, -0.3, -0.8, 0.3, 0.5, 0.2],
    [0.9, 0.3, 0.4, -1.9, -0.4, 1.3, 0.3],
    [1.4, 0.8, 0.1, -0.7, 0.6, 0.8, 0.5],
]


def build_problem(args: argparse.Namespace) -> dict:
    """Robot, waypoints, the spline parametrisation and the initial (IK-interpolating) guess."""
    robot = iiwa7(DTYPE)
    chain = robot.screw_chain
    T = args.duration
    q_start = torch.tensor(Q_START, dtype=DTYPE)
    q_end = torch.tensor(Q_END, dtype=DTYPE)
    q_way = torch.tensor(Q_WAY, dtype=DTYPE)
    n_way = q_way.shape[0]
    t_way = torch.arange(1, n_way + 1, dtype=DTYPE) * (T / (n_way + 1))
    p_way = chain.forward_kinematics(q_way)[:, :3, 3]
    m = args.control_points
    n_free = m - 2 * PINNED

    def full(free: Tensor) -> Tensor:
        return torch.cat([q_start.expand(PINNED, 7), free, q_end.expand(PINNED, 7)], 0)

    # initial guess: linear in the control index, then the smallest change that makes the
    # spline hit the waypoint configurations at t_i (the usual "IK + spline" starting point)
    s = torch.linspace(0.0, 1.0, n_free + 2, dtype=DTYPE)[1:-1, None]
    lin = q_start + s * (q_end - q_start)
    basis = BSpline(full(lin), DEGREE, T).basis(t_way)  # (n_way, m)
    resid = q_way - basis @ full(lin)
    b_free = basis[:, PINNED : m - PINNED]
    free0 = lin + torch.linalg.pinv(b_free) @ resid
    return {
        "robot": robot,
        "chain": chain,
        "T": T,
        "t_way": t_way,
        "p_way": p_way,
        "full": full,
        "free0": free0,
    }


def waypoint_error(pb: dict, free: Tensor) -> Tensor:
    """(n_way,) distances [m] of the flange from the waypoints at their times (own FK call)."""
    q = BSpline(pb["full"](free), DEGREE, pb["T"])(pb["t_way"])
    p = pb["chain"].forward_kinematics(q)[:, :3, 3]
    return (p - pb["p_way"]).norm(dim=-1)


class Grid:
    """The time grid every method samples, and what depends only on it (built once).

    Args:
        times: (N,) uniform grid [s] (odd N: Simpson's rule).
        t_way: (n_way,) waypoint times.

    Attributes:
        times, dt: the grid and its spacing.
        t4, t1: hyper time ``times + e`` of order 4 (snap) and 1 (velocity limits).
        way: indices of the waypoint times in the grid, or None when one of them is not exactly
            a grid time (then every method evaluates the waypoints by a separate FK call).
    """

    def __init__(self, times: Tensor, t_way: Tensor) -> None:
        n = times.shape[0]
        self.times = times
        self.dt = float(times[-1] - times[0]) / (n - 1)
        self.t4 = variable(times, 4)
        self.t1 = variable(times, 1)
        idx = torch.round((t_way - times[0]) / self.dt).long().clamp(0, n - 1)
        self.way = idx if torch.equal(times[idx], t_way) else None


# ----------------------------------------------------------------------------- penalties
# Each returns (int |snap|^2 dt, hyper joint values of order >= 1 for the limit hinges, flange
# positions on the grid or None): for the waypoint term a method reuses the positions it computes
# anyway (the hyper-state's plain pose, the sampled FK) when the waypoint times are grid times.


def exact_snap(pb: dict, spline: BSpline, grid: Grid) -> tuple[Tensor, Tensor, Tensor | None]:
    """int |p''''|^2 dt, exact snap (hyper-state, Theorem 2), Simpson on the grid."""
    q = spline(grid.t4)
    state = pb["chain"].hyper_state(q)
    snap = losses.snap_penalty(state, reduction="simpson", dt=grid.dt)
    return snap, q, state.translation  # order 0 of the hyper-state: the plain FK on the grid


def fd_snap(pb: dict, spline: BSpline, grid: Grid) -> tuple[Tensor, Tensor, Tensor | None]:
    """int |p''''|^2 dt with p'''' from 4th-order central differences of sampled plain FK."""
    q = spline(grid.t1)  # order 1: the joint values for FK, the velocities for the limits
    p = pb["chain"].forward_kinematics(q.primal)[:, :3, 3]
    dt = grid.dt
    d4 = (p[4:] - 4 * p[3:-1] + 6 * p[2:-2] - 4 * p[1:-3] + p[:-4]) / dt**4
    return (d4**2).sum(-1).sum() * dt, q, p


def joint_snap(pb: dict, spline: BSpline, grid: Grid) -> tuple[Tensor, Tensor, Tensor | None]:
    """int |q''''|^2 dt (joint space, exact); no flange positions on the grid."""
    q = spline(grid.t4)
    return losses.joint_snap_penalty(q, reduction="simpson", dt=grid.dt), q, None


def nested_jvp_snap(pb: dict, spline: BSpline, grid: Grid) -> tuple[Tensor, Tensor, Tensor | None]:
    """The exact penalty again, snap by nested ``torch.func.jvp`` through plain FK.

    :func:`torch_hyper.baselines.nested_jvp_derivatives` returns every order 0..4 (as the
    hyper-state does); the snap is the last, the positions the first.
    """
    chain = pb["chain"]

    def pos(t: Tensor) -> Tensor:
        # under torch.func.jvp the time is differentiated: the spline takes the hyper route
        return chain.forward_kinematics(spline(t))[:, :3, 3]

    derivs = nested_jvp_derivatives(pos, grid.times, 4)
    snap = losses.time_integral((derivs[4] ** 2).sum(-1), dt=grid.dt, rule="simpson")
    return snap, spline(grid.t1), derivs[0]


PENALTIES = {
    "exact": exact_snap,
    "fd": fd_snap,
    "fd-fine": fd_snap,
    "joint": joint_snap,
    "nested-jvp": nested_jvp_snap,
}


def samples_for(args: argparse.Namespace, penalty: str) -> int:
    """Samples of the method's time grid: ``--samples``, ``--exact-samples`` for ``exact``,
    ``--fd-fine-samples`` for ``fd-fine``."""
    if penalty == "exact" and args.exact_samples is not None:
        return args.exact_samples
    if penalty == "fd-fine":
        return args.fd_fine_samples
    return args.samples


def grid_for(pb: dict, args: argparse.Namespace, penalty: str) -> Grid:
    return Grid(torch.linspace(0.0, pb["T"], samples_for(args, penalty), dtype=DTYPE), pb["t_way"])


def make_loss(pb: dict, args: argparse.Namespace, penalty: str) -> Callable[[Tensor], Tensor]:
    grid = grid_for(pb, args, penalty)
    pen = PENALTIES[penalty]
    robot = pb["robot"]
    chain = pb["chain"]
    limits = {
        "position": (robot.position_lower, robot.position_upper),
        "velocity": robot.velocity_limit,
    }
    # each smoothness term is measured relative to its own value at the start, so that one
    # weight means the same trade-off against the waypoint term for every method
    with torch.no_grad():
        scale = float(pen(pb, BSpline(pb["full"](pb["free0"]), DEGREE, pb["T"]), grid)[0])
    weight = args.smooth_weight / scale

    def loss(free: Tensor) -> Tensor:
        spline = BSpline(pb["full"](free), DEGREE, pb["T"])
        smooth, q, p_grid = pen(pb, spline, grid)
        if grid.way is not None and p_grid is not None:
            p = p_grid[grid.way]
        else:
            p = chain.forward_kinematics(spline(pb["t_way"]))[:, :3, 3]
        err2 = (p - pb["p_way"]).pow(2).sum()
        # joint speed and position limits (datasheet), on the method's own grid samples
        hinges = losses.joint_limit_penalty(q, **limits)
        return err2 / args.sigma**2 + weight * smooth + args.limit_weight * hinges

    return loss


def penalty_errors(pb: dict, args: argparse.Namespace, n_ref: int = 4001) -> dict[str, float]:
    """Relative error of each Cartesian method's own snap integral on its grid, at the start.

    The reference is the exact snap integrated by Simpson's rule on an ``n_ref``-point grid
    (converged: the exact snap is exact at every sample; its Simpson error falls as dt^4).
    ``joint`` penalises a different quantity (joint-space snap) and has no entry.
    """
    spline = BSpline(pb["full"](pb["free0"]), DEGREE, pb["T"])
    fine = Grid(torch.linspace(0.0, pb["T"], n_ref, dtype=DTYPE), pb["t_way"])
    with torch.no_grad():
        ref = float(exact_snap(pb, spline, fine)[0])
        return {
            name: abs(float(PENALTIES[name](pb, spline, grid_for(pb, args, name))[0]) - ref) / ref
            for name in ("exact", "fd", "fd-fine")
        }


def clock() -> float:
    """The ms/iter timer: with one torch thread the process's CPU time (what an iteration costs,
    without the time other processes on a shared machine take; on a quiet machine it is the
    wall time), with more threads the wall time (CPU time would add the threads up)."""
    return time.process_time() if torch.get_num_threads() == 1 else time.perf_counter()


def optimise(
    pb: dict, args: argparse.Namespace, penalty: str, *, adam: int, lbfgs: int, progress
) -> tuple[Tensor, float, int]:
    """Adam then L-BFGS on the free control points. Returns (free, seconds/eval, evals)."""
    loss_fn = make_loss(pb, args, penalty)
    free = pb["free0"].clone().requires_grad_(True)
    evals = 0
    spent = 0.0
    opt = torch.optim.Adam([free], lr=args.lr)
    for _ in range(adam):
        t0 = clock()
        opt.zero_grad()
        val = loss_fn(free)
        val.backward()
        opt.step()
        spent += clock() - t0
        evals += 1
        progress.set_postfix(method=penalty, loss=f"{val.item():.3e}")
        progress.update(1)
    if lbfgs:
        lb = torch.optim.LBFGS(
            [free], lr=1.0, max_iter=lbfgs, history_size=20, line_search_fn="strong_wolfe"
        )

        def closure() -> Tensor:
            nonlocal evals, spent
            t0 = clock()
            lb.zero_grad()
            val = loss_fn(free)
            val.backward()
            spent += clock() - t0
            evals += 1
            return val

        lb.step(closure)
        progress.update(lbfgs)
    return free.detach(), spent / max(evals, 1), evals


def chain_seconds(pb: dict, grid: Grid, penalty: str, free: Tensor, repeats: int = 20) -> float:
    """Minimum time [s] of the chain call alone (forward + backward) in one ``penalty`` iteration.

    ``exact``: the order-4 hyper-state on the grid (Theorem 2 and its adjoint); ``fd``: plain FK
    on the grid; ``joint`` (or waypoints off the grid): plain FK at the waypoint times. The rest
    of ms/iter (spline, penalty, hinges, waypoint term, optimiser step) is the same kind of work
    for every method.
    """
    chain = pb["chain"]
    spline = BSpline(pb["full"](free), DEGREE, pb["T"])
    with torch.no_grad():
        if penalty == "exact":
            q = spline(grid.t4).coeffs
        elif penalty in ("fd", "fd-fine") and grid.way is not None:
            q = spline(grid.times)
        else:
            q = spline(pb["t_way"])
    leaf = q.clone().requires_grad_(True)

    def call() -> object:
        if penalty == "exact":
            s = chain.hyper_state_coeffs(leaf)
            return torch.autograd.grad(s.coeffs.sum() + s.pose.sum(), leaf)
        return torch.autograd.grad(chain.forward_kinematics(leaf).sum(), leaf)

    best = math.inf
    for _ in range(repeats + 1):  # the first call warms up
        t0 = clock()
        call()
        best = min(best, clock() - t0)
    return best


# ------------------------------------------------------------------------------ scoring
@torch.no_grad()
def true_metrics(pb: dict, free: Tensor, n_eval: int) -> dict:
    """Exact flange jerk/snap norms on a dense grid, and the waypoint error."""
    times = torch.linspace(0.0, pb["T"], n_eval, dtype=DTYPE)
    spline = BSpline(pb["full"](free), DEGREE, pb["T"])
    state = pb["chain"].hyper_state(spline.sample(times, 4))
    p = state.point(state.translation)
    jerk = p.derivative(3).norm(dim=-1)
    snap = p.derivative(4).norm(dim=-1)
    err = waypoint_error(pb, free)
    return {
        "times": times,
        "jerk": jerk,
        "snap": snap,
        "q": spline(times),
        "peak_jerk": float(jerk.max()),
        "rms_jerk": float(jerk.pow(2).mean().sqrt()),
        "peak_snap": float(snap.max()),
        "rms_snap": float(snap.pow(2).mean().sqrt()),
        "waypoint_error_mm": float(err.max()) * 1e3,
    }


def _importable(name: str) -> bool:
    try:
        importlib.import_module(name)
    except ImportError:
        return False
    return True


class _NoProgress:
    """Stands in for a tqdm bar when tqdm is not installed."""

    def __enter__(self) -> _NoProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix(self, **kw: Any) -> None:
        pass


def progress_bar(total: int, desc: str) -> Any:
    """A tqdm bar on stderr, or a silent stand-in without tqdm (the ``examples`` extra)."""
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoProgress()
    return tqdm(total=total, file=sys.stderr, desc=desc, leave=False)


def plot(results: dict, t_way: Tensor, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = {
        "start": ("0.5", "--"),
        "exact": ("C0", "-"),
        "fd": ("C3", "-."),
        "fd-fine": ("C1", (0, (3, 1, 1, 1))),
        "joint": ("C2", ":"),
    }
    fig, axs = plt.subplots(2, 1, figsize=(6.4, 4.8), sharex=True)
    for name, r in results.items():
        c, ls = styles[name]
        t = r["times"].numpy()
        axs[0].plot(t, r["jerk"].numpy(), color=c, ls=ls, label=name)
        axs[1].plot(t, r["snap"].numpy(), color=c, ls=ls, label=name)
    for ax in axs:
        for tw in t_way.tolist():
            ax.axvline(tw, color="0.85", lw=0.8, zorder=0)
    axs[0].set_ylabel("|jerk| [m/s$^3$]")
    axs[1].set_ylabel("|snap| [m/s$^4$]")
    axs[1].set_xlabel("t [s]  (grey lines: waypoint times)")
    axs[0].legend(ncol=4, fontsize=8)
    axs[0].set_title("iiwa 7 flange, exact jerk and snap (torch_hyper)", fontsize=10)
    fig.tight_layout()
    f1 = out / "ee_jerk_snap.png"
    fig.savefig(f1, dpi=80)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for k in range(7):
        ax.plot(
            results["start"]["times"], results["start"]["q"][:, k], color=f"C{k}", ls="--", lw=0.8
        )
        ax.plot(
            results["exact"]["times"], results["exact"]["q"][:, k], color=f"C{k}", label=f"q{k + 1}"
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("q [rad]")
    ax.set_title("joints: start (dashed) and exact-snap optimum (solid)", fontsize=10)
    ax.legend(ncol=7, fontsize=7)
    fig.tight_layout()
    f2 = out / "joints.png"
    fig.savefig(f2, dpi=80)
    plt.close(fig)
    return [f1.name, f2.name]


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("optimize_trajectory_out"))
    ap.add_argument("--quick", action="store_true", help="CI size (well under a minute)")
    ap.add_argument("--duration", type=float, default=6.0, help="T [s]")
    ap.add_argument("--control-points", type=int, default=None)
    ap.add_argument("--samples", type=int, default=None, help="time grid (odd, Simpson)")
    ap.add_argument(
        "--exact-samples",
        type=int,
        default=None,
        help="time grid of the exact method alone (odd; default: --samples, the shared grid)",
    )
    ap.add_argument(
        "--fd-fine-samples",
        type=int,
        default=None,
        help="time grid of the fd-fine method (odd; default: 16 (samples - 1) + 1)",
    )
    ap.add_argument("--adam", type=int, default=None, help="Adam iterations")
    ap.add_argument("--lbfgs", type=int, default=None, help="L-BFGS iterations")
    ap.add_argument("--lr", type=float, default=0.01)
    ap.add_argument("--sigma", type=float, default=1e-4, help="waypoint tolerance [m]")
    ap.add_argument(
        "--smooth-weight",
        type=float,
        default=1.0,
        help="w: weight of the snap term relative to its value at the start",
    )
    ap.add_argument("--limit-weight", type=float, default=100.0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest here)")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    quick = {"control_points": 16, "samples": 41, "adam": 40, "lbfgs": 40}
    full = {"control_points": 16, "samples": 101, "adam": 200, "lbfgs": 200}
    for k, v in (quick if args.quick else full).items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    if args.samples < 5 or args.samples % 2 == 0:
        ap.error("--samples must be odd and >= 5 (Simpson's rule, 4th differences)")
    if args.fd_fine_samples is None:
        args.fd_fine_samples = 16 * (args.samples - 1) + 1
    if args.fd_fine_samples < 5 or args.fd_fine_samples % 2 == 0:
        ap.error("--fd-fine-samples must be odd and >= 5 (Simpson's rule, 4th differences)")
    if args.exact_samples is not None and (args.exact_samples < 3 or args.exact_samples % 2 == 0):
        ap.error("--exact-samples must be odd and >= 3 (Simpson's rule)")
    if args.control_points < 2 * PINNED + 1:
        ap.error(f"--control-points must be at least {2 * PINNED + 1}")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    skipped = {"tqdm": "no progress bar", "matplotlib": "no plots"}
    missing = [m for m in skipped if not _importable(m)]
    if missing:
        print(
            f"note: {', '.join(missing)} not installed ({'; '.join(skipped[m] for m in missing)}); "
            "pip install -e '.[examples]' adds them",
            file=sys.stderr,
        )
    args.out.mkdir(parents=True, exist_ok=True)
    pb = build_problem(args)
    n_eval = 801 if not args.quick else 401
    results = {"start": true_metrics(pb, pb["free0"], n_eval)}
    timing: dict[str, tuple[float, int]] = {}
    methods = ["exact", "fd", "fd-fine", "joint"]
    total = len(methods) * (args.adam + args.lbfgs)
    with progress_bar(total, "optimising") as bar:
        for name in methods:
            free, per_eval, evals = optimise(
                pb, args, name, adam=args.adam, lbfgs=args.lbfgs, progress=bar
            )
            results[name] = true_metrics(pb, free, n_eval)
            timing[name] = (per_eval, evals)
    # nested jvp: a few Adam steps only (it is much slower); check it computes the same value
    n_jvp = 2 if args.quick else 5
    with progress_bar(n_jvp, "nested jvp") as bar:
        _, per_eval, evals = optimise(pb, args, "nested-jvp", adam=n_jvp, lbfgs=0, progress=bar)
    timing["nested-jvp"] = (per_eval, evals)
    grid = Grid(torch.linspace(0.0, pb["T"], args.samples, dtype=DTYPE), pb["t_way"])
    chain_ms = {
        name: chain_seconds(pb, grid_for(pb, args, name), name, pb["free0"]) * 1e3
        for name in methods
    }
    pen_err = penalty_errors(pb, args)
    spline0 = BSpline(pb["full"](pb["free0"]), DEGREE, pb["T"])
    v_exact = float(exact_snap(pb, spline0, grid)[0])
    v_jvp = float(nested_jvp_snap(pb, spline0, grid)[0])

    print(
        f"iiwa 7, T = {pb['T']} s, {len(Q_WAY)} waypoints, septic B-spline "
        f"({args.control_points} control points, {args.control_points - 2 * PINNED} free), "
        f"grid {args.samples}"
        + (f" (exact: {args.exact_samples})" if args.exact_samples is not None else "")
        + f", fd-fine grid {args.fd_fine_samples}, Adam {args.adam} + L-BFGS {args.lbfgs}"
    )
    print(f"nested-jvp penalty = exact penalty: {v_jvp:.10e} vs {v_exact:.10e}")
    head = (
        f"{'method':<11} {'wp err [um]':>11} {'peak jerk':>10} {'RMS jerk':>9} "
        f"{'peak snap':>10} {'RMS snap':>9} {'ms/iter':>8} {'chain ms':>8} {'pen err':>8}"
    )
    print(
        f"true flange jerk [m/s^3] and snap [m/s^4], exact (torch_hyper), {n_eval}-point grid; "
        "ms/iter = one loss + gradient evaluation (mean; CPU time with one thread); chain ms = "
        "its chain call alone, forward + backward (minimum of 20): order-4 hyper-state (exact), "
        "plain FK on the grid (fd), at the waypoints (joint); pen err = relative error of the "
        "method's own snap integral on its grid at the start (reference: exact snap, 4001 points)"
    )
    print(head)
    print("-" * len(head))
    rows = {}
    for name in ["start", "exact", "fd", "fd-fine", "joint", "nested-jvp"]:
        ms = f"{timing[name][0] * 1e3:8.1f}" if name in timing else f"{'-':>8}"
        ms += f" {chain_ms[name]:8.2f}" if name in chain_ms else f" {'-':>8}"
        ms += f" {pen_err[name]:8.2%}" if name in pen_err else f" {'-':>8}"
        if name in results:
            r = results[name]
            print(
                f"{name:<11} {r['waypoint_error_mm'] * 1e3:11.3f} {r['peak_jerk']:10.3f} "
                f"{r['rms_jerk']:9.3f} {r['peak_snap']:10.3f} {r['rms_snap']:9.3f} {ms}"
            )
            rows[name] = {
                k: r[k]
                for k in ("waypoint_error_mm", "peak_jerk", "rms_jerk", "peak_snap", "rms_snap")
            }
        else:
            print(f"{name:<11} {'(same values as exact; timing only)':>52} {ms}")
            rows[name] = {}
        if name in pen_err:
            rows[name]["penalty_rel_error"] = pen_err[name]
        if name in timing:
            rows[name]["ms_per_iter"] = timing[name][0] * 1e3
            rows[name]["evals"] = timing[name][1]
        if name in chain_ms:
            rows[name]["chain_ms"] = chain_ms[name]
    no_plots = args.no_plots or "matplotlib" in missing
    files = [] if no_plots else plot(results, pb["t_way"], args.out)
    doc = {
        "quick": args.quick,
        "samples": args.samples,
        "exact_samples": samples_for(args, "exact"),
        "fd_fine_samples": args.fd_fine_samples,
        "results": rows,
        "nested_jvp_value": v_jvp,
        "exact_value": v_exact,
        "plots": files,
    }
    (args.out / "results.json").write_text(json.dumps(doc, indent=2))
    if files:
        print("plots: " + ", ".join(str(args.out / f) for f in files))
    print("RESULT " + json.dumps(doc))
    ok = all(math.isfinite(v) for r in rows.values() for v in r.values())
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
