"""Op lists of the buffered Theorem-2 plan and its adjoint: views built once, run as fused calls.

In eager torch one op on a chunk of a few hundred lanes costs a few microseconds of dispatch,
more than its arithmetic. :class:`_Fma` runs a fixed list of ``dst += value * x * y`` ops as
one ``torch._foreach_addcmul_`` call on the CPU (about 1 us per op instead of 3-4 us). Its CPU
kernel runs the ops in list order, one after the other, so a list may accumulate into one
buffer and may read what an earlier op of the same list wrote: a whole recurrence (the pose
chain, the truncated product) is one call, its destinations zeroed first.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import Tensor

_SET, _ADD, _SUB = 0, 1, 2


def _series_ops(
    sb: Tensor, cb: Tensor, eb: Tensor | None
) -> list[tuple[Tensor, Tensor, Tensor, float, int]]:
    """Op list for ``s = sin x`` (in place over ``x`` in ``sb``) and ``d = 1 - cos x``.

    The buffered form of :func:`torch_hyper._series.sin_1mcos_nilpotent` (same recurrence)::

        s_m = x_m - sum_(i=1..m-2) (i/m) x_i d_(m-i),    d_m = (1/2) sum_(i+j=m) (s_i s_j + d_i d_j)

    so ``s_1 = x_1``, ``s_2 = x_2`` and ``d_1 = 0`` cost nothing, and ``d`` needs no ``x``. Where a
    later order still reads ``x_i`` (``3 <= i <= K-2``), ``e_i = x_i - s_i`` is kept in ``eb``.

    Args:
        sb: (K, n, b) holds x; becomes s. cb: (K, n, b) zeros; becomes d. eb: (K, n, b)
            scratch, needed when K >= 5.

    Returns:
        ``(dst, x, y, value, how)``: ``dst = value x y`` (_SET), ``dst += value x y`` (_ADD) or
        ``dst -= x`` (_SUB), in order.
    """
    order = sb.shape[0]
    ops: list[tuple[Tensor, Tensor, Tensor, float, int]] = []

    def xs(i: int) -> list[Tensor]:  # the parts of x_i
        return [sb[i - 1]] if i <= 2 or eb is None else [sb[i - 1], eb[i - 1]]

    for m in range(2, order + 1):
        if m >= 3:
            terms = [(xi, cb[m - i - 1], i / m) for i in range(1, m - 1) for xi in xs(i)]
            if eb is not None and 3 <= m <= order - 2:
                e = eb[m - 1]
                ops.append((e, terms[0][0], terms[0][1], terms[0][2], _SET))
                ops += [(e, x, y, v, _ADD) for x, y, v in terms[1:]]
                ops.append((sb[m - 1], e, e, 1.0, _SUB))
            else:
                ops += [(sb[m - 1], x, y, -v, _ADD) for x, y, v in terms]
        pairs = [(sb, i, m - i) for i in range(1, m // 2 + 1)]
        pairs += [(cb, i, m - i) for i in range(2, m // 2 + 1)]
        for t, (src, i, j) in enumerate(pairs):
            v = 1.0 if i < j else 0.5
            ops.append((cb[m - 1], src[i - 1], src[j - 1], v, _SET if t == 0 else _ADD))
    return ops


def _toeplitz_ops(
    h: Tensor, ak: Tensor, order: int, support: Sequence[tuple[int, int, int]]
) -> list[tuple[Tensor, Tensor, Tensor]]:
    """Views for ``H_m += sum_p H_p A_(m-p)`` over the columns ``j`` of ``H_p`` (rows ``i0:i1``)."""
    return [
        (h[p:, i0:i1], h[p - 1, i0:i1, j, None, :], ak[: order - p, j, None])
        for p in range(order - 1, 0, -1)
        for j, i0, i1 in support
    ]


def _cross_ops(
    out: Tensor, a: Tensor, b: Tensor
) -> list[tuple[Tensor, Tensor, Tensor, Tensor, Tensor]]:
    """Views for ``out = a x b`` over axis 1 of (n, 3, b) tensors."""
    return [
        (out[:, i], a[:, (i + 1) % 3], b[:, (i + 2) % 3], a[:, (i + 2) % 3], b[:, (i + 1) % 3])
        for i in range(3)
    ]


class _Fma:
    """A fixed list of ``dst += value * x * y`` ops (``value`` 1 unless given), run in order.

    On the CPU one ``torch._foreach_addcmul_`` call runs them (its CPU kernel is an ordered
    loop, so accumulating several ops into one buffer, or reading what an earlier op wrote, is
    safe) and saves 2-3 us of Python dispatch per op; elsewhere a Python loop keeps the order.

    Args:
        ops: ``(dst, x, y)`` or ``(dst, x, y, value)`` tuples; ``x`` and ``y`` broadcast to
            ``dst``.
    """

    def __init__(self, ops: Sequence[tuple[Tensor, Tensor, Tensor] | tuple[Any, ...]]) -> None:
        self.ops = [(o[0], o[1], o[2], float(o[3]) if len(o) > 3 else 1.0) for o in ops]
        self.dst = [o[0] for o in self.ops]
        self.xs = [o[1] for o in self.ops]
        self.ys = [o[2] for o in self.ops]
        self.values = [o[3] for o in self.ops]
        self.plain = all(v == 1.0 for v in self.values)
        self.fused = bool(self.ops) and all(o[0].device.type == "cpu" for o in self.ops)

    def __bool__(self) -> bool:
        return bool(self.ops)

    def __call__(self) -> None:
        if self.fused and self.plain:
            torch._foreach_addcmul_(self.dst, self.xs, self.ys)
        elif self.fused:
            torch._foreach_addcmul_(self.dst, self.xs, self.ys, self.values)
        else:
            for dst, x, y, value in self.ops:
                dst.addcmul_(x, y, value=value)


def _run_cross(ops: list[tuple[Tensor, Tensor, Tensor, Tensor, Tensor]]) -> None:
    """``out = a x b`` (set) from :func:`_cross_ops` views."""
    for dst, a1, b2, a2, b1 in ops:
        torch.mul(a1, b2, out=dst)
        dst.addcmul_(a2, b1, value=-1.0)


def _run_cross_add(ops: list[tuple[Tensor, Tensor, Tensor, Tensor, Tensor]]) -> None:
    """``out += a x b`` from :func:`_cross_ops` views."""
    for dst, a1, b2, a2, b1 in ops:
        dst.addcmul_(a1, b2)
        dst.addcmul_(a2, b1, value=-1.0)


class _Program:
    """An ordered list of ``dst = x * y`` (set) and ``dst += value * x * y`` ops, two layouts.

    ``fused`` (small chunks, where the op count dominates): every set destination is zeroed
    (:attr:`zero`, one ``_foreach_zero_`` call, which the caller may merge with others) and all
    ops run as one ordered :class:`_Fma`. Otherwise (long chunks, where a memset of a large
    buffer costs as much as an op) a set is an ``out=`` multiply (a copy when ``y`` is the
    scalar ``one``) and each run of accumulations between sets is one :class:`_Fma`.

    Args:
        ops: ``(dst, x, y, value, is_set)``; a set has ``value`` 1.
        fused: the layout.
        one: the scalar one of the plan (marks a copy).
    """

    def __init__(self, ops: Sequence[tuple[Any, ...]], fused: bool, one: Tensor) -> None:
        for op in ops:
            if op[4] and op[3] != 1.0:
                raise ValueError("a set op of a _Program has value 1")
        self.fused = fused
        self.zero = [op[0] for op in ops if op[4]] if fused else []
        self.steps: list[Any] = []
        if fused:
            self.steps.append(_Fma([op[:4] for op in ops]))
            return
        run: list[tuple[Any, ...]] = []
        for dst, x, y, value, is_set in ops:
            if is_set:
                if run:
                    self.steps.append(_Fma(run))
                    run = []
                self.steps.append((dst, x, None if y is one else y))
            else:
                run.append((dst, x, y, value))
        if run:
            self.steps.append(_Fma(run))

    def __call__(self, zeroed: bool = False) -> None:
        """Run the ops (``zeroed``: the caller has zeroed :attr:`zero` already)."""
        if self.zero and not zeroed:
            torch._foreach_zero_(self.zero)
        for step in self.steps:
            if isinstance(step, _Fma):
                step()
            elif step[2] is None:
                step[0].copy_(step[1])
            else:
                torch.mul(step[1], step[2], out=step[0])
