"""Peak and RMS of the end link's velocity, acceleration, jerk and snap, in bounded pieces.

The work is cut into tiles of ``chunk`` trajectories x ``window`` samples. Each tile gets its
joint derivatives (given, or from the spline fit of the tile's samples plus a margin, see
:mod:`torch_hyper.profile._fit`), the end link's derivatives through the chain's Theorem-2
product (eq. (48)) and the origin's hyper position (eq. (45)), and then per-sample norms that
are folded into running peaks and sums of squares. Tiles run in order (or on worker threads,
results folded in order), so the numbers do not depend on ``threads``.

Peak memory of :func:`profile`, beyond the input's own arrays when they are in memory (file
input is read tile by tile): about 50 MB of one-time initialisation, plus for each of
``threads`` workers one tile of about ``chunk x (window + 2 margin) x 2.5 kB`` (``window`` =
about 32768 samples / ``chunk``, at least 256; ``margin`` = 60 samples for the quintic fit, 0
with given derivatives), so about 80 MB per thread at the default ``chunk``; plus 80 bytes per
trajectory for the results and 32 bytes per sample for each trajectory kept for a plot. Only
the plotted curves grow with T. Measured: two trajectories of T = 2e5 with ``--chunk 1``,
123 MB peak RSS growth (``tests/test_profile.py`` asserts < 400 MB).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from .._checks import check_positive_int
from .._series import scale_to_coeffs, scale_to_derivatives
from ._fit import ORDER, InterpolatingSpline
from ._io import DERIV_NAMES, ProfileInput

__all__ = [
    "QUANTITIES",
    "UNITS",
    "NonFiniteResultError",
    "ProfileResult",
    "SampleMetric",
    "end_link_derivatives",
    "profile",
]

#: names of the derivatives j = 1..4 of the end link's origin, in output order
QUANTITIES = ("velocity", "acceleration", "jerk", "snap")
UNITS = {"velocity": "m/s", "acceleration": "m/s^2", "jerk": "m/s^3", "snap": "m/s^4"}
#: samples per tile when ``chunk`` is not given (about 50 MB of float64 working memory)
CHUNK_SAMPLES = 32768
_MIN_WINDOW = 256


class NonFiniteResultError(ValueError):
    """A result is NaN or inf (the input's scale or time step overflows float64).

    Attributes:
        index: the first trajectory with a non-finite result (its position in the input).
    """

    def __init__(self, msg: str, index: int = -1) -> None:
        super().__init__(msg)
        self.index = index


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
    state = screw_chain.hyper_state_coeffs(scale_to_coeffs(q_derivs))
    # eq. (45): the origin's hyper position is h [r; 1] with r the plain current position
    return scale_to_derivatives(state.point(state.translation).coeffs)


@dataclass(frozen=True)
class SampleMetric:
    """An extra per-trajectory quantity: non-negative values at every sample, reduced to their
    peak and RMS over the samples like the end link's norms (e.g. joint torques, issue 11).

    Attributes:
        name: key of the metric in the output (CSV columns ``<name>_<column>_peak`` /
            ``_rms``; in JSON one object ``{"peak": [..], "rms": [..]}`` per trajectory, or
            the keys ``<name>_peak`` / ``<name>_rms`` of the object ``group``).
        columns: names of its values at a sample, e.g. joint names.
        unit: unit of the values.
        fn: ``fn(q_derivs, r_derivs) -> (c, W, len(columns))`` from the tile's (K+1, c, W, n)
            joint derivatives and (K+1, c, W, 3) end-link origin derivatives. Metrics are
            called in order, on the tile's thread.
        group: JSON key under which metrics of one group are written together, or None.
    """

    name: str
    columns: tuple[str, ...]
    unit: str
    fn: Callable[[Tensor, Tensor], Tensor]
    group: str | None = None


@dataclass
class ProfileResult:
    """Output of :func:`profile`.

    Attributes:
        peak: (N, 4) peak norms of velocity, acceleration, jerk, snap per trajectory.
        rms: (N, 4) RMS norms.
        fit: description of how joint derivatives were obtained.
        curves: trajectory index -> (4, T) norms at every sample (for the trajectories asked
            for in ``keep``).
        extra: metric name -> ``{"peak": (N, C), "rms": (N, C)}`` for each :class:`SampleMetric`.
        metrics: the :class:`SampleMetric` of each ``extra`` entry, in order (columns, units).
    """

    peak: np.ndarray
    rms: np.ndarray
    fit: dict[str, Any]
    curves: dict[int, np.ndarray] = field(default_factory=dict)
    extra: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    metrics: tuple[SampleMetric, ...] = ()

    def check_finite(self) -> None:
        """Raise :class:`NonFiniteResultError` naming the first trajectory with NaN/inf."""
        tables: list[tuple[str, tuple[str, ...] | None, np.ndarray, np.ndarray]]
        tables = [("", QUANTITIES, self.peak, self.rms)]
        cols = {m.name: m.columns for m in self.metrics}
        tables += [(f"{k} ", cols.get(k), v["peak"], v["rms"]) for k, v in self.extra.items()]
        first = None
        for prefix, names, peak, rms in tables:
            for stat, arr in (("peak", peak), ("rms", rms)):
                bad = np.argwhere(~np.isfinite(arr))
                if len(bad) and (first is None or bad[0][0] < first[0]):
                    i, j = (int(v) for v in bad[0])
                    what = f"{prefix}{names[j] if names else f'column {j}'} {stat}"
                    first = (i, what, float(arr[i, j]))
        if first is not None:
            i, what, value = first
            raise NonFiniteResultError(
                f"trajectory {i}: {what} is {value} (not finite): the joint values, their "
                "derivatives or the time step overflow float64 in this computation; rescale "
                "the input",
                i,
            )


def _copy_chain(chain: Any) -> Any:
    """A ScrewChain with the same screws and its own caches (one per worker thread)."""
    return type(chain)(chain.axes, chain.points, chain.joint_types, home=chain.home)


@contextlib.contextmanager
def _intra_op_threads(n: int) -> Iterator[None]:
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def _tiles(n_traj: int, n_t: int, chunk: int, window: int) -> list[tuple[int, int, int, int]]:
    return [
        (b0, min(b0 + chunk, n_traj), s0, min(s0 + window, n_t))
        for b0 in range(0, n_traj, chunk)
        for s0 in range(0, n_t, window)
    ]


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
    metrics: Sequence[SampleMetric] = (),
    window: int | None = None,
) -> ProfileResult:
    """Peak and RMS end-link velocity, acceleration, jerk and snap of every trajectory.

    Algorithm, per tile of ``chunk`` trajectories x ``window`` samples (memory bound in the
    module docstring):

    1. Joint derivatives 1..4 at the samples: the given arrays, or the exact derivatives of the
       interpolating spline of each trajectory and joint (:class:`InterpolatingSpline`, fitted
       on the tile's samples plus a margin that makes the result the whole trajectory's fit).
    2. Their Taylor coefficients through the chain's Theorem-2 product (eq. (48)) and the
       end link origin's hyper position (eq. (45)): its derivatives 1..4 at every sample.
    3. Norms, folded into the peak and the sum of squares over the samples (RMS at the end).

    Tiles are shared out among ``threads`` worker threads (torch ops release the GIL), each
    with its own copy of the chain's caches; at most ``2 threads`` tiles are in flight. A
    ``KeyboardInterrupt`` cancels the tiles not started and returns after the running ones (at
    most one tile each). Torch's intra-op parallelism is set to one thread while this runs
    (and restored after): the kernels are many small elementwise ops, for which OpenMP's
    fork-join costs more than it gains.

    Args:
        screw_chain: :class:`torch_hyper.ScrewChain` of the robot, home pose at the end link.
        data: validated input (:func:`load_input`), or arrays wrapped in :class:`ProfileInput`.
        chunk: trajectories per tile (default: about 32768 samples per tile).
        threads: worker threads (>= 1).
        spline_degree: degree of the fit when ``data`` has no derivative arrays.
        dtype: computation dtype of the kinematics (norms are accumulated in float64).
        keep: trajectory indices whose per-sample norms to return (for plots).
        progress: called with the number of trajectories finished, as they finish.
        metrics: extra per-sample quantities reduced the same way (:class:`SampleMetric`).
        window: samples per tile (default ``max(256, 32768 // chunk)``).

    Returns:
        :class:`ProfileResult` (call :meth:`ProfileResult.check_finite` before trusting it).

    Raises:
        ValueError: bad arguments (``chunk``, ``threads`` or ``window`` < 1, an index in
            ``keep`` out of range, too few samples for the spline).
    """
    n_traj, n_t, n_j = data.shape
    if n_j != screw_chain.dof:
        raise ValueError(f"trajectories have {n_j} joints, the chain has {screw_chain.dof}")
    if chunk is None:
        chunk = max(1, CHUNK_SAMPLES // max(1, n_t))
    check_positive_int("chunk", chunk)
    check_positive_int("threads", threads)
    if window is None:
        window = max(_MIN_WINDOW, CHUNK_SAMPLES // chunk)
    check_positive_int("window", window)
    names = [m.name for m in metrics]
    for m in metrics:
        if names.count(m.name) > 1 or m.name in QUANTITIES:
            raise ValueError(f"metric name {m.name!r} is used twice (or is an end-link quantity)")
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
        fit = {"method": "given derivatives", "arrays": list(DERIV_NAMES)}
    peak = np.zeros((n_traj, ORDER))
    sumsq = np.zeros((n_traj, ORDER))
    extra = {
        m.name: (np.zeros((n_traj, len(m.columns))), np.zeros((n_traj, len(m.columns))))
        for m in metrics
    }
    curves = {i: np.empty((ORDER, n_t)) for i in sorted(keep_set)}
    local = threading.local()

    def work(tile: tuple[int, int, int, int]) -> tuple[np.ndarray, ...]:
        b0, b1, s0, s1 = tile
        c, w = b1 - b0, s1 - s0
        chain = getattr(local, "chain", None)
        if chain is None:
            chain = local.chain = screw_chain if threads == 1 else _copy_chain(screw_chain)
        if spline is None:
            arrays = [data.q] + (data.derivs or [])
            qd = torch.stack(
                [torch.as_tensor(np.asarray(a[b0:b1, s0:s1]), dtype=dtype) for a in arrays]
            )
        else:
            w0, w1 = spline.window(s0, s1)
            # (c, W, n) -> (W, c * n): one spline fit for every trajectory and joint
            y = np.asarray(data.q[b0:b1, w0:w1], dtype=np.float64)
            y = y.transpose(1, 0, 2).reshape(w1 - w0, -1)
            d = spline.window_derivatives(y, w0, s0, s1, ORDER).reshape(ORDER + 1, w, c, n_j)
            qd = torch.as_tensor(d.transpose(0, 2, 1, 3), dtype=dtype)
        with torch.no_grad():
            dr = end_link_derivatives(chain, qd)
            norms = torch.linalg.vector_norm(dr[1:].to(torch.float64), dim=-1)  # (K, c, W)
            out = [norms.amax(-1).T.numpy(), norms.square().sum(-1).T.numpy(), norms.numpy()]
            for m in metrics:
                v = m.fn(qd, dr).to(torch.float64)  # (c, W, C)
                if tuple(v.shape) != (c, w, len(m.columns)):
                    raise ValueError(
                        f"metric {m.name!r} returned shape {tuple(v.shape)}, expected "
                        f"{(c, w, len(m.columns))}"
                    )
                out += [v.amax(1).numpy(), v.square().sum(1).numpy()]
        return tuple(out)

    def fold(tile: tuple[int, int, int, int], out: tuple[np.ndarray, ...]) -> None:
        b0, b1, s0, s1 = tile
        # np.fmax would drop NaN: keep it, so that check_finite sees it
        peak[b0:b1] = np.maximum(peak[b0:b1], out[0])
        sumsq[b0:b1] += out[1]
        for i in keep_set:
            if b0 <= i < b1:
                curves[i][:, s0:s1] = out[2][:, i - b0]
        for k, m in enumerate(metrics):
            ep, es = extra[m.name]
            ep[b0:b1] = np.maximum(ep[b0:b1], out[3 + 2 * k])
            es[b0:b1] += out[4 + 2 * k]
        if progress is not None and s1 == n_t:
            progress(b1 - b0)

    tiles = _tiles(n_traj, n_t, chunk, window)
    with _intra_op_threads(1):
        if threads == 1 or len(tiles) == 1:
            for tile in tiles:
                fold(tile, work(tile))
        else:
            _run_pool(tiles, work, fold, threads)
    with np.errstate(invalid="ignore", over="ignore"):
        result = ProfileResult(
            peak,
            np.sqrt(sumsq / n_t),
            fit,
            curves,
            {k: {"peak": p, "rms": np.sqrt(s / n_t)} for k, (p, s) in extra.items()},
            tuple(metrics),
        )
    return result


def _run_pool(
    tiles: list[tuple[int, int, int, int]],
    work: Callable[[tuple[int, int, int, int]], tuple[np.ndarray, ...]],
    fold: Callable[[tuple[int, int, int, int], tuple[np.ndarray, ...]], None],
    threads: int,
) -> None:
    """Run ``work`` on ``threads`` threads, at most ``2 threads`` tiles in flight, and fold the
    results in tile order. On any exception (``KeyboardInterrupt`` included) the tiles not
    started are cancelled and the running ones finish before it propagates."""
    pool = concurrent.futures.ThreadPoolExecutor(threads, thread_name_prefix="torch-hyper")
    queue: deque[tuple[tuple[int, int, int, int], concurrent.futures.Future[Any]]] = deque()
    todo = iter(tiles)
    try:
        for tile in todo:
            queue.append((tile, pool.submit(work, tile)))
            if len(queue) >= 2 * threads:
                head, fut = queue.popleft()
                fold(head, fut.result())
        while queue:
            head, fut = queue.popleft()
            fold(head, fut.result())
    finally:
        for _, fut in queue:
            fut.cancel()
        pool.shutdown(wait=True, cancel_futures=True)
