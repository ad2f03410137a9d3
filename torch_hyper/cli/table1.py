"""``torch-hyper table1``: print the paper's Table I (computation: :mod:`torch_hyper.table1`)."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from ._options import UsageError, int_arg, number_arg

__all__ = ["add_parser", "run"]

_order_arg = int_arg("order", 1, 64)


def add_parser(sub: Any) -> None:
    """Add the ``table1`` sub-command to argparse sub-parsers."""
    p = sub.add_parser(
        "table1",
        help="reproduce Table I of the paper (end-effector hyper-state at t = 0.7 pi)",
        description=(
            "Print the end-effector invariants Phi_j [1/s^j] and a_j [mm/s^j] of the paper's "
            "7-joint example for q_k(t) = delta_k sin t cos t, beside the values printed in "
            "Table I and the differences. Geometry: torch_hyper.robots.table1_chain() (its "
            "docstring says how it differs from the iiwa 7 R800)."
        ),
    )
    p.add_argument(
        "--t",
        type=number_arg,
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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``torch-hyper table1``: print Table I (or JSON)."""
    from ..table1 import format_table1, paper_values_at, table1_doc, table1_values

    values = table1_values(args.t, args.order, args.dtype)
    if args.json:
        try:
            text = json.dumps(table1_doc(args.t, args.order, values), indent=1, allow_nan=False)
        except ValueError:
            raise UsageError(
                f"order {args.order} in {args.dtype}: a value is not finite (overflow)"
            ) from None
        print(text)
        return 0
    print(format_table1(values, paper_values_at(args.t), args.t, args.order, args.dtype))
    return 0
