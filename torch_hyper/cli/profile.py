"""``torch-hyper profile``: end-effector velocity, acceleration, jerk and snap of many trajectories.

With ``--torques`` also the peak and RMS of every joint's torque and torque rate (rigid-body
inverse dynamics from the URDF's ``<inertial>`` elements, :mod:`torch_hyper.profile._torques`).

Parses the options, checks every path before any work, runs :func:`torch_hyper.profile.profile`
and writes the outputs all or nothing (layouts: :mod:`torch_hyper.profile._io` for the input,
:mod:`torch_hyper.profile._write` for the outputs). Errors in the input print one line naming
the file and the problem and exit with status 2; Ctrl-C stops within one tile, prints one line
and exits with status 130.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ._options import UsageError, int_arg

__all__ = ["add_parser", "run"]

#: default samples per tile (documented in --chunk's help)
_CHUNK_SAMPLES = 32768
#: gravity of --torques, in the URDF's base frame [m/s^2]
_GRAVITY = (0.0, 0.0, -9.81)


def add_parser(sub: Any) -> None:
    """Add the ``profile`` sub-command to argparse sub-parsers."""
    from ..robots import ROBOTS

    p = sub.add_parser(
        "profile",
        help="end-effector velocity/acceleration/jerk/snap peak and RMS of many trajectories",
        description=(
            "For every joint trajectory in --input (.npz with q (N,T,n) and dt or qd..qdddd; or "
            "CSV traj,t,q0..,[qd0..,qdd0..,qddd0..,qdddd0..]), print the peak and RMS norms of "
            "the velocity, acceleration, jerk and snap of the end link's origin (world frame, "
            "URDF units m/s^j). Sampled input is fitted by an interpolating B-spline (degree 5, "
            "not-a-knot); the derivatives are exact for the spline (or the given derivatives)."
        ),
    )
    robot = p.add_mutually_exclusive_group(required=True)
    robot.add_argument("--urdf", metavar="FILE", help="URDF of the robot (needs --end-link)")
    robot.add_argument(
        "--robot",
        choices=tuple(ROBOTS),
        help="a robot shipped with torch_hyper: "
        + "; ".join(f"{k}: {r.description}" for k, r in ROBOTS.items()),
    )
    p.add_argument("--end-link", metavar="NAME", help="end link of the serial chain (URDF link)")
    p.add_argument("--input", required=True, metavar="FILE", help="trajectories, .npz or .csv")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print JSON on stdout (default CSV)")
    out.add_argument(
        "--output", metavar="FILE", help="write to FILE (.json or .csv by suffix) instead"
    )
    p.add_argument("--plot", metavar="FILE.png", help="PNG plot of chosen trajectories' norms")
    p.add_argument(
        "--plot-index",
        type=int,
        nargs="+",
        default=None,
        metavar="I",
        help="trajectories to plot, by position in the input (0-based, negative from the end; "
        "for a CSV the order of first appearance, not its traj id; with --plot; default 0)",
    )
    p.add_argument(
        "--chunk",
        type=int_arg("chunk"),
        metavar="N",
        help=f"trajectories per chunk (default about {_CHUNK_SAMPLES} samples per chunk; long "
        "trajectories are also cut along time, so memory is bounded for any N and T)",
    )
    p.add_argument(
        "--threads", type=int_arg("threads"), default=1, metavar="N", help="worker threads"
    )
    p.add_argument(
        "--spline-degree",
        type=int,
        default=5,
        metavar="P",
        help="degree of the interpolating spline for sampled input (odd, >= 5; default 5)",
    )
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p.add_argument(
        "--torques",
        action="store_true",
        help="also the peak and RMS per joint of the torque tau [N m] and its rate dtau/dt "
        "[N m/s] (rigid-body inverse dynamics from the URDF's <inertial> elements, gravity "
        f"{_GRAVITY} m/s^2 along the base frame's z, no friction)",
    )
    prog = p.add_mutually_exclusive_group()
    prog.add_argument(
        "--progress", dest="progress", action="store_true", default=None, help="progress bar"
    )
    prog.add_argument(
        "--no-progress", dest="progress", action="store_false", help="no progress bar"
    )
    p.set_defaults(func=run)


def _load_robot(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    import torch

    from ..pk import build_serial_chain_from_urdf, screw_chain_from_pk
    from ..robots import check_urdf_tree, get_robot

    if args.robot is not None:
        entry = get_robot(args.robot)
        if args.end_link is not None:
            raise UsageError(
                f"--end-link goes with --urdf; --robot {args.robot} ends at {entry.end_link}"
            )
        chain, screw = entry.load(torch.float64)
        end = entry.end_link
        source = {"robot": args.robot}
    else:
        if args.end_link is None:
            raise UsageError("--urdf needs --end-link NAME")
        try:
            text = Path(args.urdf).read_text()
        except OSError as exc:
            raise UsageError(f"{args.urdf}: cannot read the URDF ({exc.strerror or exc})") from None
        except UnicodeDecodeError as exc:
            raise UsageError(f"{args.urdf}: cannot read the URDF ({exc})") from None
        try:
            check_urdf_tree(text)
        except ValueError as exc:
            raise UsageError(f"{args.urdf}: {exc}") from None
        try:
            chain = build_serial_chain_from_urdf(text, args.end_link, dtype=torch.float64)
            screw = screw_chain_from_pk(chain)
        except Exception as exc:  # pk's parser raises many types (XML, KeyError, ...)
            msg = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
            raise UsageError(f"{args.urdf}: cannot build a serial chain: {msg}") from None
        end = args.end_link
        source = {"urdf": str(args.urdf)}
    names = list(chain.get_joint_parameter_names())
    return screw, {**source, "end_link": end, "joints": names}


def _torque_model(args: argparse.Namespace, joints: list[str]) -> tuple[Any, dict[str, Any]]:
    """The rigid-body model of ``--torques`` (joints checked against the serial chain's)."""
    import torch

    from ..dynamics import from_urdf
    from ..robots import get_robot

    path = get_robot(args.robot).urdf if args.robot is not None else Path(args.urdf)
    label = f"--robot {args.robot}" if args.robot is not None else str(args.urdf)
    try:
        model = from_urdf(path.read_text(), dtype=getattr(torch, args.dtype), gravity=_GRAVITY)
    except ValueError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        raise UsageError(f"{label}: --torques: {msg}") from None
    if list(model.joint_names) != joints:
        off = [j for j in model.joint_names if j not in joints]
        raise UsageError(
            f"{label}: --torques needs every moving joint on the serial chain to the end link, "
            f"in order; the URDF also has {', '.join(off) or 'its joints in another order'}"
        )
    info = {"gravity": list(_GRAVITY), "friction": False, "source": "URDF <inertial> elements"}
    return model, info


def _check_paths(args: argparse.Namespace) -> None:
    """Every output path, before any work."""
    from ..profile import check_output_path

    if args.output is not None and Path(args.output).suffix.lower() not in (".json", ".csv"):
        raise UsageError(f"--output {args.output}: the file name must end in .json or .csv")
    targets = [(o, t) for o, t in (("--output", args.output), ("--plot", args.plot)) if t]
    if len(targets) == 2 and Path(args.output).resolve() == Path(args.plot).resolve():
        raise UsageError(f"--output and --plot name the same file {args.output}")
    for opt, target in targets:
        why = check_output_path(target)
        if why is not None:
            raise UsageError(f"{opt} {target}: {why}")
    if args.plot is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError("--plot needs matplotlib (pip install 'torch_hyper[plot]')") from None


def run(args: argparse.Namespace) -> int:
    """``torch-hyper profile``: see the module docstring."""
    import torch

    from .. import profile as prof

    _check_paths(args)
    screw, meta = _load_robot(args)
    metrics: tuple[Any, ...] = ()
    if args.torques:
        model, meta["torque_model"] = _torque_model(args, meta["joints"])
        metrics = prof.torque_metrics(model)
    try:
        data = prof.load_input(args.input, screw.dof)
    except prof.InputError as exc:
        raise UsageError(str(exc)) from None
    n_traj, n_t, _ = data.shape
    if data.derivs is None:
        try:
            prof.InterpolatingSpline(n_t, data.dt or 1.0, args.spline_degree)
        except ValueError as exc:
            raise UsageError(f"{args.input}: {exc}") from None
    keep: list[int] = []
    if args.plot is None and args.plot_index is not None:
        raise UsageError("--plot-index chooses what --plot draws; give --plot FILE.png too")
    if args.plot is not None:
        args.plot_index = [0] if args.plot_index is None else args.plot_index
        for i in args.plot_index:
            if not -n_traj <= i < n_traj:
                ids = "" if data.ids is None else " (--plot-index is a position, not a traj id)"
                raise UsageError(
                    f"--plot-index {i} out of range: {args.input} has {n_traj} trajectories{ids}"
                )
        keep = list(args.plot_index)
    show = sys.stderr.isatty() if args.progress is None else args.progress
    bar = None
    try:
        if show:
            try:
                from tqdm import tqdm

                bar = tqdm(total=n_traj, unit="traj", file=sys.stderr, desc="profile")
            except ImportError:  # tqdm is optional (extra "progress")
                show = False
        result = prof.profile(
            screw,
            data,
            chunk=args.chunk,
            threads=args.threads,
            spline_degree=args.spline_degree,
            dtype=getattr(torch, args.dtype),
            keep=keep,
            progress=bar.update if bar is not None else None,
            metrics=metrics,
        )
    except ValueError as exc:  # e.g. the spline solve on a degenerate grid
        raise UsageError(f"{args.input}: {str(exc).splitlines()[0]}") from None
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()  # ends its line
        elif show:
            sys.stderr.write("\n")  # interrupted while the bar was being set up
        bar = None
        raise
    finally:
        if bar is not None:
            bar.close()
    try:
        result.check_finite()
    except prof.NonFiniteResultError as exc:
        tid = "" if data.ids is None or exc.index < 0 else f" (traj id {data.ids[exc.index]})"
        raise UsageError(f"{args.input}: {exc}{tid}") from None
    meta = {"input": str(args.input), **meta, "dtype": args.dtype}
    # everything is computed and checked; render every output, then commit them together
    stdout_text = None
    with prof.Outputs() as outputs:
        if args.plot is not None:
            outputs.add(args.plot, lambda fh: prof.plot(fh, result, data, keep), binary=True)
        if args.output is not None:
            if Path(args.output).suffix.lower() == ".json":
                text = prof.json_text(result, meta, data.ids)
            else:
                text = prof.csv_text(result, meta, data.ids)
            outputs.add(args.output, lambda fh: fh.write(text), binary=False)
        elif args.json:
            stdout_text = prof.json_text(result, meta, data.ids) + "\n"
        else:
            stdout_text = prof.csv_text(result, meta, data.ids)
        outputs.commit()
    if stdout_text is not None:
        sys.stdout.write(stdout_text)
        sys.stdout.flush()
    return 0
