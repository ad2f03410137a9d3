"""The ``torch-hyper`` program: the top-level parser, the commands, error and Ctrl-C handling."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from . import profile as _profile
from . import table1 as _table1
from ._options import EXIT_INTERRUPTED, EXIT_USAGE, Parser, UsageError

__all__ = ["build_parser", "command", "main"]

_Registrar = Callable[[Any], None]
#: ``add_parser(subparsers)`` of every command, in help order
_COMMANDS: list[_Registrar] = [_table1.add_parser, _profile.add_parser]


def command(fn: _Registrar) -> _Registrar:
    """Register a further sub-command: ``fn(subparsers)`` adds a parser and
    ``set_defaults(func=run)``, ``run(args) -> exit status``."""
    _COMMANDS.append(fn)
    return fn


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered sub-command."""
    parser = Parser(
        prog="torch-hyper",
        description="Exact higher-order robot kinematics with nilpotent hypercomplex tensors.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for register in _COMMANDS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``torch-hyper`` console script.

    Args:
        argv: arguments without the program name (default ``sys.argv[1:]``).

    Returns:
        Exit status (0 success, 2 bad usage or input, 130 interrupted by Ctrl-C).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"{parser.prog} {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{parser.prog} {args.command}: interrupted; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `torch-hyper table1 | head`
        return 0
