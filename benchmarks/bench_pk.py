"""Every frame of a pk chain at order 4: the tree kernel vs the lift route, nested jvp, screws.

For B time samples of a smooth joint trajectory (float64, CPU, 1 thread by default) and two
robots, the iiwa 7 (``torch_hyper.robots.iiwa7()``, 9 frames, 7 joints) and a branched URDF tree
(``torch_hyper.robots._generate.branched_tree_urdf``: 29 frames, 24 moving joints, branches at
the base and mid-arm, revolute/continuous/prismatic/fixed), it times

  tree all / tree end: ``torch_hyper.pk.forward_kinematics`` (the frame-tree kernel), all frames
      and the end frame only;
  tree f+b: the same, all frames, forward plus backward of a scalar of all coefficients (the
      backward reads the frames' results, which hold every parent frame: no rerun);
  snap f+b: the same with a per-sample loss, the squared snap coefficient of every frame's
      origin (the cotangents differ per sample and are full-size tensors from autograd);
  dense f+b: the kernel alone under dense cotangents: forward, then backward of every frame's
      coefficients with fixed random cotangents of their full size (no loss ops, no indexing);
  penalty f+b: ``losses.snap_penalty`` of the frames' dict (every frame origin's snap, mean over
      samples, summed; one node for all frames), forward plus backward;
  states fwd / states f+b: ``torch_hyper.pk.hyper_states`` (every frame's hyper-state,
      ``h = g~ g^-1``) alone, and with ``losses.snap_penalty`` of the states' dict, forward plus
      backward: what a user who penalises the motion of every link pays; its ratio is to its
      own forward (states fwd), the others' to the tree's;
  end f+b: the same for the end frame alone (B >= 1024: the serial screw kernel of its path,
      ``torch_hyper.pk._bridge._one_frame``; fewer samples: the tree kernel, whose backward
      reruns the forward of the frame's subtree, its parent frames not being among the results);
  lift all: ``forward_kinematics(..., method="lift")``, pk's own FK on HyperTensors;
  jvp all: nested ``torch.func.jvp`` (4 levels) through pk's real FK, all frames;
  screw end: ``ScrewChain.hyper_state`` (Theorem 2, serial kernel) of the end frame (iiwa 7) or
      of the tree's longest serial path; tree path: the tree kernel on that serial path;
  serial, same joints: the tree kernel, all frames, on a serial chain of as many moving joints
      as the tree (``serial_chain_urdf``): "all/serial" near 1 says a tree costs what its joints
      cost in a chain, with nothing for its branches.

Targets (issue 10): tree all within 2x of screw end (iiwa 7), the tree's all frames within 3x
of its longest path, f+b within 3x of forward (all frames and the end frame). Times are the
minimum of interleaved repeats (the kernel with its baselines; lift and jvp, much slower, in
rounds of their own), taken over ``--passes`` sweeps of every robot and size (3 by default), so
that one slow phase of a shared machine cannot cover every repeat of a row.

Usage: python benchmarks/bench_pk.py [--sizes 1 101 10000] [--threads 1] [--quick] [--passes 3]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import torch
from _common import describe, fmt_time, interleaved_min, set_threads, table, write_results

from torch_hyper.robots._generate import branched_tree_urdf, serial_chain_urdf

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch_hyper.pk as thpk  # noqa: E402
from torch_hyper import HyperTensor, losses  # noqa: E402
from torch_hyper.baselines import nested_jvp_derivatives  # noqa: E402
from torch_hyper.robots import iiwa7  # noqa: E402

ORDER = 4


def _traj(n: int):  # noqa: ANN202
    amp = torch.linspace(0.4, 1.1, n, dtype=torch.float64)
    om = torch.linspace(0.7, 1.9, n, dtype=torch.float64)

    def q(t: torch.Tensor) -> torch.Tensor:
        return amp * torch.sin(om * t.unsqueeze(-1) + 0.3)

    def coeffs(t: torch.Tensor) -> torch.Tensor:
        out = []
        for j in range(ORDER + 1):
            s = torch.sin(om * t.unsqueeze(-1) + 0.3 + j * math.pi / 2)
            out.append(amp * om**j * s / math.factorial(j))
        return torch.stack(out)

    return q, coeffs


def _longest_path(chain) -> str:  # noqa: ANN001
    depth = {n: len(chain.parents_indices[i]) for n, i in chain.frame_to_idx.items()}
    return max(depth, key=lambda n: (depth[n], n))


def robots() -> dict[str, tuple[object, object, str, object]]:
    """name -> (pk chain, serial screw chain of the end / longest path, end frame name, a
    serial chain of as many moving joints as the tree or None)."""
    r = iiwa7()
    tree = thpk.build_chain_from_urdf(branched_tree_urdf(0))
    end = _longest_path(tree)
    path = thpk.serial_chain(tree, end)
    serial = thpk.build_chain_from_urdf(serial_chain_urdf(tree.n_joints))
    return {
        "iiwa7": (r.chain, r.screw_chain, "iiwa_link_ee", None),
        "tree29": (tree, (thpk.screw_chain_from_pk(path), path), end, serial),
    }


class Case:
    """One robot at B samples: the kernel with its baselines (``fns``, the ratios' operands),
    the slow references (``refs``: lift, nested jvp) and the accuracy check (:meth:`error`)."""

    def __init__(self, name: str, chain, screw, end: str, serial, b: int) -> None:  # noqa: ANN001
        self.name, self.chain, self.b = name, chain, b
        self.fns, self.refs, self._check = _candidates(chain, screw, end, serial, b)

    def error(self) -> str:
        return self._check()


def _candidates(chain, screw, end: str, serial, b: int):  # noqa: ANN001, ANN202
    qf, cf = _traj(chain.n_joints)
    t = torch.linspace(0.0, 2 * math.pi, b, dtype=torch.float64)
    qc = cf(t)
    q = HyperTensor.from_coeffs(qc)
    path = None
    if isinstance(screw, tuple):
        screw, path = screw
        idx = [chain.get_joint_parameter_names().index(n) for n in path.get_joint_parameter_names()]
        qs = HyperTensor.from_coeffs(qc[..., idx])
    else:
        qs = q
    qg = qc.clone().requires_grad_(True)

    def fb() -> None:
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qg))
        total = sum(v.coeffs.sum() for v in out.values())
        total.backward()  # type: ignore[union-attr]

    def snap_fb() -> None:
        # a per-sample loss (every frame origin's squared snap coefficient): dense cotangents,
        # as any real penalty gives; autograd's select backward writes them as full-size zeros
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qg))
        total = sum(v.coeffs[ORDER, :, :3, 3].square().sum() for v in out.values())
        total.backward()  # type: ignore[union-attr]

    # fixed dense cotangents of every frame's full size: the kernel without any loss ops
    cots = [torch.randn_like(v.coeffs) for v in thpk.forward_kinematics(chain, q).values()]

    def dense_fb() -> None:
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qg))
        torch.autograd.backward([v.coeffs for v in out.values()], cots)

    def penalty_fb() -> None:
        # the snap penalty of every frame's origin, all frames in one call (one node)
        losses.snap_penalty(thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qg))).backward()

    def states_fb() -> None:
        losses.snap_penalty(thpk.hyper_states(chain, HyperTensor.from_coeffs(qg))).backward()

    def end_fb() -> None:
        out = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(qg), frames=[end])
        out[end].coeffs.sum().backward()  # type: ignore[union-attr]

    fns = {
        "tree_all": lambda: thpk.forward_kinematics(chain, q),
        "tree_end": lambda: thpk.forward_kinematics(chain, q, frames=[end]),
        "states_fwd": lambda: thpk.hyper_states(chain, q),
        "screw_end": lambda: screw.hyper_state(qs),
        "tree_fb": fb,
        "snap_fb": snap_fb,
        "dense_fb": dense_fb,
        "penalty_fb": penalty_fb,
        "states_fb": states_fb,
        "end_fb": end_fb,
    }
    if path is not None:
        fns["tree_path"] = lambda: thpk.forward_kinematics(path, qs)
    if serial is not None:
        # the same kernel on a serial chain of as many moving joints: its cost per joint
        qn = HyperTensor.from_coeffs(_traj(serial.n_joints)[1](t))
        fns["tree_serial"] = lambda: thpk.forward_kinematics(serial, qn)
    refs = {
        "lift_all": lambda: thpk.forward_kinematics(chain, q, method="lift"),
        "jvp_all": lambda: nested_jvp_derivatives(
            lambda s: chain.forward_kinematics_tensor(qf(s), analytical_grad=False), t, ORDER
        ),
    }

    def check() -> str:
        # accuracy: tree vs nested jvp (all frames, orders 0..4), relative to max(1, |ref|)
        got = thpk.forward_kinematics(chain, q)
        ref = nested_jvp_derivatives(
            lambda s: chain.forward_kinematics_tensor(qf(s), analytical_grad=False), t, ORDER
        )
        err = 0.0
        for k, v in got.items():
            i = chain.frame_to_idx[k]
            for j in range(ORDER + 1):
                scale = max(1.0, float(ref[j][i].abs().max()))
                err = max(err, float((v.derivative(j) - ref[j][i]).abs().max()) / scale)
        return f"{err:.1e}"

    return fns, refs, check


def measure(cases: list[Case], passes: int, quick: bool) -> list[dict]:
    """Every case's row: the minimum of each candidate over ``passes`` sweeps of all cases.

    In each sweep a case's candidates are interleaved among themselves for a share of the
    rounds. A slow phase of the shared machine (tens of seconds) can cover the whole time one
    case takes, and it slows short and long calls differently; spread over several sweeps, each
    case's minimum has several phases to find a calm stretch. The slow references (lift, nested
    jvp) run in the first sweep alone.
    """
    best: list[dict[str, float]] = [{} for _ in cases]
    for p in range(passes):
        for c, got in zip(cases, best):
            small = c.b <= 101
            rounds = -(-(60 if small else 12) // passes)
            times = interleaved_min(c.fns, rounds=max(rounds, 4), budget_s=40.0 / passes)
            if p == 0 and (not quick or small):
                times.update(interleaved_min(c.refs, rounds=10 if small else 2, budget_s=30.0))
            for k, v in times.items():
                got[k] = min(v, got.get(k, v))
            print(f"pass {p + 1}/{passes}: {c.name} B={c.b}", flush=True)
    return [_row(c, got) for c, got in zip(cases, best)]


def _row(c: Case, best: dict[str, float]) -> dict:
    row: dict = {"robot": c.name, "B": c.b, "frames": c.chain._num_frames}
    for k, v in best.items():
        row[k] = fmt_time(v)
        row[k + "_s"] = v
    row["all/screw"] = f"{best['tree_all'] / best['screw_end']:.2f}"
    if "tree_path" in best:
        row["all/path"] = f"{best['tree_all'] / best['tree_path']:.2f}"
    if "tree_serial" in best:
        row["all/serial"] = f"{best['tree_all'] / best['tree_serial']:.2f}"
    row["fb/fwd"] = f"{best['tree_fb'] / best['tree_all']:.2f}"
    row["snap fb/fwd"] = f"{best['snap_fb'] / best['tree_all']:.2f}"
    row["dense fb/fwd"] = f"{best['dense_fb'] / best['tree_all']:.2f}"
    row["penalty fb/fwd"] = f"{best['penalty_fb'] / best['tree_all']:.2f}"
    # the states route against its own forward (the tree kernel, then h of every frame)
    row["states fb/fwd"] = f"{best['states_fb'] / best['states_fwd']:.2f}"
    row["end fb/fwd"] = f"{best['end_fb'] / best['tree_end']:.2f}"
    if "lift_all" in best:
        row["lift/tree"] = f"{best['lift_all'] / best['tree_all']:.1f}"
        row["jvp/tree"] = f"{best['jvp_all'] / best['tree_all']:.1f}"
    if c.b <= 101:
        row["err vs jvp"] = c.error()
    return row


COLUMNS = [
    ("robot", "robot"),
    ("B", "B"),
    ("tree all", "tree_all"),
    ("tree end", "tree_end"),
    ("screw end/path", "screw_end"),
    ("tree on path", "tree_path"),
    ("serial, same joints", "tree_serial"),
    ("states fwd", "states_fwd"),
    ("tree f+b", "tree_fb"),
    ("snap f+b", "snap_fb"),
    ("dense f+b", "dense_fb"),
    ("penalty f+b", "penalty_fb"),
    ("states f+b", "states_fb"),
    ("end f+b", "end_fb"),
    ("lift all", "lift_all"),
    ("jvp all", "jvp_all"),
    ("all/screw", "all/screw"),
    ("all/path", "all/path"),
    ("all/serial", "all/serial"),
    ("f+b/fwd", "fb/fwd"),
    ("snap f+b/fwd", "snap fb/fwd"),
    ("dense f+b/fwd", "dense fb/fwd"),
    ("penalty f+b/fwd", "penalty fb/fwd"),
    ("states f+b/fwd", "states fb/fwd"),
    ("end f+b/fwd", "end fb/fwd"),
    ("lift/tree", "lift/tree"),
    ("jvp/tree", "jvp/tree"),
    ("err vs jvp", "err vs jvp"),
]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 101, 10_000])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="skip lift and jvp at B > 101")
    ap.add_argument(
        "--passes", type=int, default=3, help="sweeps of all cases; each time is their minimum"
    )
    args = ap.parse_args()
    set_threads(args.threads)
    print("bench_pk: all frames at order 4, float64, CPU")
    print(describe())
    cases = [Case(name, *r, b) for name, r in robots().items() for b in args.sizes]
    rows = measure(cases, args.passes, args.quick)
    for row in rows:
        print(
            f"{row['robot']} B={row['B']}: "
            + ", ".join(f"{h}={row[k]}" for h, k in COLUMNS[2:] if k in row)
        )
    md = table(rows, COLUMNS)
    print()
    print(md)
    command = "python benchmarks/bench_pk.py " + " ".join(
        ["--sizes", *map(str, args.sizes), "--threads", str(args.threads)]
        + ["--passes", str(args.passes)]
        + (["--quick"] if args.quick else [])
    )
    path = write_results("bench_pk", rows, markdown=md, command=command)
    print(f"\nwritten {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
