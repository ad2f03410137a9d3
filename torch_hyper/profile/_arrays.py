"""Arrays of a trajectory file, read in bounded slices, and the checks every reader shares."""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

import numpy as np

from .._checks import check_dims

__all__ = ["DERIV_NAMES", "FileArray", "InputError", "ProfileInput", "blocks"]

#: names of the joint derivative arrays / CSV column groups, orders 1..4
DERIV_NAMES = ("qd", "qdd", "qddd", "qdddd")
#: elements per block when reading or validating (8 MB of float64)
_BLOCK_ELEMENTS = 1 << 20


class InputError(ValueError):
    """A problem with an input file; the message names the file."""


def fail(path: str, msg: str) -> InputError:
    return InputError(f"{path}: {msg}")


class FileArray:
    """A read-only (N, T, C) C-ordered array in a file, read by slices ``a[b0:b1, s0:s1]``.

    Args:
        fh: binary file object, open for reading (kept; closed by :meth:`close`).
        offset: byte offset of element [0, 0, 0].
        dtype: element dtype (any byte order).
        shape: (N, T, C) of the stored array.
        cols: the columns this view exposes (default all).
    """

    def __init__(
        self,
        fh: IO[bytes],
        offset: int,
        dtype: np.dtype[Any],
        shape: tuple[int, int, int],
        cols: slice | None = None,
    ) -> None:
        self._fh, self._offset, self.dtype = fh, int(offset), np.dtype(dtype)
        self._stored = tuple(int(s) for s in shape)
        self._cols = cols if cols is not None else slice(0, self._stored[2])
        width = len(range(*self._cols.indices(self._stored[2])))
        self.shape = (self._stored[0], self._stored[1], width)
        self.ndim = 3

    def columns(self, cols: slice) -> FileArray:
        """A view of some of the stored columns (same file)."""
        return FileArray(self._fh, self._offset, self.dtype, self._stored, cols)  # type: ignore[arg-type]

    def __getitem__(self, key: Any) -> np.ndarray:
        if not isinstance(key, tuple):
            key = (key,)
        if len(key) > 2 or not all(isinstance(k, slice) and k.step in (None, 1) for k in key):
            raise TypeError("FileArray supports a[b0:b1] and a[b0:b1, s0:s1] only")
        n, t, c = self._stored
        b0, b1, _ = key[0].indices(n)
        s0, s1, _ = (key[1] if len(key) > 1 else slice(None)).indices(t)
        b1, s1 = max(b0, b1), max(s0, s1)
        item = self.dtype.itemsize
        out = np.empty((b1 - b0, s1 - s0, self.shape[2]), dtype=self.dtype)
        fd = self._fh.fileno()
        for i in range(b0, b1):
            start = self._offset + ((i * t + s0) * c) * item
            size = (s1 - s0) * c * item
            buf = os.pread(fd, size, start)
            if len(buf) != size:
                raise OSError(f"file truncated: {size} bytes expected at {start}, {len(buf)} read")
            out[i - b0] = np.frombuffer(buf, dtype=self.dtype).reshape(s1 - s0, c)[:, self._cols]
        return out

    def close(self) -> None:
        """Close the underlying file."""
        self._fh.close()


@dataclass
class ProfileInput:
    """A validated trajectory file (or arrays given directly).

    Attributes:
        path: the file (a label when built from arrays).
        q: (N, T, n) joint values: a numpy array or a :class:`FileArray` (anything sliceable as
            ``q[b0:b1, s0:s1]`` with ``.shape``).
        derivs: the four (N, T, n) arrays qd..qdddd (same kinds as ``q``), or None (then ``dt``
            is set and the samples are fitted).
        dt: uniform sample step, or None.
        times: (N, T, 1) or (N, T) sample times for plots, or None (then plots use ``i dt``,
            or the sample index without ``dt``).
        ids: the file's own trajectory ids (a CSV's ``traj`` column), ``ids[i]`` that of
            trajectory i (the i-th in the file, the index of every output), or None.
    """

    path: str
    q: Any
    derivs: list[Any] | None
    dt: float | None
    times: Any = None
    ids: list[int] | None = None

    def label(self, i: int) -> str:
        """``"trajectory i"``, with the file's id where it has ids (for messages and plots)."""
        if self.ids is None:
            return f"trajectory {i}"
        return f"trajectory {i} (traj id {self.ids[i]})"

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N, T, n)."""
        n, t, j = self.q.shape
        return int(n), int(t), int(j)

    def sample_times(self, k: int) -> np.ndarray | None:
        """(T,) times of trajectory k for plots, or None (no times known)."""
        if self.times is not None:
            return np.asarray(self.times[k : k + 1]).reshape(-1)
        if self.dt is not None:
            return np.arange(self.shape[1]) * self.dt
        return None


def blocks(
    n: int, t: int, width: int, budget: int = _BLOCK_ELEMENTS
) -> Iterator[tuple[int, int, int, int]]:
    """``(b0, b1, s0, s1)`` tiles of an (n, t, width) array, about ``budget`` elements each."""
    per_traj = max(1, t * width)
    if per_traj <= budget:
        step = max(1, budget // per_traj)
        for b0 in range(0, n, step):
            yield b0, min(n, b0 + step), 0, t
    else:
        step = max(1, budget // max(1, width))
        for b0 in range(n):
            for s0 in range(0, t, step):
                yield b0, b0 + 1, s0, min(t, s0 + step)


def check_finite(path: str, name: str, a: Any, ids: list[int] | None = None) -> None:
    """Refuse NaN/inf, naming the count and the first [trajectory, sample, joint] (with the
    file's trajectory id where it has ``ids``)."""
    if a.dtype.kind != "f":
        return
    count, first = 0, None
    n, t, c = a.shape
    for b0, b1, s0, s1 in blocks(n, t, c):
        bad = ~np.isfinite(a[b0:b1, s0:s1])
        k = int(bad.sum())
        if k and first is None:
            i, s, j = (int(v) for v in np.argwhere(bad)[0])
            first = (b0 + i, s0 + s, j)
        count += k
    if first is not None:
        tid = "" if ids is None else f" (traj id {ids[first[0]]})"
        raise fail(
            path,
            f"array {name!r} has {count} non-finite values (NaN/inf), first at "
            f"[trajectory {first[0]}, sample {first[1]}, joint {first[2]}]{tid}",
        )


def check_array(
    path: str, name: str, a: Any, shape: tuple[int, ...] | None, ids: list[int] | None = None
) -> Any:
    if a.dtype.kind not in "fiu":
        raise fail(path, f"array {name!r} must be numeric, got dtype {a.dtype}")
    try:
        check_dims(f"array {name!r}", a.shape, 3, "(N, T, n)")
    except ValueError as exc:
        raise fail(path, str(exc)) from None
    if shape is not None and tuple(a.shape) != shape:
        raise fail(path, f"array {name!r} has shape {tuple(a.shape)}, but 'q' has shape {shape}")
    check_finite(path, name, a, ids)
    return a


def check_dt(path: str, value: Any) -> float:
    a = np.asarray(value)
    if a.size != 1 or a.dtype.kind not in "fiu":
        raise fail(path, f"'dt' must be a single number, got shape {a.shape} dtype {a.dtype}")
    dt = float(a.reshape(()))
    if not (math.isfinite(dt) and dt > 0):
        raise fail(path, f"'dt' must be positive and finite, got {dt}")
    return dt
