"""Trajectory files for ``torch-hyper profile``: validated, read in bounded pieces.

Layouts (``--input``):

* ``.npz`` with ``q`` (N, T, n) joint values [rad or m] and either ``dt`` (a scalar: samples on
  the uniform grid ``t_i = i dt``, fitted by :class:`~torch_hyper.profile.InterpolatingSpline`)
  or all of ``qd``, ``qdd``, ``qddd``, ``qdddd`` (each (N, T, n): the joint velocity .. snap at
  the samples, used as given; ``dt``, when also present, only labels the time axis of plots).
* ``.csv``: one row per sample, a header line naming the columns, ``#`` lines ignored::

      traj,t,q0,q1,...,q{n-1}[,qd0,...,qd{n-1},qdd0,...,qddd0,...,qdddd0,...]

  ``traj`` is an integer trajectory id; the rows of one trajectory are contiguous, in time
  order, and every trajectory has the same number T of rows (output order is the order of
  first appearance). With only the ``q`` columns the times must form one uniform grid (the
  same step for all trajectories, start arbitrary; every step within a relative ``1e-6`` of
  the grid step, plus the rounding of the time stamps themselves) and are fitted; with all four
  derivative groups the derivatives are used as given and ``t`` only labels plots.

Nothing is loaded whole: the arrays of an ``.npz`` (members stored uncompressed, as
``np.savez`` writes them) are read in place, slice by slice; compressed members and CSV rows
are first copied, in blocks, to an anonymous temporary file (float64 rows for CSV) and read from
there. Validation (shapes, non-finite values, the time grid) also runs in blocks.
"""

from __future__ import annotations

import csv
import math
import os
import struct
import tempfile
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from .._checks import check_dims

__all__ = ["DERIV_NAMES", "FileArray", "InputError", "ProfileInput", "blocks", "load_input"]

#: names of the joint derivative arrays / CSV column groups, orders 1..4
DERIV_NAMES = ("qd", "qdd", "qddd", "qdddd")
#: elements per block when reading or validating (8 MB of float64)
_BLOCK_ELEMENTS = 1 << 20
#: relative tolerance of a time step against the grid step
GRID_RTOL = 1e-6
_NPY_MAGIC = b"\x93NUMPY"


class InputError(ValueError):
    """A problem with an input file; the message names the file."""


def _fail(path: str, msg: str) -> InputError:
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
    """

    path: str
    q: Any
    derivs: list[Any] | None
    dt: float | None
    times: Any = None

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


def _check_finite(path: str, name: str, a: Any) -> None:
    """Refuse NaN/inf, naming the count and the first [trajectory, sample, joint]."""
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
        raise _fail(
            path,
            f"array {name!r} has {count} non-finite values (NaN/inf), first at "
            f"[trajectory {first[0]}, sample {first[1]}, joint {first[2]}]",
        )


def _check_array(path: str, name: str, a: Any, shape: tuple[int, ...] | None) -> Any:
    if a.dtype.kind not in "fiu":
        raise _fail(path, f"array {name!r} must be numeric, got dtype {a.dtype}")
    try:
        check_dims(f"array {name!r}", a.shape, 3, "(N, T, n)")
    except ValueError as exc:
        raise _fail(path, str(exc)) from None
    if shape is not None and tuple(a.shape) != shape:
        raise _fail(path, f"array {name!r} has shape {tuple(a.shape)}, but 'q' has shape {shape}")
    _check_finite(path, name, a)
    return a


def _check_dt(path: str, value: Any) -> float:
    a = np.asarray(value)
    if a.size != 1 or a.dtype.kind not in "fiu":
        raise _fail(path, f"'dt' must be a single number, got shape {a.shape} dtype {a.dtype}")
    dt = float(a.reshape(()))
    if not (math.isfinite(dt) and dt > 0):
        raise _fail(path, f"'dt' must be positive and finite, got {dt}")
    return dt


# ------------------------------------------------------------------------------------- .npz


def _read_npy_header(fp: IO[bytes]) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    fmt = np.lib.format
    version = fmt.read_magic(fp)
    if version == (1, 0):
        return fmt.read_array_header_1_0(fp)  # type: ignore[no-any-return]
    if version == (2, 0):
        return fmt.read_array_header_2_0(fp)  # type: ignore[no-any-return]
    return fmt._read_array_header(fp, version)  # type: ignore[attr-defined,no-any-return]


def _member_data_offset(fh: IO[bytes], info: zipfile.ZipInfo) -> int:
    """Byte offset in the archive of a stored member's first byte (after its local header)."""
    fh.seek(info.header_offset)
    local = fh.read(30)
    if len(local) != 30 or local[:4] != b"PK\x03\x04":
        raise ValueError("bad local file header")
    name_len, extra_len = struct.unpack("<HH", local[26:30])
    return info.header_offset + 30 + name_len + extra_len


def _npz_member(
    path: str, zf: zipfile.ZipFile, fh: IO[bytes], name: str, temps: list[IO[bytes]]
) -> Any:
    """One member as a :class:`FileArray` (stored: read in place; compressed: copied to an
    anonymous temporary file, appended to ``temps``), or a plain array for small members
    (``dt``) and Fortran-ordered ones (those are loaded whole)."""
    info = zf.getinfo(name + ".npy")
    with zf.open(info) as member:
        shape, fortran, dtype = _read_npy_header(member)
        header_len = member.tell()
        if dtype.hasobject:
            raise _fail(path, f"array {name!r} holds Python objects; save numeric arrays")
        if len(shape) != 3 or fortran or info.file_size < (1 << 16):
            member.seek(0)
            return np.lib.format.read_array(member, allow_pickle=False)
        size = int(np.prod(shape)) * dtype.itemsize
        if info.file_size < header_len + size:
            raise _fail(path, f"array {name!r} is truncated")
        if info.compress_type == zipfile.ZIP_STORED:
            offset = _member_data_offset(fh, info) + header_len
            return FileArray(fh, offset, dtype, shape)  # type: ignore[arg-type]
        tmp = tempfile.TemporaryFile()
        temps.append(tmp)
        while chunk := member.read(1 << 22):
            tmp.write(chunk)
        tmp.flush()
    return FileArray(tmp, 0, dtype, shape)  # type: ignore[arg-type]


def _load_npz(path: str) -> ProfileInput:
    try:
        fh = open(path, "rb")
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except OSError as exc:
        raise _fail(path, f"cannot open ({exc.strerror or exc})") from None
    magic = fh.read(6)
    if magic == _NPY_MAGIC:
        fh.close()
        raise _fail(
            path,
            "is a .npy file (one array), not an .npz archive; save the arrays with "
            "numpy.savez(path, q=q, dt=dt) (or q, qd, qdd, qddd, qdddd)",
        )
    temps: list[IO[bytes]] = []
    try:
        zf = zipfile.ZipFile(fh)
        names = [n[:-4] for n in zf.namelist() if n.endswith(".npy")]
        arrays = {k: _npz_member(path, zf, fh, k, temps) for k in names}
    except BaseException as exc:
        for f in [fh, *temps]:
            f.close()
        if isinstance(exc, (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError)) and (
            not isinstance(exc, InputError)
        ):
            msg = f"not a readable .npz file ({exc.__class__.__name__}: {exc})"
            raise _fail(path, msg) from None
        raise
    if "q" not in arrays:
        raise _fail(path, f"no array 'q' (N, T, n); arrays in the file: {sorted(arrays)}")
    q = _check_array(path, "q", arrays["q"], None)
    present = [k for k in DERIV_NAMES if k in arrays]
    dt = _check_dt(path, arrays["dt"]) if "dt" in arrays else None
    derivs = None
    if present:
        missing = [k for k in DERIV_NAMES if k not in arrays]
        if missing:
            raise _fail(
                path,
                f"has {', '.join(present)} but not {', '.join(missing)}: give all four "
                "derivative arrays qd, qdd, qddd, qdddd, or only 'q' and 'dt'",
            )
        derivs = [_check_array(path, k, arrays[k], tuple(q.shape)) for k in DERIV_NAMES]
    elif dt is None:
        raise _fail(
            path,
            "needs either 'dt' (a scalar: uniform samples, fitted by a spline) or the "
            f"derivative arrays qd, qdd, qddd, qdddd; arrays in the file: {sorted(arrays)}",
        )
    return ProfileInput(path, q, derivs, dt, None)


# -------------------------------------------------------------------------------------- .csv


def _csv_header(path: str, header: list[str]) -> tuple[int, list[str]]:
    header = [h.strip() for h in header]
    if header[:2] != ["traj", "t"]:
        raise _fail(path, f"the header must start with 'traj,t', got {','.join(header[:2])!r}")
    qcols = [h for h in header if h.startswith("q") and h[1:].isdigit()]
    n = len(qcols)
    if n == 0 or qcols != [f"q{i}" for i in range(n)]:
        raise _fail(path, "the header must name joint columns q0, q1, ..., q{n-1} in order")
    groups = {name: [f"{name}{i}" for i in range(n)] for name in DERIV_NAMES}
    present = [k for k in DERIV_NAMES if groups[k][0] in header]
    expected = ["traj", "t"] + qcols + [c for k in present for c in groups[k]]
    if header != expected:
        raise _fail(
            path,
            f"unexpected columns: expected {','.join(expected)!s} (derivative groups qd, qdd, "
            "qddd, qdddd each with one column per joint), got " + ",".join(header),
        )
    if present and len(present) != len(DERIV_NAMES):
        missing = [k for k in DERIV_NAMES if k not in present]
        raise _fail(path, f"has columns {present} but not {missing}: give all four or none")
    return n, present


class _CsvTable:
    """The data rows as float64, copied block by block into an anonymous temporary file."""

    def __init__(self, path: str, width: int) -> None:
        self.path, self.width = path, width
        self.file: IO[bytes] = tempfile.TemporaryFile()
        self.rows = 0
        self.lengths: list[int] = []  # rows per trajectory, in order of appearance
        self._ids: set[float] = set()
        self._current: float | None = None

    def add(self, block: list[list[str]]) -> None:
        for k, r in enumerate(block):
            if len(r) != self.width:
                raise _fail(
                    self.path,
                    f"data row {self.rows + k + 1} (after the header) has {len(r)} fields, "
                    f"the header has {self.width}",
                )
        try:
            data = np.array(block, dtype=np.float64)
        except ValueError as exc:
            raise _fail(self.path, f"non-numeric value in the data ({exc})") from None
        traj = data[:, 0]
        if not np.all(np.isfinite(traj)) or np.any(traj != np.round(traj)):
            raise _fail(self.path, "column 'traj' must hold integer trajectory ids")
        if not np.all(np.isfinite(data[:, 1])):
            raise _fail(self.path, "column 't' has non-finite values")
        cuts = np.flatnonzero(traj[1:] != traj[:-1]) + 1
        for seg in np.split(traj, cuts):
            tid = float(seg[0])
            if tid == self._current:
                self.lengths[-1] += len(seg)
                continue
            if tid in self._ids:
                raise _fail(
                    self.path,
                    "the rows of each trajectory must be contiguous (an id appears twice)",
                )
            self._ids.add(tid)
            self._current = tid
            self.lengths.append(len(seg))
        self.file.write(data.tobytes())
        self.rows += len(block)


def _check_grid(path: str, t: FileArray) -> float:
    """The uniform step of the (N, T, 1) times; refuse a grid with any step off by more than
    ``GRID_RTOL`` relative (plus the rounding of the stamps), naming the worst step."""
    n, nt, _ = t.shape
    first, last = t[0:1, 0:1].item(), t[0:1, nt - 1 : nt].item()
    dt = (last - first) / (nt - 1)
    if not (dt > 0 and math.isfinite(dt)):
        raise _fail(path, f"the times of trajectory 0 must increase, got step {dt!r}")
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
        raise _fail(
            path,
            "without derivative columns the times must be one uniform grid (the same step "
            f"for every trajectory); the worst step is trajectory {i}, samples {s}..{s + 1}: "
            f"{step!r} s against the grid step {dt!r} s (relative deviation "
            f"{worst / dt:.3g} > {GRID_RTOL:g}); give qd..qdddd columns for other time grids",
        )
    if 2.0 * np.finfo(np.float64).eps * scale > 1e-3 * dt:
        raise _fail(
            path,
            f"the time stamps (up to {scale:.6g} s) carry too few digits for the step {dt!r} s; "
            "subtract a common start time",
        )
    return dt


def _load_csv(path: str) -> ProfileInput:
    try:
        fh = open(path, newline="")
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except OSError as exc:
        raise _fail(path, f"not a readable CSV file ({exc.__class__.__name__}: {exc})") from None
    table: _CsvTable | None = None
    try:
        with fh:
            reader = (r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#"))
            header = next(reader, None)
            if header is None:
                raise _fail(path, "empty CSV file (expected a header line traj,t,q0,q1,...)")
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
            raise _fail(path, "no data rows after the header")
        lengths = table.lengths
        if any(m != lengths[0] for m in lengths):
            raise _fail(
                path, f"trajectories have different numbers of samples ({sorted(set(lengths))})"
            )
        table.file.flush()
    except (UnicodeDecodeError, csv.Error) as exc:
        if table is not None:
            table.file.close()
        raise _fail(path, f"not a readable CSV file ({exc.__class__.__name__}: {exc})") from None
    except BaseException:
        if table is not None:
            table.file.close()
        raise
    nt = lengths[0]
    cube = FileArray(table.file, 0, np.dtype(np.float64), (len(lengths), nt, table.width))
    times = cube.columns(slice(1, 2))
    q = _check_array(path, "q", cube.columns(slice(2, 2 + n)), None)
    derivs, dt = None, None
    if present:
        derivs = [
            _check_array(path, k, cube.columns(slice(2 + n * (i + 1), 2 + n * (i + 2))), q.shape)
            for i, k in enumerate(DERIV_NAMES)
        ]
    else:
        if nt < 2:
            raise _fail(path, "a spline fit needs at least 2 samples per trajectory")
        dt = _check_grid(path, times)
    return ProfileInput(path, q, derivs, dt, times)


def load_input(path: str | os.PathLike[str], num_joints: int | None = None) -> ProfileInput:
    """Read and validate a trajectory file (.npz or .csv, layouts in the module docstring).

    Args:
        path: the file.
        num_joints: the robot's joint count n, checked against the file when given.

    Returns:
        :class:`ProfileInput` whose arrays are read slice by slice from the file.

    Raises:
        InputError: (a ValueError) a malformed file, missing arrays, wrong joint count, shape
            mismatch, non-finite values or a non-uniform time grid; the message starts with the
            file name and is one line.
    """
    p = str(path)
    suffix = Path(p).suffix.lower()
    if suffix == ".npz":
        data = _load_npz(p)
    elif suffix == ".csv":
        data = _load_csv(p)
    else:
        raise _fail(p, f"unknown input format {suffix!r}; expected .npz or .csv")
    n_traj, n_t, n_j = data.shape
    if num_joints is not None and n_j != num_joints:
        raise _fail(p, f"trajectories have {n_j} joints, the robot has {num_joints}")
    if n_t < 1:
        raise _fail(p, "trajectories have no samples (T = 0)")
    return data
