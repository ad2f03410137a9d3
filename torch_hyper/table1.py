"""The paper's Table I (Section VI): computed values, the printed ones, and the comparison.

The library side of ``torch-hyper table1``: :func:`table1_values` evaluates the end-effector
invariants ``Phi_j`` [1/s^j] and ``a_j`` [mm/s^j] (eqs. (3), (4), (43), (44)) of the paper's
7-joint example on :func:`torch_hyper.robots.table1_chain` (see there for the geometry) along
``q_k(t) = delta_k sin t cos t``, for any order; :func:`format_table1` lays them out beside the
printed Table I.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import torch

from ._checks import check_choice
from ._series import scale_to_derivatives
from .robots._paper import PAPER_T, TABLE1, paper_hyper_state

__all__ = ["DTYPES", "format_table1", "paper_values_at", "table1_doc", "table1_values"]

#: dtype names accepted by :func:`table1_values`
DTYPES = ("float64", "float32")


def table1_values(t: float, order: int, dtype: str = "float64") -> dict[int, dict[str, Any]]:
    """``Phi_j`` (3 x 3 nested lists) and ``a_j`` (3 list) of the paper's example, j = 1..order.

    The derivatives are ``j!`` times the hyper-state's coefficients, scaled in float64 after the
    computation in ``dtype`` (:func:`torch_hyper._series.scale_to_derivatives`), so every order
    works (``j!`` exceeds int64 from j = 21 on).

    Args:
        t: time [s], one real number (a 0-d real tensor too; NaN gives NaN entries).
        order: highest order K >= 1.
        dtype: ``"float64"`` or ``"float32"``, the computation dtype.

    Returns:
        ``{j: {"Phi": [[...], [...], [...]], "a": [...]}}`` in table units.

    Raises:
        TypeError: ``t`` is not one real number.
    """
    t = _time(t)
    check_choice("dtype", dtype, DTYPES)
    state = paper_hyper_state(t, order, getattr(torch, dtype))
    d = scale_to_derivatives(state.coeffs.to(torch.float64))  # (K+1, 3, 4)
    return {j: {"Phi": d[j, :, :3].tolist(), "a": d[j, :, 3].tolist()} for j in range(1, order + 1)}


def _time(t: object) -> float:
    """``t`` as a float when it is one real number (a bool, a string, a vector are refused)."""
    if isinstance(t, torch.Tensor):
        if t.ndim != 0 or t.is_complex() or t.dtype == torch.bool:
            raise TypeError(
                f"t must be one real number, got a tensor of shape {tuple(t.shape)} ({t.dtype})"
            )
        return float(t)
    if isinstance(t, bool) or not isinstance(t, numbers.Real):
        raise TypeError(f"t must be one real number, got {type(t).__name__}")
    return float(t)


def paper_values_at(t: float) -> dict[int, Any]:
    """Table I as printed when ``t`` is the paper's instant 0.7 pi (to 1e-12), else ``{}``."""
    return TABLE1 if abs(t - PAPER_T) <= 1e-12 * PAPER_T else {}


def table1_doc(t: float, order: int, values: dict[int, dict[str, Any]]) -> dict[str, Any]:
    """The JSON document of ``torch-hyper table1 --json``."""
    return {"t": t, "order": order, "orders": {str(j): v for j, v in values.items()}}


def _fmt_row(values: Sequence[float], fmt: str) -> str:
    return "[" + " ".join(format(v, fmt) for v in values) + " ]"


def format_table1(
    values: dict[int, dict[str, Any]],
    paper: dict[int, Any],
    t: float,
    order: int,
    dtype: str,
) -> str:
    """The text table: computed entries, and when ``paper`` is given the printed ones and the
    differences, with a closing verdict (Phi to 5e-5, a_j to max(3e-4, 2e-7 |a|)).

    Raises:
        ValueError: ``values`` lacks an order of 1..``order``.
    """
    missing = [j for j in range(1, order + 1) if j not in values]
    if missing:
        raise ValueError(f"values has no entries for orders {missing} (order = {order})")
    lines = [
        f"TABLE I. End-effector hyper-state coefficients at t = {t:.6f} s "
        f"({t / math.pi:.6g} pi), order {order}, {dtype}",
        "chain: torch_hyper.robots.table1_chain() (reproduces Table I; NOT the iiwa 7 R800 "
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
