"""Argument checks shared by the library and the command line (one place, one wording).

Every check raises a real exception (``ValueError`` / ``TypeError``, never ``assert``) whose
message names the argument; the command line turns them into one-line usage errors.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TypeVar

__all__ = ["check_choice", "check_dims", "check_int", "check_positive_int"]

_T = TypeVar("_T")


def check_int(name: str, value: object, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int in ``[low, high]`` (bools are not ints here).

    Raises:
        TypeError: not an integer.
        ValueError: out of range.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    if low is not None and value < low:
        raise ValueError(f"{name} must be >= {low}, got {value}")
    if high is not None and value > high:
        raise ValueError(f"{name} must be <= {high}, got {value}")
    return value


def check_positive_int(name: str, value: object) -> int:
    """``value`` as an int >= 1 (message: ``"<name> must be a positive integer, got ..."``).

    Raises:
        ValueError: not an int >= 1 (a ValueError also for a wrong type, so callers catch one).
    """
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return value


def check_choice(name: str, value: _T, choices: Iterable[_T]) -> _T:
    """``value`` if it is one of ``choices``.

    Raises:
        ValueError: naming the allowed values.
    """
    allowed = list(choices)
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}; got {value!r}")
    return value


def check_dims(name: str, shape: Sequence[int], ndim: int, layout: str) -> tuple[int, ...]:
    """``shape`` if it has ``ndim`` dimensions; ``layout`` spells them, e.g. ``"(N, T, n)"``.

    Raises:
        ValueError: ``"<name> must have shape <layout>, got (...)"``.
    """
    shape = tuple(int(s) for s in shape)
    if len(shape) != ndim:
        raise ValueError(f"{name} must have shape {layout}, got {shape}")
    return shape
