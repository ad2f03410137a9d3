"""``.csv`` trajectory files: rows copied block by block to a temporary float64 table."""

from __future__ import annotations

import csv
import math
import tempfile
from typing import IO

import numpy as np

from ._arrays import DERIV_NAMES, FileArray, ProfileInput, blocks, check_array, fail

__all__ = ["GRID_RTOL", "load_csv"]

#: relative tolerance of a time step against the grid step
GRID_RTOL = 1e-6
#: trajectory ids are read as float64: beyond this magnitude two ids can round to one
_MAX_ID = 2**53


def _csv_header(path: str, header: list[str]) -> tuple[int, list[str]]:
    header = [h.strip() for h in header]
    if header[:2] != ["traj", "t"]:
        raise fail(path, f"the header must start with 'traj,t', got {','.join(header[:2])!r}")
    qcols = [h for h in header if h.startswith("q") and h[1:].isdigit()]
    n = len(qcols)
    if n == 0 or qcols != [f"q{i}" for i in range(n)]:
        raise fail(path, "the header must name joint columns q0, q1, ..., q{n-1} in order")
    groups = {name: [f"{name}{i}" for i in range(n)] for name in DERIV_NAMES}
    present = [k for k in DERIV_NAMES if groups[k][0] in header]
    expected = ["traj", "t"] + qcols + [c for k in present for c in groups[k]]
    if header != expected:
        raise fail(
            path,
            f"unexpected columns: expected {','.join(expected)!s} (derivative groups qd, qdd, "
            "qddd, qdddd each with one column per joint), got " + ",".join(header),
        )
    if present and len(present) != len(DERIV_NAMES):
        missing = [k for k in DERIV_NAMES if k not in present]
        raise fail(path, f"has columns {present} but not {missing}: give all four or none")
    return n, present


class _CsvTable:
    """The data rows as float64, copied block by block into an anonymous temporary file."""

    def __init__(self, path: str, width: int) -> None:
        self.path, self.width = path, width
        self.file: IO[bytes] = tempfile.TemporaryFile()
        self.rows = 0
        self.lengths: list[int] = []  # rows per trajectory, in order of appearance
        self.ids: list[int] = []  # their ids, in the same order
        self._ids: set[float] = set()
        self._current: float | None = None

    def add(self, block: list[list[str]]) -> None:
        for k, r in enumerate(block):
            if len(r) != self.width:
                raise fail(
                    self.path,
                    f"data row {self.rows + k + 1} (after the header) has {len(r)} fields, "
                    f"the header has {self.width}",
                )
        try:
            data = np.array(block, dtype=np.float64)
        except ValueError as exc:
            raise fail(self.path, f"non-numeric value in the data ({exc})") from None
        traj = data[:, 0]
        if not np.all(np.isfinite(traj)) or np.any(traj != np.round(traj)):
            raise fail(self.path, "column 'traj' must hold integer trajectory ids")
        if np.any(np.abs(traj) >= _MAX_ID):
            # read as float64, larger ids can round to their neighbours' and merge trajectories
            raise fail(
                self.path, f"column 'traj' must hold ids of magnitude below 2^53 = {_MAX_ID}"
            )
        if not np.all(np.isfinite(data[:, 1])):
            raise fail(self.path, "column 't' has non-finite values")
        cuts = np.flatnonzero(traj[1:] != traj[:-1]) + 1
        for seg in np.split(traj, cuts):
            tid = float(seg[0])
            if tid == self._current:
                self.lengths[-1] += len(seg)
                continue
            if tid in self._ids:
                raise fail(
                    self.path,
                    "the rows of each trajectory must be contiguous (an id appears twice)",
                )
            self._ids.add(tid)
            self._current = tid
            self.lengths.append(len(seg))
            self.ids.append(int(tid))
        self.file.write(data.tobytes())
        self.rows += len(block)


def _check_grid(path: str, t: FileArray, ids: list[int]) -> float:
    """The uniform step of the (N, T, 1) times; refuse a grid with any step off by more than
    ``GRID_RTOL`` relative (plus the rounding of the stamps), naming the worst step (its
    trajectory by position and by ``ids``)."""
    n, nt, _ = t.shape
    first, last = t[0:1, 0:1].item(), t[0:1, nt - 1 : nt].item()
    dt = (last - first) / (nt - 1)
    if not (dt > 0 and math.isfinite(dt)):
        raise fail(path, f"the times of trajectory 0 must increase, got step {dt!r}")
    worst, where = -1.0, (0, 0, dt)
    scale = 0.0
    for b0, b1, s0, s1 in blocks(n, nt, 1):
        # overlap one sample so every step lies inside some block
        lo = max(0, s0 - 1)
        tt = t[b0:b1, lo:s1][..., 0]
        scale = max(scale, float(np.abs(tt).max()))
        if tt.shape[1] < 2:
            continue
        dev = np.abs(np.diff(tt, axis=1) - dt)
        k = np.unravel_index(int(np.argmax(dev)), dev.shape)
        if dev[k] > worst:
            i, s = int(k[0]) + b0, int(k[1]) + lo
            worst, where = float(dev[k]), (i, s, float(tt[k[0], k[1] + 1] - tt[k[0], k[1]]))
    # the stamps themselves are rounded to float64: a difference of two carries up to 1 ulp
    tol = GRID_RTOL * dt + 2.0 * np.finfo(np.float64).eps * scale
    if worst > tol:
        i, s, step = where
        raise fail(
            path,
            "without derivative columns the times must be one uniform grid (the same step "
            f"for every trajectory); the worst step is trajectory {i}, samples {s}..{s + 1} "
            f"(traj id {ids[i]}): "
            f"{step!r} s against the grid step {dt!r} s (relative deviation "
            f"{worst / dt:.3g} > {GRID_RTOL:g}); give qd..qdddd columns for other time grids",
        )
    if 2.0 * np.finfo(np.float64).eps * scale > 1e-3 * dt:
        raise fail(
            path,
            f"the time stamps (up to {scale:.6g} s) carry too few digits for the step {dt!r} s; "
            "subtract a common start time",
        )
    return dt


def load_csv(path: str) -> ProfileInput:
    try:
        # utf-8-sig: a byte-order mark (spreadsheet exports) is not part of the header
        fh = open(path, newline="", encoding="utf-8-sig")
    except FileNotFoundError:
        raise fail(path, "no such file") from None
    except OSError as exc:
        raise fail(path, f"not a readable CSV file ({exc.__class__.__name__}: {exc})") from None
    table: _CsvTable | None = None
    try:
        with fh:
            reader = (r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#"))
            header = next(reader, None)
            if header is None:
                raise fail(path, "empty CSV file (expected a header line traj,t,q0,q1,...)")
            n, present = _csv_header(path, header)
            table = _CsvTable(path, len(header))
            block: list[list[str]] = []
            for row in reader:
                block.append(row)
                if len(block) == 8192:
                    table.add(block)
                    block = []
            if block:
                table.add(block)
        if table.rows == 0:
            raise fail(path, "no data rows after the header")
        lengths = table.lengths
        if any(m != lengths[0] for m in lengths):
            raise fail(
                path, f"trajectories have different numbers of samples ({sorted(set(lengths))})"
            )
        table.file.flush()
    except (UnicodeDecodeError, csv.Error) as exc:
        if table is not None:
            table.file.close()
        raise fail(path, f"not a readable CSV file ({exc.__class__.__name__}: {exc})") from None
    except BaseException:
        if table is not None:
            table.file.close()
        raise
    nt = lengths[0]
    cube = FileArray(table.file, 0, np.dtype(np.float64), (len(lengths), nt, table.width))
    times = cube.columns(slice(1, 2))
    ids = table.ids
    q = check_array(path, "q", cube.columns(slice(2, 2 + n)), None, ids)
    derivs, dt = None, None
    if present:
        derivs = [
            check_array(
                path, k, cube.columns(slice(2 + n * (i + 1), 2 + n * (i + 2))), q.shape, ids
            )
            for i, k in enumerate(DERIV_NAMES)
        ]
    else:
        if nt < 2:
            raise fail(path, "a spline fit needs at least 2 samples per trajectory")
        dt = _check_grid(path, times, ids)
    return ProfileInput(path, q, derivs, dt, times, ids)
