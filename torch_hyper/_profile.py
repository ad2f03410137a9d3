"""``torch-hyper profile``: end-effector velocity, acceleration, jerk and snap of many trajectories.

Given a serial robot and a file of joint trajectories, computes for every trajectory the norms of
the first four time derivatives of the end link's origin (world frame), and their peak and RMS
over the samples. The derivatives are exact for the joint motion given: the joint series at
every sample goes through the Theorem-2 product of :class:`torch_hyper.ScrewChain` (paper
eq. (48)), whose screws are read from the URDF by :func:`torch_hyper.pk.screw_chain_from_pk`.

Input (``--input``), either form:

* ``.npz`` with ``q`` (N, T, n) joint values [rad or m] and either

  - ``dt`` (a scalar): samples on a uniform grid ``t_i = i dt``. Each trajectory and joint is
    fitted by the interpolating B-spline of degree 5 (``--spline-degree``, odd >= 5) with
    not-a-knot end conditions (the spline of ``scipy.interpolate.make_interp_spline(t, q, k)``);
    its derivatives are exact derivatives of that spline, or
  - ``qd``, ``qdd``, ``qddd``, ``qdddd`` (each (N, T, n)): the joint velocity .. snap at the
    samples, as a trajectory generator produces them (used as given; ``dt``, when also present,
    only labels the time axis of ``--plot``).

* ``.csv``: one row per sample, a header line naming the columns, ``#`` lines ignored::

      traj,t,q0,q1,...,q{n-1}[,qd0,...,qd{n-1},qdd0,...,qddd0,...,qdddd0,...]

  ``traj`` is an integer trajectory id; the rows of one trajectory are contiguous, in time
  order, and every trajectory has the same number T of rows (output order is the order of
  first appearance). With only the ``q`` columns the times must form one uniform grid
  (the same step for all trajectories, start arbitrary) and are fitted as above; with all four
  derivative groups the derivatives are used as given and ``t`` only labels plots.

Joints are in the order of the pk serial chain (``chain.get_joint_parameter_names()``, the order
of the URDF's joints from the root to ``--end-link``).

Output: JSON (``--json`` on stdout, or ``--output FILE.json``) of the form
``{"trajectories": [{"velocity": {"peak": .., "rms": ..}, "acceleration": {..}, "jerk": {..},
"snap": {..}}, ...], "fit": {..}, "units": {..}, ...}``, one entry per trajectory in input order;
or CSV (default on stdout, or ``--output FILE.csv``) with ``#`` header lines stating the robot and
the fit. Units are the URDF's (metres): m/s, m/s^2, m/s^3, m/s^4. RMS is
``sqrt(mean_i |d^j r/dt^j (t_i)|^2)`` over the T samples.

Errors in the input print one line naming the file and the problem and exit with status 2;
outputs are written only after everything is computed, through a temporary file renamed into
place, so nothing is ever half-written.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import csv
import json
import math
import os
import sys
import tempfile
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "QUANTITIES",
    "InputError",
    "InterpolatingSpline",
    "ProfileInput",
    "ProfileResult",
    "add_parser",
    "end_link_derivatives",
    "load_input",
    "profile",
    "run_profile",
]

#: names of the derivatives j = 1..4 of the end link's origin, in output order
QUANTITIES = ("velocity", "acceleration", "jerk", "snap")
_UNITS = {"velocity": "m/s", "acceleration": "m/s^2", "jerk": "m/s^3", "snap": "m/s^4"}
_DERIV_NAMES = ("qd", "qdd", "qddd", "qdddd")
_ORDER = len(QUANTITIES)
#: default samples per chunk (trajectories per chunk = this // T): about 1.5 kB per sample of
#: working memory in float64, so about 50 MB per worker thread
_CHUNK_SAMPLES = 32768


class InputError(ValueError):
    """A problem with an input file; the message names the file."""


# ---------------------------------------------------------------------------------------------
# Interpolating B-spline on a uniform grid (no scipy at run time)
# ---------------------------------------------------------------------------------------------


def _basis_nonzero(knots: np.ndarray, degree: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``degree + 1`` B-splines that are non-zero at each x (de Boor's triangular scheme).

    Args:
        knots: (m + degree + 1,) non-decreasing knots of m B-splines.
        degree: p >= 0.
        x: (P,) points in ``[knots[p], knots[m]]``.

    Returns:
        ``(first, values)``: first (P,) index of the first non-zero B-spline at each point,
        values (P, p + 1) of B-splines ``first .. first + p`` there. The right end point belongs
        to the last non-empty knot interval.
    """
    m = len(knots) - degree - 1
    # interval l with knots[l] <= x < knots[l + 1], clamped to the spline's own intervals
    span = np.clip(np.searchsorted(knots, x, side="right") - 1, degree, m - 1)
    vals = np.zeros((len(x), degree + 1))
    vals[:, 0] = 1.0
    left = np.zeros((len(x), degree + 1))
    right = np.zeros((len(x), degree + 1))
    for j in range(1, degree + 1):
        left[:, j] = x - knots[span + 1 - j]
        right[:, j] = knots[span + j] - x
        saved = np.zeros(len(x))
        for r in range(j):
            temp = vals[:, r] / (right[:, r + 1] + left[:, j - r])
            vals[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        vals[:, j] = saved
    return span - degree, vals


class InterpolatingSpline:
    """Interpolating B-spline of odd degree on a uniform grid, not-a-knot end conditions.

    The same spline as ``scipy.interpolate.make_interp_spline(t, y, k=degree)`` for
    ``t_i = i dt``, i = 0..T-1: knots ``t_0`` and ``t_(T-1)`` with multiplicity ``degree + 1``
    and the interior samples except ``(degree - 1) / 2`` at each end (not-a-knot), so the
    spline has exactly T coefficients and interpolates all samples. The T x T collocation matrix
    is banded and totally positive, so Gaussian elimination without pivoting is stable
    (de Boor and Pinkus 1977); it is factored once, and every batch of columns is solved by two
    banded sweeps. The derivatives at the samples are exact derivatives of the spline: the
    coefficients of ``s^(j)`` are differences of those of ``s^(j-1)``, evaluated with the
    degree ``p - j`` basis.

    The fit's error for a smooth signal decreases like ``dt^(p + 1 - j)`` for derivative j
    (``dt^2`` for snap with a quintic); the not-a-knot ends are one-sided, so the error is
    largest in the first and last few samples. Rounding: derivative j comes from j-th
    differences of the coefficients, so it carries an absolute rounding error of roughly
    ``1e-16 max|q| / dt^j`` (in float64): about ``1e-4 max|q|`` per s^4 for snap at dt = 1 ms.

    Args:
        num_samples: T >= degree + 1.
        dt: sample step (> 0, finite).
        degree: odd spline degree >= 5 (a snap needs degree >= 5 to be non-trivial).

    Raises:
        ValueError: bad arguments.
    """

    def __init__(self, num_samples: int, dt: float, degree: int = 5) -> None:
        if isinstance(degree, bool) or not isinstance(degree, int) or degree < 5 or degree % 2 == 0:
            raise ValueError(f"spline degree must be an odd integer >= 5, got {degree!r}")
        if not isinstance(num_samples, int) or num_samples < degree + 1:
            raise ValueError(
                f"a degree-{degree} interpolating spline needs at least {degree + 1} samples per "
                f"trajectory, got {num_samples}"
            )
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive finite number, got {dt!r}")
        self.num_samples, self.dt, self.degree = num_samples, float(dt), degree
        p, n = degree, num_samples
        # times as i * dt exactly (not a cumulative sum), so knots and samples coincide bitwise
        x = np.arange(n, dtype=np.float64) * self.dt
        half = (p - 1) // 2
        knots = np.concatenate(
            [np.full(p + 1, x[0]), x[half + 1 : n - half - 1], np.full(p + 1, x[-1])]
        )
        self.times = x
        self.knots = knots
        first, vals = _basis_nonzero(knots, p, x)
        # banded collocation matrix: A[i, first_i + r] = B_(first_i + r)(x_i)
        cols = first[:, None] + np.arange(p + 1)
        self._lower = int(np.max(np.arange(n)[:, None] - np.where(vals != 0, cols, n)).clip(0))
        self._upper = int(np.max(np.where(vals != 0, cols, -1) - np.arange(n)[:, None]).clip(0))
        lo, up = self._lower, self._upper
        band = np.zeros((n, lo + up + 1))  # band[i, lo + c - i] = A[i, c]
        rows = np.arange(n)
        for r in range(p + 1):
            nz = vals[:, r] != 0  # exact zeros (a B-spline vanishing at a knot) may lie outside
            band[rows[nz], lo + cols[nz, r] - rows[nz]] = vals[nz, r]
        for i in range(n):  # Doolittle LU in the band, no pivoting (total positivity)
            piv = band[i, lo]
            if not abs(piv) > 0.0:
                raise ValueError("singular spline collocation matrix (internal error)")
            for r in range(i + 1, min(i + lo, n - 1) + 1):
                f = band[r, lo + i - r] / piv
                band[r, lo + i - r] = f
                if f != 0.0:
                    hi = min(i + up, n - 1)
                    band[r, lo + i + 1 - r : lo + hi + 1 - r] -= (
                        f * band[i, lo + 1 : lo + hi + 1 - i]
                    )
        self._band = band
        # evaluation tables for s^(j) at the samples: degree p - j, knots knots[j:len-j]
        self._eval: list[tuple[np.ndarray, np.ndarray]] = []
        self._diff_scale: list[np.ndarray] = []
        for j in range(p):
            kn = knots[j : len(knots) - j]
            self._eval.append(_basis_nonzero(kn, p - j, x))
            # coefficients of s^(j+1): (p - j) (c_(i+1) - c_i) / (kn[i+p-j+1] - kn[i+1])
            m = n - j
            self._diff_scale.append((p - j) / (kn[p - j + 1 : p - j + m] - kn[1:m]))

    def coefficients(self, y: np.ndarray) -> np.ndarray:
        """B-spline coefficients of the interpolant of each column.

        Args:
            y: (T, M) float64 samples, one column per signal.

        Returns:
            (T, M) coefficients (one B-spline per row).
        """
        n, lo, up = self.num_samples, self._lower, self._upper
        y = np.asarray(y, dtype=np.float64)
        if y.ndim != 2 or y.shape[0] != n:
            raise ValueError(f"y must have shape ({n}, M), got {y.shape}")
        band = self._band
        # forward sweep with the unit lower factor, then back sweep with the upper factor; each
        # step is one small (band) @ (band, M) product over all columns at once. numpy, not
        # torch: these are T tiny ops per chunk, and numpy's per-call overhead is ~10x smaller.
        z = np.empty_like(y)
        for i in range(n):
            k0 = max(0, i - lo)
            z[i] = y[i] - band[i, lo + k0 - i : lo] @ z[k0:i] if k0 < i else y[i]
        c = np.empty_like(y)
        for i in range(n - 1, -1, -1):
            k1 = min(n, i + up + 1)
            acc = z[i] - band[i, lo + 1 : lo + k1 - i] @ c[i + 1 : k1] if k1 > i + 1 else z[i]
            c[i] = acc / band[i, lo]
        return c

    def derivatives(self, y: np.ndarray, order: int = _ORDER) -> np.ndarray:
        """Value and derivatives 1..order of the interpolant at the samples.

        Args:
            y: (T, M) samples (float64; computed in float64 whatever the input dtype).
            order: highest derivative (<= degree).

        Returns:
            (order + 1, T, M) float64: slot j is the j-th time derivative (not a Taylor
            coefficient).
        """
        if not 0 <= order <= self.degree:
            raise ValueError(f"order must be in [0, {self.degree}], got {order}")
        y = np.asarray(y, dtype=np.float64)
        c = self.coefficients(y)
        out = np.empty((order + 1,) + y.shape)
        out[0] = y  # the spline interpolates: s(t_i) = y_i up to rounding of the solve
        for j in range(1, order + 1):
            c = np.diff(c, axis=0) * self._diff_scale[j - 1][:, None]
            first, vals = self._eval[j]
            acc = vals[:, 0, None] * c[first]
            for r in range(1, vals.shape[1]):
                acc += vals[:, r, None] * c[first + r]
            out[j] = acc
        return out

    def describe(self) -> dict[str, Any]:
        """The fit, for the output: method, degree, end conditions, dt, samples."""
        return {
            "method": "interpolating B-spline",
            "degree": self.degree,
            "end_conditions": "not-a-knot",
            "dt": self.dt,
            "samples": self.num_samples,
            "note": "derivatives are exact derivatives of the fitted spline "
            "(scipy.interpolate.make_interp_spline(t, q, k=degree))",
        }


# ---------------------------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------------------------


def end_link_derivatives(screw_chain: Any, q_derivs: Tensor) -> Tensor:
    """Time derivatives of the end body's origin for joint derivatives at samples.

    Args:
        screw_chain: :class:`torch_hyper.ScrewChain` with the end link's pose as home pose
            (as built by :func:`torch_hyper.pk.screw_chain_from_pk`).
        q_derivs: (K+1, ..., n) joint value and its derivatives 1..K at each sample
            (derivatives, not Taylor coefficients).

    Returns:
        (K+1, ..., 3) the origin's world position and its derivatives 1..K (slot j is
        ``d^j r / dt^j``, in the chain's length unit per s^j).
    """
    order = q_derivs.shape[0] - 1
    fact = torch.tensor(
        [float(math.factorial(j)) for j in range(order + 1)],
        dtype=q_derivs.dtype,
        device=q_derivs.device,
    ).reshape((-1,) + (1,) * (q_derivs.ndim - 1))
    state = screw_chain.hyper_state_coeffs(q_derivs / fact)
    # eq. (45): the origin's hyper position is h [r; 1] with r the plain current position
    pc = state.point(state.translation).coeffs
    return pc * fact


def _peak_rms(dr: Tensor) -> tuple[Tensor, Tensor]:
    """(K+1, c, T, 3) derivatives -> peak and RMS of the norms of orders 1..K, each (c, K)."""
    norms = torch.linalg.vector_norm(dr[1:], dim=-1)  # (K, c, T)
    peak = norms.amax(dim=-1).T
    rms = norms.square().mean(dim=-1).sqrt().T
    return peak, rms


# ---------------------------------------------------------------------------------------------
# Input
# ---------------------------------------------------------------------------------------------


@dataclass
class ProfileInput:
    """A validated trajectory file.

    Attributes:
        path: the file.
        q: (N, T, n) joint values (numpy, file dtype).
        derivs: the four (N, T, n) arrays qd..qdddd, or None (then ``dt`` is set and the samples
            are fitted).
        dt: uniform sample step, or None.
        times: (N, T) sample times for plots, or None (then plots use the sample index).
    """

    path: str
    q: np.ndarray
    derivs: list[np.ndarray] | None
    dt: float | None
    times: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        """(N, T, n)."""
        n, t, j = self.q.shape
        return int(n), int(t), int(j)


def _fail(path: str, msg: str) -> InputError:
    return InputError(f"{path}: {msg}")


def _check_array(path: str, name: str, a: Any, shape: tuple[int, ...] | None) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype.kind not in "fiu":
        raise _fail(path, f"array {name!r} must be numeric, got dtype {a.dtype}")
    if a.ndim != 3:
        raise _fail(path, f"array {name!r} must have shape (N, T, n), got {a.shape}")
    if shape is not None and a.shape != shape:
        raise _fail(path, f"array {name!r} has shape {a.shape}, but 'q' has shape {shape}")
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a)
        if bad.any():
            i = tuple(int(v) for v in np.argwhere(bad)[0])
            raise _fail(
                path,
                f"array {name!r} has {int(bad.sum())} non-finite values (NaN/inf), first at "
                f"[trajectory {i[0]}, sample {i[1]}, joint {i[2]}]",
            )
    return a


def _check_dt(path: str, value: Any) -> float:
    a = np.asarray(value)
    if a.size != 1 or a.dtype.kind not in "fiu":
        raise _fail(path, f"'dt' must be a single number, got shape {a.shape} dtype {a.dtype}")
    dt = float(a.reshape(()))
    if not (math.isfinite(dt) and dt > 0):
        raise _fail(path, f"'dt' must be positive and finite, got {dt}")
    return dt


def _load_npz(path: str) -> ProfileInput:
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise _fail(path, f"not a readable .npz file ({exc.__class__.__name__}: {exc})") from None
    if "q" not in arrays:
        raise _fail(path, f"no array 'q' (N, T, n); arrays in the file: {sorted(arrays)}")
    q = _check_array(path, "q", arrays["q"], None)
    present = [k for k in _DERIV_NAMES if k in arrays]
    dt = _check_dt(path, arrays["dt"]) if "dt" in arrays else None
    derivs = None
    if present:
        missing = [k for k in _DERIV_NAMES if k not in arrays]
        if missing:
            raise _fail(
                path,
                f"has {', '.join(present)} but not {', '.join(missing)}: give all four "
                "derivative arrays qd, qdd, qddd, qdddd, or only 'q' and 'dt'",
            )
        derivs = [_check_array(path, k, arrays[k], q.shape) for k in _DERIV_NAMES]
    elif dt is None:
        raise _fail(
            path,
            "needs either 'dt' (a scalar: uniform samples, fitted by a spline) or the "
            f"derivative arrays qd, qdd, qddd, qdddd; arrays in the file: {sorted(arrays)}",
        )
    times = None
    if dt is not None:
        times = np.broadcast_to(np.arange(q.shape[1]) * dt, q.shape[:2])
    return ProfileInput(path, q, derivs, dt, times)


def _load_csv(path: str) -> ProfileInput:
    try:
        with open(path, newline="") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    except FileNotFoundError:
        raise _fail(path, "no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise _fail(path, f"not a readable CSV file ({exc.__class__.__name__}: {exc})") from None
    if not rows:
        raise _fail(path, "empty CSV file (expected a header line traj,t,q0,q1,...)")
    header = [h.strip() for h in rows[0]]
    if header[:2] != ["traj", "t"]:
        raise _fail(path, f"the header must start with 'traj,t', got {','.join(header[:2])!r}")
    qcols = [h for h in header if h.startswith("q") and h[1:].isdigit()]
    n = len(qcols)
    if n == 0 or qcols != [f"q{i}" for i in range(n)]:
        raise _fail(path, "the header must name joint columns q0, q1, ..., q{n-1} in order")
    groups = {name: [f"{name}{i}" for i in range(n)] for name in _DERIV_NAMES}
    present = [k for k in _DERIV_NAMES if groups[k][0] in header]
    expected = ["traj", "t"] + qcols + [c for k in present for c in groups[k]]
    if header != expected:
        raise _fail(
            path,
            f"unexpected columns: expected {','.join(expected)!s} (derivative groups qd, qdd, "
            "qddd, qdddd each with one column per joint), got " + ",".join(header),
        )
    if present and len(present) != len(_DERIV_NAMES):
        missing = [k for k in _DERIV_NAMES if k not in present]
        raise _fail(path, f"has columns {present} but not {missing}: give all four or none")
    body = rows[1:]
    if not body:
        raise _fail(path, "no data rows after the header")
    for lineno, r in enumerate(body, start=1):
        if len(r) != len(header):
            raise _fail(
                path,
                f"data row {lineno} (after the header) has {len(r)} fields, "
                f"the header has {len(header)}",
            )
    try:
        data = np.array(body, dtype=np.float64)
    except ValueError as exc:
        raise _fail(path, f"non-numeric value in the data ({exc})") from None
    traj = data[:, 0]
    if not np.all(np.isfinite(traj)) or np.any(traj != np.round(traj)):
        raise _fail(path, "column 'traj' must hold integer trajectory ids")
    starts = np.flatnonzero(np.r_[True, traj[1:] != traj[:-1]])
    ids = traj[starts]
    if len(np.unique(ids)) != len(ids):
        raise _fail(path, "the rows of each trajectory must be contiguous (an id appears twice)")
    lengths = np.diff(np.r_[starts, len(traj)])
    if np.any(lengths != lengths[0]):
        raise _fail(
            path, f"trajectories have different numbers of samples ({sorted(set(lengths))})"
        )
    nt = int(lengths[0])
    cube = data.reshape(len(ids), nt, len(header))
    t = cube[:, :, 1]
    if not np.all(np.isfinite(t)):
        raise _fail(path, "column 't' has non-finite values")
    q = _check_array(path, "q", cube[:, :, 2 : 2 + n], None)
    derivs = None
    dt = None
    if present:
        derivs = [
            _check_array(path, k, cube[:, :, 2 + n * (i + 1) : 2 + n * (i + 2)], q.shape)
            for i, k in enumerate(_DERIV_NAMES)
        ]
    else:
        if nt < 2:
            raise _fail(path, "a spline fit needs at least 2 samples per trajectory")
        steps = np.diff(t, axis=1)
        dt = float(steps[0, 0])
        if not dt > 0 or np.max(np.abs(steps - dt)) > 1e-9 * max(1.0, abs(t).max()):
            raise _fail(
                path,
                "without derivative columns the times must be one uniform grid (the same step "
                "for every trajectory); give qd..qdddd columns for other time grids",
            )
    return ProfileInput(path, q, derivs, dt, t)


def load_input(path: str | os.PathLike[str], num_joints: int | None = None) -> ProfileInput:
    """Read and validate a trajectory file (.npz or .csv, layouts in the module docstring).

    Args:
        path: the file.
        num_joints: the robot's joint count n, checked against the file when given.

    Returns:
        :class:`ProfileInput`.

    Raises:
        InputError: (a ValueError) a malformed file, missing arrays, wrong joint count, shape
            mismatch or non-finite values; the message starts with the file name.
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


# ---------------------------------------------------------------------------------------------
# Batched computation
# ---------------------------------------------------------------------------------------------


@dataclass
class ProfileResult:
    """Output of :func:`profile`.

    Attributes:
        peak: (N, 4) peak norms of velocity, acceleration, jerk, snap per trajectory.
        rms: (N, 4) RMS norms.
        fit: description of how joint derivatives were obtained.
        curves: trajectory index -> (4, T) norms at every sample (for the trajectories asked
            for in ``keep``).
    """

    peak: np.ndarray
    rms: np.ndarray
    fit: dict[str, Any]
    curves: dict[int, np.ndarray] = field(default_factory=dict)


def _copy_chain(chain: Any) -> Any:
    """A ScrewChain with the same screws and its own caches (one per worker thread)."""
    return type(chain)(chain.axes, chain.points, chain.joint_types, home=chain.home)


def profile(
    screw_chain: Any,
    data: ProfileInput,
    *,
    chunk: int | None = None,
    threads: int = 1,
    spline_degree: int = 5,
    dtype: torch.dtype = torch.float64,
    keep: Sequence[int] = (),
    progress: Callable[[int], None] | None = None,
) -> ProfileResult:
    """Peak and RMS end-link velocity, acceleration, jerk and snap of every trajectory.

    Algorithm, per chunk of trajectories (memory bounded by the chunk size):

    1. Joint derivatives 1..4 at the samples: the given arrays, or the exact derivatives of the
       interpolating spline of each trajectory and joint (:class:`InterpolatingSpline`).
    2. Their Taylor coefficients through the chain's Theorem-2 product (eq. (48)) and the
       end link origin's hyper position (eq. (45)): its derivatives 1..4 at every sample.
    3. Norms; peak and RMS over the samples.

    Chunks are shared out among ``threads`` worker threads (torch ops release the GIL), each
    with its own copy of the chain's caches. Torch's intra-op parallelism is set to one thread
    while this runs (and restored after): the kernels are many small elementwise ops, for which
    OpenMP's fork-join costs more than it gains, and on a loaded machine its spinning threads
    made the Theorem-2 product 100x slower in a measurement here.

    Args:
        screw_chain: :class:`torch_hyper.ScrewChain` of the robot, home pose at the end link.
        data: validated input (:func:`load_input`).
        chunk: trajectories per chunk (default: about 32768 samples per chunk).
        threads: worker threads (>= 1).
        spline_degree: degree of the fit when ``data`` has no derivative arrays.
        dtype: computation dtype.
        keep: trajectory indices whose per-sample norms to return (for plots).
        progress: called with the number of trajectories finished after each chunk.

    Returns:
        :class:`ProfileResult`.

    Raises:
        ValueError: bad arguments (``chunk`` or ``threads`` < 1, an index in ``keep`` out of
            range, too few samples for the spline).
    """
    n_traj, n_t, n_j = data.shape
    if n_j != screw_chain.dof:
        raise ValueError(f"trajectories have {n_j} joints, the chain has {screw_chain.dof}")
    if chunk is None:
        chunk = max(1, _CHUNK_SAMPLES // max(1, n_t))
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk must be a positive integer, got {chunk!r}")
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be a positive integer, got {threads!r}")
    keep_set = set()
    for i in keep:
        if not -n_traj <= i < n_traj:
            raise ValueError(f"trajectory index {i} out of range for {n_traj} trajectories")
        keep_set.add(i % n_traj)
    spline = None
    if data.derivs is None:
        if data.dt is None:
            raise ValueError("data has neither derivative arrays nor dt")
        spline = InterpolatingSpline(n_t, data.dt, spline_degree)
        fit = spline.describe()
    else:
        fit = {"method": "given derivatives", "arrays": list(_DERIV_NAMES)}
    peak = np.zeros((n_traj, _ORDER))
    rms = np.zeros((n_traj, _ORDER))
    curves: dict[int, np.ndarray] = {}
    spans = [(b0, min(b0 + chunk, n_traj)) for b0 in range(0, n_traj, chunk)]

    def work(b0: int, b1: int, chain: Any) -> int:
        c = b1 - b0
        if spline is None:
            arrays = [data.q] + (data.derivs or [])
            qd = torch.stack([torch.as_tensor(np.asarray(a[b0:b1]), dtype=dtype) for a in arrays])
        else:
            # (c, T, n) -> (T, c * n): one spline solve for every trajectory and joint
            y = np.asarray(data.q[b0:b1], dtype=np.float64).transpose(1, 0, 2).reshape(n_t, -1)
            d = spline.derivatives(y, _ORDER).reshape(_ORDER + 1, n_t, c, n_j)
            qd = torch.as_tensor(d.transpose(0, 2, 1, 3), dtype=dtype)
        with torch.no_grad():
            dr = end_link_derivatives(chain, qd)
        pk_, rm_ = _peak_rms(dr)
        peak[b0:b1] = pk_.to(torch.float64).numpy()
        rms[b0:b1] = rm_.to(torch.float64).numpy()
        for i in keep_set:
            if b0 <= i < b1:
                norms = torch.linalg.vector_norm(dr[1:, i - b0], dim=-1)
                curves[i] = norms.to(torch.float64).numpy()
        return c

    if threads == 1 or len(spans) == 1:
        with _intra_op_threads(1):
            for b0, b1 in spans:
                done = work(b0, b1, screw_chain)
                if progress is not None:
                    progress(done)
    else:
        chains = [_copy_chain(screw_chain) for _ in range(threads)]
        # each worker owns one chain copy: its Theorem-2 buffer cache is not shared
        pending = list(reversed(spans))

        def worker(k: int) -> None:
            while True:
                try:
                    b0, b1 = pending.pop()  # list.pop is atomic under the GIL
                except IndexError:
                    return
                try:
                    done = work(b0, b1, chains[k])
                except BaseException:
                    pending.clear()  # stop the other workers early; the error is re-raised
                    raise
                if progress is not None:
                    progress(done)

        with _intra_op_threads(1), concurrent.futures.ThreadPoolExecutor(threads) as pool:
            for f in [pool.submit(worker, k) for k in range(threads)]:
                f.result()
    return ProfileResult(peak, rms, fit, curves)


@contextlib.contextmanager
def _intra_op_threads(n: int) -> Iterator[None]:
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


# ---------------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------------


def _atomic_write(path: str, write: Callable[[Any], None], binary: bool = False) -> None:
    """Write through a temporary file in the same directory, then rename it into place."""
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb" if binary else "w", newline=None if binary else "") as fh:
            write(fh)
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _json_doc(result: ProfileResult, meta: dict[str, Any]) -> dict[str, Any]:
    trajs = [
        {
            name: {"peak": float(result.peak[i, j]), "rms": float(result.rms[i, j])}
            for j, name in enumerate(QUANTITIES)
        }
        for i in range(result.peak.shape[0])
    ]
    return {**meta, "fit": result.fit, "units": dict(_UNITS), "trajectories": trajs}


def _write_csv(fh: Any, result: ProfileResult, meta: dict[str, Any]) -> None:
    fh.write(f"# torch-hyper profile: {json.dumps(meta)}\n")
    fh.write(f"# fit: {json.dumps(result.fit)}\n")
    fh.write("# units: " + ", ".join(f"{k} {v}" for k, v in _UNITS.items()) + "\n")
    w = csv.writer(fh, lineterminator="\n")
    w.writerow(["index"] + [f"{q}_{s}" for q in QUANTITIES for s in ("peak", "rms")])
    for i in range(result.peak.shape[0]):
        row = [str(i)]
        for j in range(_ORDER):
            row += [repr(float(result.peak[i, j])), repr(float(result.rms[i, j]))]
        w.writerow(row)


def _plot(path: str, result: ProfileResult, data: ProfileInput, indices: Sequence[int]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(_ORDER, 1, figsize=(7, 9), sharex=True)
    n_traj = data.shape[0]
    for i in indices:
        k = i % n_traj
        curve = result.curves[k]
        x = data.times[k] if data.times is not None else np.arange(curve.shape[1])
        for j, ax in enumerate(axes):
            ax.plot(x, curve[j], label=f"trajectory {k}")
    for j, ax in enumerate(axes):
        ax.set_ylabel(f"|{QUANTITIES[j]}| [{_UNITS[QUANTITIES[j]]}]")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]" if data.times is not None else "sample")
    axes[0].legend(fontsize="small")
    fig.suptitle(f"end-link origin, fit: {result.fit['method']}", fontsize="medium")
    fig.tight_layout()
    _atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=110), binary=True)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def add_parser(sub: Any) -> None:
    """Add the ``profile`` sub-command to argparse sub-parsers."""
    from .cli import int_arg  # the command-line layer; cli imports this module lazily

    p = sub.add_parser(
        "profile",
        help="end-effector velocity/acceleration/jerk/snap peak and RMS of many trajectories",
        description=(
            "For every joint trajectory in --input (.npz with q (N,T,n) and dt or qd..qdddd; or "
            "CSV traj,t,q0..,[qd0..,qdd0..,qddd0..,qdddd0..]), print the peak and RMS norms of "
            "the velocity, acceleration, jerk and snap of the end link's origin (world frame, "
            "URDF units m/s^j). Sampled input is fitted by an interpolating B-spline (degree 5, "
            "not-a-knot); the derivatives are exact for the spline (or the given derivatives)."
        ),
    )
    robot = p.add_mutually_exclusive_group(required=True)
    robot.add_argument("--urdf", metavar="FILE", help="URDF of the robot (needs --end-link)")
    robot.add_argument("--robot", choices=("iiwa7",), help="a robot shipped with torch_hyper")
    p.add_argument("--end-link", metavar="NAME", help="end link of the serial chain (URDF link)")
    p.add_argument("--input", required=True, metavar="FILE", help="trajectories, .npz or .csv")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print JSON on stdout (default CSV)")
    out.add_argument(
        "--output", metavar="FILE", help="write to FILE (.json or .csv by suffix) instead"
    )
    p.add_argument("--plot", metavar="FILE.png", help="PNG plot of chosen trajectories' norms")
    p.add_argument(
        "--plot-index",
        type=int,
        nargs="+",
        default=[0],
        metavar="I",
        help="trajectory indices to plot (default 0)",
    )
    p.add_argument(
        "--chunk",
        type=int_arg("chunk"),
        metavar="N",
        help=f"trajectories per chunk (default about {_CHUNK_SAMPLES} samples per chunk)",
    )
    p.add_argument(
        "--threads", type=int_arg("threads"), default=1, metavar="N", help="worker threads"
    )
    p.add_argument(
        "--spline-degree",
        type=int,
        default=5,
        metavar="P",
        help="degree of the interpolating spline for sampled input (odd, >= 5; default 5)",
    )
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    prog = p.add_mutually_exclusive_group()
    prog.add_argument(
        "--progress", dest="progress", action="store_true", default=None, help="progress bar"
    )
    prog.add_argument(
        "--no-progress", dest="progress", action="store_false", help="no progress bar"
    )
    p.set_defaults(func=run_profile)


def _load_robot(args: argparse.Namespace) -> tuple[Any, dict[str, Any]]:
    from .cli import UsageError
    from .pk import build_serial_chain_from_urdf, screw_chain_from_pk

    if args.robot is not None:
        if args.end_link is not None:
            raise UsageError("--end-link goes with --urdf; --robot iiwa7 ends at iiwa_link_ee")
        from .robots import iiwa7

        model = iiwa7()
        chain, screw, end = model.chain, model.screw_chain, "iiwa_link_ee"
        source = {"robot": "iiwa7"}
    else:
        if args.end_link is None:
            raise UsageError("--urdf needs --end-link NAME")
        try:
            text = Path(args.urdf).read_text()
        except OSError as exc:
            raise UsageError(f"{args.urdf}: cannot read the URDF ({exc.strerror or exc})") from None
        except UnicodeDecodeError as exc:
            raise UsageError(f"{args.urdf}: cannot read the URDF ({exc})") from None
        try:
            chain = build_serial_chain_from_urdf(text, args.end_link, dtype=torch.float64)
            screw = screw_chain_from_pk(chain)
        except Exception as exc:  # pk's parser raises many types (XML, KeyError, ...)
            msg = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
            raise UsageError(f"{args.urdf}: cannot build a serial chain: {msg}") from None
        end = args.end_link
        source = {"urdf": str(args.urdf)}
    names = list(chain.get_joint_parameter_names())
    return screw, {**source, "end_link": end, "joints": names}


def run_profile(args: argparse.Namespace) -> int:
    """``torch-hyper profile``: see the module docstring."""
    from .cli import UsageError

    screw, meta = _load_robot(args)
    if args.output is not None and Path(args.output).suffix.lower() not in (".json", ".csv"):
        raise UsageError(f"--output {args.output}: the file name must end in .json or .csv")
    for opt, target in (("--output", args.output), ("--plot", args.plot)):
        # checked before the (possibly long) computation, not after it
        if target is not None:
            parent = Path(target).parent
            if not parent.is_dir() or not os.access(parent, os.W_OK):
                raise UsageError(f"{opt} {target}: directory {str(parent)!r} is not writable")
    if args.plot is not None:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            raise UsageError("--plot needs matplotlib (pip install 'torch_hyper[plot]')") from None
    try:
        data = load_input(args.input, screw.dof)
    except InputError as exc:
        raise UsageError(str(exc)) from None
    n_traj, n_t, _ = data.shape
    if data.derivs is None:
        try:
            InterpolatingSpline(n_t, data.dt or 1.0, args.spline_degree)
        except ValueError as exc:
            raise UsageError(f"{args.input}: {exc}") from None
    keep: list[int] = []
    if args.plot is not None:
        for i in args.plot_index:
            if not -n_traj <= i < n_traj:
                raise UsageError(
                    f"--plot-index {i} out of range: {args.input} has {n_traj} trajectories"
                )
        keep = list(args.plot_index)
    show = sys.stderr.isatty() if args.progress is None else args.progress
    bar = None
    if show:
        try:
            from tqdm import tqdm

            bar = tqdm(total=n_traj, unit="traj", file=sys.stderr, desc="profile")
        except ImportError:  # tqdm is optional (extra "progress")
            bar = None
    try:
        result = profile(
            screw,
            data,
            chunk=args.chunk,
            threads=args.threads,
            spline_degree=args.spline_degree,
            dtype=getattr(torch, args.dtype),
            keep=keep,
            progress=bar.update if bar is not None else None,
        )
    finally:
        if bar is not None:
            bar.close()
    meta = {"input": str(args.input), **meta, "dtype": args.dtype}
    # all computing is done before anything is written
    if args.plot is not None:
        _plot(args.plot, result, data, keep)
    if args.json:
        print(json.dumps(_json_doc(result, meta), indent=1))
    elif args.output is not None:
        if Path(args.output).suffix.lower() == ".json":
            doc = _json_doc(result, meta)
            _atomic_write(args.output, lambda fh: json.dump(doc, fh, indent=1))
        else:
            _atomic_write(args.output, lambda fh: _write_csv(fh, result, meta))
    else:
        _write_csv(sys.stdout, result, meta)
    return 0
