"""Command line: ``torch-hyper <command> ...`` (also ``python -m torch_hyper``).

Commands register themselves with :func:`command`: a function that receives the argparse
sub-parsers object, adds its parser and sets ``func`` (called with the parsed namespace, returns
the exit code). To add a command, write such a function in this module (or import a module that
does before :func:`main` runs) and decorate it::

    @command
    def _profile(sub):
        p = sub.add_parser("profile", help="...")
        p.add_argument(...)
        p.set_defaults(func=run_profile)

Errors in user input print one line ``torch-hyper <cmd>: error: ...`` to stderr and exit with
status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import operator
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

__all__ = ["main", "command", "build_parser", "parse_number", "int_arg", "UsageError"]

_Registrar = Callable[[Any], None]
_COMMANDS: list[_Registrar] = []


class UsageError(Exception):
    """Bad user input found after parsing; :func:`main` prints it on one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr (no usage dump), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message.splitlines()[0] if message else ''}\n")


def command(fn: _Registrar) -> _Registrar:
    """Register a sub-command: ``fn(subparsers)`` adds a parser and ``set_defaults(func=...)``."""
    _COMMANDS.append(fn)
    return fn


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered sub-command."""
    parser = _Parser(
        prog="torch-hyper",
        description="Exact higher-order robot kinematics with nilpotent hypercomplex tensors.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for register in _COMMANDS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``torch-hyper`` console script.

    Args:
        argv: arguments without the program name (default ``sys.argv[1:]``).

    Returns:
        Exit status (0 success, 2 bad usage).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"{parser.prog} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `torch-hyper table1 | head`
        return 0


# ----------------------------------------------------------------------------- number parsing

_BINOPS: dict[type, Callable[[float, float], float]] = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_UNARY: dict[type, Callable[[float], float]] = {ast.UAdd: operator.pos, ast.USub: operator.neg}
_NAMES = {"pi": math.pi, "e": math.e, "tau": math.tau}


def parse_number(text: str) -> float:
    """Evaluate a small arithmetic expression safely: ``"0.7*pi"``, ``"2*pi/3"``, ``"1e-3"``.

    Only numbers, the names ``pi``, ``e`` and ``tau``, ``+ - * / **`` and parentheses are
    accepted; the text is parsed with :mod:`ast` and walked, never evaluated as Python. All
    arithmetic is in floats, so ``10**10**10`` overflows instead of building a huge integer.

    Raises:
        ValueError: anything else, or a non-finite result.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError("empty expression")
    if len(text) > 200:
        raise ValueError("expression too long")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError:
        raise ValueError(f"not a number or arithmetic expression: {text!r}") from None

    def walk(node: ast.AST) -> float:
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ValueError(f"not a number: {node.value!r}")
            return float(node.value)
        if isinstance(node, ast.Name) and node.id in _NAMES:
            return _NAMES[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            return _BINOPS[type(node.op)](walk(node.left), walk(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
            return _UNARY[type(node.op)](walk(node.operand))
        raise ValueError(f"not allowed in a number expression: {ast.unparse(node)!r}")

    try:
        value = walk(tree)
    except (ZeroDivisionError, OverflowError) as exc:
        raise ValueError(f"cannot evaluate {text!r}: {exc}") from None
    if isinstance(value, complex) or not math.isfinite(value):
        raise ValueError(f"{text!r} is not a finite real number")
    return float(value)


def _number_arg(text: str) -> float:
    try:
        return parse_number(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def int_arg(name: str, low: int = 1, high: int | None = None) -> Callable[[str], int]:
    """An argparse ``type`` for an integer option in ``[low, high]`` (one-line errors)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{name} must be >= {low}, got {value}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{name} must be <= {high}, got {value}")
        return value

    return parse


_order_arg = int_arg("order", 1, 64)


# ----------------------------------------------------------------------------------- table1


@command
def _table1_parser(sub: Any) -> None:
    p = sub.add_parser(
        "table1",
        help="reproduce Table I of the paper (end-effector hyper-state at t = 0.7 pi)",
        description=(
            "Print the end-effector invariants Phi_j [1/s^j] and a_j [mm/s^j] of the paper's "
            "7-joint example for q_k(t) = delta_k sin t cos t, beside the values printed in "
            "Table I and the differences. Geometry: torch_hyper.robots.iiwa7_paper() "
            "(reproduces Table I; not the iiwa 7 R800 datasheet geometry)."
        ),
    )
    p.add_argument(
        "--t",
        type=_number_arg,
        default=0.7 * math.pi,
        metavar="T",
        help="time in seconds; a number or an expression such as 0.7*pi (default 0.7*pi)",
    )
    p.add_argument(
        "--order", type=_order_arg, default=4, metavar="K", help="highest order j (default 4)"
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument(
        "--dtype",
        choices=("float32", "float64"),
        default="float64",
        help="computation dtype (default float64)",
    )
    p.set_defaults(func=run_table1)


def table1_values(t: float, order: int, dtype: str = "float64") -> dict[int, dict[str, Any]]:
    """Phi_j and a_j of the paper's example as nested lists (table units), j = 1..order."""
    import torch

    from .robots._paper import paper_hyper_state

    state = paper_hyper_state(t, order, getattr(torch, dtype))
    out: dict[int, dict[str, Any]] = {}
    for j in range(1, order + 1):
        out[j] = {
            "Phi": state.phi(j).to(torch.float64).tolist(),
            "a": state.a(j).to(torch.float64).tolist(),
        }
    return out


def run_table1(args: argparse.Namespace) -> int:
    """``torch-hyper table1``: print Table I (or JSON)."""
    from .robots._paper import PAPER_T, TABLE1

    values = table1_values(args.t, args.order, args.dtype)
    if args.json:
        doc = {
            "t": args.t,
            "order": args.order,
            "orders": {str(j): v for j, v in values.items()},
        }
        print(json.dumps(doc, indent=1))
        return 0
    at_paper_t = abs(args.t - PAPER_T) <= 1e-12 * PAPER_T
    paper = TABLE1 if at_paper_t else {}
    print(_format_table1(values, paper, args.t, args.order, args.dtype))
    return 0


def _fmt_row(values: Sequence[float], fmt: str) -> str:
    return "[" + " ".join(format(v, fmt) for v in values) + " ]"


def _format_table1(
    values: dict[int, dict[str, Any]],
    paper: dict[int, Any],
    t: float,
    order: int,
    dtype: str,
) -> str:
    lines = [
        f"TABLE I. End-effector hyper-state coefficients at t = {t:.6f} s "
        f"({t / math.pi:.6g} pi), order {order}, {dtype}",
        "chain: torch_hyper.robots.iiwa7_paper() (reproduces Table I; NOT the iiwa 7 R800 "
        "datasheet geometry)",
        "trajectory: q_k(t) = delta_k sin t cos t, "
        "delta = [pi/6, pi/4, pi, pi, pi/3, pi/3, -pi/3] rad",
        "columns: computed | paper (as printed) | diff = computed - paper",
        "",
    ]
    phi_w = 3 * 12 + 2
    header = f"{'j':>2}  {'Phi_j [1/s^j]':<{phi_w}}  {'a_j [mm/s^j]':<16}"
    if paper:
        header += (
            f"  {'Phi_j paper':<{phi_w}}  {'a_j paper':<16}  {'Phi_j diff':<{3 * 9 + 2}}  a_j diff"
        )
    lines.append(header.rstrip())
    worst_phi = 0.0
    worst_a_ok = True
    compared = 0
    for j in range(1, order + 1):
        phi = values[j]["Phi"]
        a = values[j]["a"]
        for r in range(3):
            left = f"{j if r == 0 else '':>2}  {_fmt_row(phi[r], '11.4f'):<{phi_w}}  "
            left += f"{_fmt_row([a[r]], '14.4f'):<16}"
            if j in paper:
                p_phi, p_a = paper[j]
                d_phi = [phi[r][c] - p_phi[r][c] for c in range(3)]
                d_a = a[r] - p_a[r]
                worst_phi = max(worst_phi, max(abs(d) for d in d_phi))
                worst_a_ok = worst_a_ok and abs(d_a) <= max(3e-4, 2e-7 * abs(p_a[r]))
                compared += 1
                left += f"  {_fmt_row(p_phi[r], '11.4f'):<{phi_w}}  "
                left += f"{_fmt_row([p_a[r]], '14.4f'):<16}"
                left += f"  {_fmt_row(d_phi, '8.1e'):<{3 * 9 + 2}}  {d_a:9.1e}"
            lines.append(left.rstrip())
        lines.append("")
    if compared:
        ok = worst_phi <= 5e-5 and worst_a_ok
        lines.append(
            f"max |Phi diff| = {worst_phi:.2e} (rounding 5e-5); a_j within max(3e-4, 2e-7|a|): "
            f"{'yes' if worst_a_ok else 'no'}; all printed entries reproduced: "
            f"{'yes' if ok else 'no'}"
        )
    elif paper == {}:
        lines.append("(the paper prints values only at t = 0.7*pi; no comparison columns)")
    return "\n".join(lines).rstrip()


# ---------------------------------------------------------------------------------- profile


@command
def _profile_parser(sub: Any) -> None:
    # the implementation (and its torch/numpy imports) lives in _profile.py
    from ._profile import add_parser

    add_parser(sub)
