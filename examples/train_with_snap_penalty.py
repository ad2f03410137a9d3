"""Train a network that maps reaching goals to smooth iiwa 7 motions, with an exact snap penalty.

A small MLP maps a goal position (sampled in the iiwa 7's workspace) to the control points of a
septic (degree 7) clamped B-spline joint trajectory of duration T that starts at rest at a
fixed configuration ``Q_START`` (first four control points pinned: zero velocity, acceleration
and jerk at t = 0) and ends at rest (last four control points equal: the network's end
configuration). Loss per goal::

    |p(q_end) - goal|^2 / sigma^2  +  w * mean_t |d^4 p / dt^4 (t)|^2 / s0^2

``p`` the flange position (``torch_hyper.robots.iiwa7()``, metres). The snap term is exact: the
spline is evaluated on hyper time ``t + e`` (order 4, :class:`torch_hyper.trajectory.BSpline`),
the flange hyper-state comes from Theorem 2 (``ScrewChain.hyper_state_coeffs``, eq. (48)) and
:func:`torch_hyper.losses.snap_penalty` takes its snap (eq. (46)). Because the sample times are
fixed, the joint Taylor coefficients are a fixed linear map of the control points
(:meth:`BSpline.basis <torch_hyper.trajectory.Trajectory.basis>`: the spline evaluated on hyper
time for unit control points, computed once), so :func:`snap_penalty_of`
is a function of plain tensors: it runs under ``torch.compile`` and ``torch.func.vmap``.

Two networks are trained on the same goals, with ``w = 0`` and ``w > 0``; on held-out goals
the script reports reaching error and the true (exact, dense grid) peak and RMS flange snap of
both, as a table, ``results.json`` and ``snap.png`` in ``--out``.

Usage::

    python examples/train_with_snap_penalty.py --out out/            # a few minutes, 1 CPU
    python examples/train_with_snap_penalty.py --quick --out out/    # CI
    torchrun --nproc_per_node=2 examples/train_with_snap_penalty.py --ddp --out out/

``--ddp``: data parallel with ``torch.distributed`` (gloo on CPU, nccl on GPUs, one process per
GPU): every process takes an equal shard of each batch and ``DistributedDataParallel`` averages
the gradients, so training follows the single-process run on the same data up to rounding.
``--print-loss`` prints (rank 0) a JSON line with the loss on a fixed batch before and after
training, the number the DDP test compares between 1 and 2 processes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist
from torch import Tensor, nn

from torch_hyper import losses, variable
from torch_hyper.robots import iiwa7
from torch_hyper.trajectory import BSpline

DTYPE = torch.float64
DEGREE = 7  # >= 5 for a meaningful snap; 7 keeps snap continuous across knots
PINNED = 4  # equal first / last 4 control points: at rest up to jerk at both ends
Q_START = (0.0, 0.6, 0.0, -1.3, 0.0, 0.9, 0.0)
#: goals are flange positions of configurations Q_START + U(-GOAL_SPREAD, GOAL_SPREAD) [rad]
GOAL_SPREAD = 0.7
SIGMA = 0.01  # reaching tolerance [m]
SNAP_SCALE = 10.0  # s0 [m/s^4], the snap that costs as much as one sigma of reaching error


@dataclass
class Problem:
    """Everything the loss needs besides the network.

    Attributes:
        chain: :class:`torch_hyper.ScrewChain` of the robot (end link = flange).
        q_start: (n,) start configuration.
        basis: (5, S, m) derivative k of B-spline basis function i at sample s, divided by k!
            (the Taylor coefficients of the spline for unit control points).
        n_mid: free interior control points.
        duration: T [s].
        snap_weight: w.
    """

    chain: object
    q_start: Tensor
    basis: Tensor
    n_mid: int
    duration: float
    snap_weight: float

    @property
    def n_ctrl(self) -> int:
        """m: all control points."""
        return 2 * PINNED + self.n_mid

    @property
    def dof(self) -> int:
        return int(self.q_start.shape[0])


def spline_basis(n_ctrl: int, duration: float, times: Tensor) -> Tensor:
    """Taylor coefficients (orders 0..4) of each clamped B-spline basis function at ``times``.

    Args:
        n_ctrl: m control points.
        duration: T.
        times: (S,) sample times in [0, T].

    Returns:
        (5, S, m): the spline with control points ``P`` (m, n) has Taylor coefficients
        ``einsum("ksm,mn->ksn", basis, P)`` (what ``BSpline(P, ...)(t)`` computes).
    """
    spline = BSpline(torch.zeros(n_ctrl, 1, dtype=times.dtype), DEGREE, duration)
    return spline.basis(variable(times, 4))


def make_problem(
    chain: object = None,
    q_start: Tensor | None = None,
    *,
    n_mid: int = 3,
    duration: float = 2.0,
    samples: int = 25,
    snap_weight: float = 1.0,
    device: torch.device | str = "cpu",
) -> Problem:
    """The iiwa 7 problem (or any ScrewChain with its own start configuration).

    Args:
        chain: ScrewChain; default ``iiwa7().screw_chain``.
        q_start: (n,) start configuration; default :data:`Q_START`.
        n_mid: free interior control points (m = 8 + n_mid).
        duration: T [s].
        samples: S snap samples on [0, T] (uniform, both ends included).
        snap_weight: w.
        device: where the problem's tensors live (the chain follows its inputs' device).

    Returns:
        :class:`Problem`.
    """
    if chain is None:
        chain = iiwa7(DTYPE).screw_chain
    q0 = torch.tensor(Q_START, dtype=DTYPE) if q_start is None else q_start.to(DTYPE)
    if n_mid < 0 or samples < 2 or not duration > 0:
        raise ValueError("need n_mid >= 0, samples >= 2, duration > 0")
    times = torch.linspace(0.0, duration, samples, dtype=DTYPE)
    basis = spline_basis(2 * PINNED + n_mid, duration, times)
    return Problem(chain, q0.to(device), basis.to(device), n_mid, duration, snap_weight)


class GoalNet(nn.Module):
    """MLP: goal (B, 3) -> joint offsets of the free control points and the end (B, k+1, n).

    Args:
        dof: n joints.
        n_mid: free interior control points k.
        hidden: width of the two hidden layers.
    """

    def __init__(self, dof: int, n_mid: int, hidden: int = 64) -> None:
        super().__init__()
        self.dof, self.n_mid = dof, n_mid
        # explicit dtype: the initial weights (their random draws) must not depend on the
        # caller's torch.get_default_dtype(), or runs in different processes would differ
        self.net = nn.Sequential(
            nn.Linear(3, hidden, dtype=DTYPE),
            nn.Tanh(),
            nn.Linear(hidden, hidden, dtype=DTYPE),
            nn.Tanh(),
            nn.Linear(hidden, (n_mid + 1) * dof, dtype=DTYPE),
        )
        # centre and scale of the goals (about the workspace region sampled), so inputs are O(1)
        self.register_buffer("centre", torch.tensor([0.0, 0.0, 0.8], dtype=DTYPE))
        self.register_buffer("scale", torch.tensor(0.4, dtype=DTYPE))

    def forward(self, goals: Tensor) -> Tensor:
        out = self.net((goals - self.centre) / self.scale)
        return out.reshape(goals.shape[:-1] + (self.n_mid + 1, self.dof))


def control_points(offsets: Tensor, problem: Problem) -> Tensor:
    """Network output (B, k+1, n) -> control points (B, m, n), start and end pinned.

    Control points: PINNED copies of q_start, q_start + offsets[:, :k], PINNED copies of
    q_start + offsets[:, k] (the end configuration).
    """
    q0 = problem.q_start.expand(offsets.shape[:-2] + (PINNED, problem.dof))
    mid = problem.q_start + offsets[..., :-1, :]
    end = (problem.q_start + offsets[..., -1:, :]).expand(q0.shape)
    return torch.cat([q0, mid, end], -2)


def snap_penalty_of(cp: Tensor, problem: Problem) -> Tensor:
    """Mean squared exact flange snap [m^2/s^8] over the samples (and any batch axes).

    Args:
        cp: (..., m, n) control points (plain tensor).
        problem: :class:`Problem`.

    Returns:
        0-d tensor, differentiable w.r.t. ``cp``.
    """
    qc = torch.einsum("ksm,...mn->k...sn", problem.basis, cp)  # joint Taylor coefficients
    state = problem.chain.hyper_state_coeffs(qc)  # type: ignore[attr-defined]
    return losses.snap_penalty(state)


def reach_error(cp: Tensor, goals: Tensor, problem: Problem) -> Tensor:
    """(...) distance [m] of the flange at the end configuration from the goal."""
    pose = problem.chain.forward_kinematics(cp[..., -1, :])  # type: ignore[attr-defined]
    return torch.linalg.vector_norm(pose[..., :3, 3] - goals, dim=-1)


def loss_fn(model: nn.Module, goals: Tensor, problem: Problem) -> Tensor:
    """Mean over the goals of reaching loss + w * snap loss (see the module docstring).

    Args:
        model: maps goals (B, 3) to offsets (B, k+1, n) (a :class:`GoalNet`, possibly wrapped
            in DistributedDataParallel).
        goals: (B, 3) goal positions [m].
        problem: :class:`Problem`.

    Returns:
        0-d tensor; a mean over goals, so that averaging it over equal shards (DDP) gives the
        loss of the whole batch.
    """
    cp = control_points(model(goals), problem)
    reach = (reach_error(cp, goals, problem) / SIGMA).square().mean()
    if problem.snap_weight == 0.0:
        return reach
    return reach + problem.snap_weight * snap_penalty_of(cp, problem) / SNAP_SCALE**2


def sample_goals(n: int, seed: int, chain: object) -> Tensor:
    """(n, 3) reachable goals: flange positions of random configurations near Q_START."""
    g = torch.Generator().manual_seed(seed)
    q0 = torch.tensor(Q_START, dtype=DTYPE)
    q = q0 + (2 * torch.rand(n, q0.shape[0], generator=g, dtype=DTYPE) - 1) * GOAL_SPREAD
    with torch.no_grad():
        return chain.forward_kinematics(q)[:, :3, 3]  # type: ignore[attr-defined]


# ---------------------------------------------------------------------------------------------
# Training (single process or DDP)
# ---------------------------------------------------------------------------------------------


@dataclass
class Dist:
    rank: int = 0
    world: int = 1
    device: torch.device = torch.device("cpu")

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed(enabled: bool) -> Dist:
    """torch.distributed from torchrun's environment: nccl with GPUs, else gloo."""
    if not enabled:
        return Dist()
    if "RANK" not in os.environ:
        raise SystemExit("--ddp needs torchrun (RANK/WORLD_SIZE/MASTER_ADDR in the environment)")
    use_cuda = torch.cuda.is_available()
    dist.init_process_group(backend="nccl" if use_cuda else "gloo")
    device = torch.device("cpu")
    if use_cuda:
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        device = torch.device("cuda", local)
    return Dist(dist.get_rank(), dist.get_world_size(), device)


def shard(x: Tensor, d: Dist) -> Tensor:
    """This process's equal share of a batch (rows rank, rank + world, ...)."""
    if x.shape[0] % d.world:
        raise ValueError(f"batch of {x.shape[0]} does not split into {d.world} equal shards")
    return x[d.rank :: d.world]


def global_loss(model: nn.Module, goals: Tensor, problem: Problem, d: Dist) -> float:
    """Loss of the whole batch: the mean of the equal shards' losses (all-reduced)."""
    with torch.no_grad():
        value = loss_fn(model, shard(goals, d).to(d.device), problem).detach().reshape(1)
    if d.world > 1:
        dist.all_reduce(value)  # sum over ranks
        value /= d.world
    return float(value.item())


def train(
    problem: Problem, goals: Tensor, args: argparse.Namespace, d: Dist, label: str
) -> nn.Module:
    """Adam on mini-batches of ``goals``; the same batches (same seed) on every rank."""
    torch.manual_seed(args.seed)  # identical initial weights everywhere (DDP also broadcasts)
    core = GoalNet(problem.dof, problem.n_mid, args.hidden).to(device=d.device, dtype=DTYPE)
    model: nn.Module = core
    if d.world > 1:
        model = nn.parallel.DistributedDataParallel(core)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, args.steps))
    g = torch.Generator().manual_seed(args.seed + 1)
    t0 = time.perf_counter()
    for step in range(args.steps):
        idx = torch.randperm(goals.shape[0], generator=g)[: args.batch]
        batch = shard(goals[idx], d).to(d.device)
        opt.zero_grad(set_to_none=True)
        loss = loss_fn(model, batch, problem)
        loss.backward()
        opt.step()
        sched.step()
        if d.main and not args.print_loss and (step % max(1, args.steps // 5) == 0):
            print(
                f"[{label}] step {step:4d}/{args.steps}  loss {loss.item():.4g}  "
                f"({time.perf_counter() - t0:.1f} s)",
                file=sys.stderr,
            )
    return core


def evaluate(core: nn.Module, goals: Tensor, problem: Problem, samples: int) -> dict:
    """Reaching error and true peak / RMS flange snap on a dense grid, per held-out goal."""
    dense = make_problem(
        problem.chain, problem.q_start, n_mid=problem.n_mid, duration=problem.duration,
        samples=samples, device=problem.q_start.device,
    )  # fmt: skip
    with torch.no_grad():
        cp = control_points(core(goals), problem)
        err = reach_error(cp, goals, problem)
        qc = torch.einsum("ksm,bmn->kbsn", dense.basis, cp)
        state = problem.chain.hyper_state_coeffs(qc)  # type: ignore[attr-defined]
        snap = torch.linalg.vector_norm(state.point(state.translation).derivative(4), dim=-1)
    return {
        "reach_error_mm": (err * 1e3).tolist(),
        "peak_snap": snap.amax(-1).tolist(),
        "rms_snap": snap.square().mean(-1).sqrt().tolist(),
        "snap_curves": snap[:3].tolist(),
        "times": torch.linspace(0, problem.duration, samples, dtype=DTYPE).tolist(),
    }


def summarise(name: str, w: float, ev: dict) -> dict:
    err = torch.tensor(ev["reach_error_mm"], dtype=DTYPE)
    peak = torch.tensor(ev["peak_snap"], dtype=DTYPE)
    rms = torch.tensor(ev["rms_snap"], dtype=DTYPE)
    return {
        "model": name,
        "snap_weight": w,
        "reach_mean_mm": float(err.mean()),
        "reach_max_mm": float(err.max()),
        "peak_snap_mean": float(peak.mean()),
        "peak_snap_max": float(peak.max()),
        "rms_snap_mean": float(rms.mean()),
    }


def format_table(rows: list[dict]) -> str:
    head = (
        f"{'model':<14} {'w':>6} {'reach mean':>11} {'reach max':>10} "
        f"{'peak snap':>10} {'peak snap':>10} {'RMS snap':>9}"
    )
    unit = f"{'':<14} {'':>6} {'[mm]':>11} {'[mm]':>10} {'mean':>10} {'max':>10} {'mean':>9}"
    lines = [head, unit + "   (snap in m/s^4)"]
    for r in rows:
        lines.append(
            f"{r['model']:<14} {r['snap_weight']:>6g} {r['reach_mean_mm']:>11.2f} "
            f"{r['reach_max_mm']:>10.2f} {r['peak_snap_mean']:>10.2f} "
            f"{r['peak_snap_max']:>10.2f} {r['rms_snap_mean']:>9.2f}"
        )
    return "\n".join(lines)


def plot(path: Path, evals: dict[str, dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4))
    top = max(max(ev["peak_snap"]) for ev in evals.values())
    bins = torch.linspace(0.0, top * 1.02, 41).tolist()  # shared bins: comparable bars
    for (name, ev), color in zip(evals.items(), ("tab:red", "tab:blue")):
        for k, curve in enumerate(ev["snap_curves"]):
            a0.plot(ev["times"], curve, color=color, alpha=0.8, label=name if k == 0 else None)
        a1.hist(ev["peak_snap"], bins=bins, alpha=0.6, color=color, label=name)
    a0.set_xlabel("t [s]")
    a0.set_ylabel("|flange snap| [m/s^4]")
    a0.set_title("three held-out goals")
    a0.legend()
    a1.set_xlabel("peak |snap| [m/s^4]")
    a1.set_ylabel("held-out goals")
    a1.set_title("peak snap over held-out goals")
    a1.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("train_with_snap_penalty_out"))
    ap.add_argument("--quick", action="store_true", help="CI size (seconds)")
    ap.add_argument("--ddp", action="store_true", help="data parallel under torchrun")
    ap.add_argument(
        "--print-loss",
        action="store_true",
        help="train the penalised model only; print the loss on a fixed batch before/after",
    )
    ap.add_argument("--steps", type=int, default=None, help="Adam steps per model")
    ap.add_argument("--batch", type=int, default=None, help="goals per step (all ranks)")
    ap.add_argument("--train-goals", type=int, default=None)
    ap.add_argument("--test-goals", type=int, default=None)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--snap-weight", type=float, default=1.0, help="w of the penalised model")
    ap.add_argument("--samples", type=int, default=None, help="snap samples in the loss")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads per process (default 1: the ops are small, and spare "
        "cores are better used by DDP processes)",
    )
    args = ap.parse_args(argv)
    quick = {"steps": 15, "batch": 8, "train_goals": 32, "test_goals": 16, "samples": 9}
    full = {"steps": 1000, "batch": 32, "train_goals": 1024, "test_goals": 128, "samples": 17}
    for key, value in (quick if args.quick else full).items():
        if getattr(args, key) is None:
            setattr(args, key, value)
    return args


def main(argv: list[str] | None = None) -> dict:
    """Run the example; returns the results dict (also written to ``--out/results.json``)."""
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    d = init_distributed(args.ddp)
    try:
        return _run(args, d)
    finally:
        if args.ddp:
            dist.barrier()  # rank 0 evaluates and writes while the others wait
            dist.destroy_process_group()


def _run(args: argparse.Namespace, d: Dist) -> dict:
    problem = make_problem(samples=args.samples, snap_weight=args.snap_weight, device=d.device)
    chain = problem.chain
    train_goals = sample_goals(args.train_goals, args.seed + 10, chain)
    test_goals = sample_goals(args.test_goals, args.seed + 20, chain)
    fixed = train_goals[: args.batch]
    if args.print_loss:
        torch.manual_seed(args.seed)
        init = GoalNet(problem.dof, problem.n_mid, args.hidden).to(d.device)
        before = global_loss(init, fixed, problem, d)
        core = train(problem, train_goals, args, d, "penalised")
        after = global_loss(core, fixed, problem, d)
        doc = {"loss_before": before, "loss_after": after, "world_size": d.world}
        if d.main:
            print(json.dumps(doc))
        return doc
    evals, rows = {}, []
    t0 = time.perf_counter()
    for name, w in (("reach only", 0.0), ("snap penalty", args.snap_weight)):
        pb = make_problem(samples=args.samples, snap_weight=w, device=d.device)
        core = train(pb, train_goals, args, d, name)
        if d.main:
            evals[name] = evaluate(core, test_goals.to(d.device), pb, 201)
            rows.append(summarise(name, w, evals[name]))
    result = {"rows": rows, "seconds": time.perf_counter() - t0, "world_size": d.world}
    if d.main:
        args.out.mkdir(parents=True, exist_ok=True)
        table = format_table(rows)
        print(f"held-out goals: {args.test_goals}, training: {args.steps} Adam steps x "
              f"{args.batch} goals, {d.world} process(es), {result['seconds']:.1f} s")  # fmt: skip
        print(table)
        (args.out / "results.json").write_text(json.dumps(result, indent=1))
        try:
            plot(args.out / "snap.png", evals)
        except ImportError:
            print("(matplotlib not installed: no plot)", file=sys.stderr)
        print("RESULT " + json.dumps(result))
    return result


if __name__ == "__main__":
    main()
    sys.exit(0)
