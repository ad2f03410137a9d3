"""What every command shares: the usage error, one-line argparse errors, option types.

The checks themselves are :mod:`torch_hyper._checks` (shared with the library); this module
only adapts them to argparse.
"""

from __future__ import annotations

import argparse
import ast
import math
import operator
from collections.abc import Callable
from typing import NoReturn

from .._checks import check_int

__all__ = [
    "EXIT_INTERRUPTED",
    "EXIT_USAGE",
    "Parser",
    "UsageError",
    "int_arg",
    "number_arg",
    "parse_number",
]

#: exit status of a usage / input error
EXIT_USAGE = 2
#: exit status after Ctrl-C (128 + SIGINT), as shells report it
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """Bad user input found after parsing; ``main`` prints it on one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr (no usage dump), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message.splitlines()[0] if message else ''}\n")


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


def number_arg(text: str) -> float:
    """An argparse ``type`` for :func:`parse_number` (one-line errors)."""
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
        try:
            return check_int(name, value, low, high)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse
