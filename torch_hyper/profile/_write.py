"""Outputs of ``torch-hyper profile``: JSON, CSV and a PNG plot, committed all together.

JSON (``--json`` on stdout, or ``--output FILE.json``)::

    {<meta>..., "fit": {..}, "units": {..}, "trajectories": [{"velocity": {"peak": .., "rms": ..},
     "acceleration": {..}, "jerk": {..}, "snap": {..}}, ...]}

one entry per trajectory in input order; strict JSON (a non-finite number is an error, never
``Infinity``/``NaN``). CSV (default on stdout, or ``--output FILE.csv``): ``#`` header lines
with the robot and the fit, then one row per trajectory, ``index`` its position in the input
(0-based). Units are the URDF's (metres): m/s, m/s^2, m/s^3, m/s^4. RMS is
``sqrt(mean_i |d^j r/dt^j (t_i)|^2)`` over the T samples.

Trajectory ids: every output refers to a trajectory by its position in the input (``index``,
the order of the JSON list, ``--plot-index``). A ``.csv`` input also has ids of its own (its
``traj`` column, in the order of first appearance, not necessarily 0..N-1): they are carried
as ``"traj": <id>`` in every JSON trajectory entry, as the header line
``# traj (ids of the input, row by row): <id>,<id>,...`` of the CSV output (before the column
header) and in the legend of the plot. An ``.npz`` has no ids; its output is unchanged.

Extra metrics (:class:`~torch_hyper.profile.SampleMetric`, e.g. ``--torques``), only when
there are any: in JSON one top-level object per group, ``"<group>": {"columns": [..],
"units": {"<name>": "<unit>", ..}}``, and in every trajectory ``"<group>": {"<name>_peak":
[..], "<name>_rms": [..], ..}`` (one value per column, in ``columns`` order); in CSV the
columns ``<name>_<column>_peak``, ``<name>_<column>_rms`` after the end-link ones and
``<name> <unit>`` appended to the ``# units:`` line. Without extra metrics the output is
exactly the layout above.

Files are rendered into temporary files beside their targets and renamed into place only once
every one of them has been written (:class:`Outputs`), so a failure leaves no output at all.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from ._compute import QUANTITIES, UNITS, ProfileResult
from ._io import ProfileInput

__all__ = [
    "TRAJ_IDS_LINE",
    "Outputs",
    "check_output_path",
    "csv_text",
    "json_doc",
    "json_text",
    "plot",
    "write_csv",
]


#: start of the CSV output's header line with the input's trajectory ids (CSV input only)
TRAJ_IDS_LINE = "# traj (ids of the input, row by row): "


def check_output_path(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` cannot be written, or None: a directory, an existing file without write
    permission, or a directory in which no file can be created (probed with a temporary file).
    """
    target = Path(path)
    if target.is_dir():
        return "is a directory"
    if target.exists() and not os.access(target, os.W_OK):
        return "exists and is not writable"
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        return f"directory {str(parent)!r} does not exist (or is not a directory), not writable"
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        return f"directory {str(parent)!r} is not writable ({exc.strerror or exc})"
    os.close(fd)
    os.unlink(probe)
    return None


class Outputs:
    """Files written all or nothing: :meth:`add` renders each into a temporary file beside its
    target; :meth:`commit` renames them all into place; leaving the ``with`` block without
    :meth:`commit` (an exception) deletes them."""

    def __init__(self) -> None:
        self._pending: list[tuple[str, Path]] = []

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, *exc: object) -> None:
        for tmp, _ in self._pending:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self._pending.clear()

    def add(self, path: str | os.PathLike[str], write: Callable[[Any], None], binary: bool) -> None:
        """Render one file through ``write(fh)`` into a temporary file beside ``path``."""
        target = Path(path)
        directory = target.parent if str(target.parent) else Path(".")
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
        self._pending.append((tmp, target))
        with os.fdopen(fd, "wb" if binary else "w", newline=None if binary else "") as fh:
            write(fh)
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)

    def commit(self) -> None:
        """Rename every rendered file into place."""
        for tmp, target in self._pending:
            os.replace(tmp, target)
        self._pending.clear()


def _extras(result: ProfileResult) -> list[tuple[str, str, list[str], str]]:
    """(name, group, column names, unit) of every extra metric, in output order."""
    info = {m.name: m for m in result.metrics}
    out = []
    for key, tables in result.extra.items():
        m = info.get(key)
        cols = list(m.columns) if m else [str(c) for c in range(tables["peak"].shape[1])]
        out.append((key, (m.group if m else None) or key, cols, m.unit if m else ""))
    return out


def json_doc(
    result: ProfileResult, meta: dict[str, Any], ids: Sequence[int] | None = None
) -> dict[str, Any]:
    """The JSON document (layout in the module docstring); ``ids``: the input's trajectory ids
    (:attr:`ProfileInput.ids`), one per trajectory, or None."""
    _check_ids(result, ids)
    extras = _extras(result)
    groups: dict[str, dict[str, Any]] = {}
    for name, group, cols, unit in extras:
        if group in meta or group in ("fit", "units", "trajectories", "traj", *QUANTITIES):
            raise ValueError(f"metric group {group!r} clashes with a key of the document")
        g = groups.setdefault(group, {"columns": cols, "units": {}})
        if g["columns"] != cols:
            raise ValueError(f"metrics of group {group!r} have different columns")
        g["units"][name] = unit
    trajs = []
    for i in range(result.peak.shape[0]):
        entry: dict[str, Any] = {} if ids is None else {"traj": int(ids[i])}
        entry.update(
            {
                name: {"peak": float(result.peak[i, j]), "rms": float(result.rms[i, j])}
                for j, name in enumerate(QUANTITIES)
            }
        )
        for name, group, _, _ in extras:
            tables = result.extra[name]
            values = entry.setdefault(group, {})
            values[f"{name}_peak"] = [float(v) for v in tables["peak"][i]]
            values[f"{name}_rms"] = [float(v) for v in tables["rms"][i]]
        trajs.append(entry)
    return {**meta, "fit": result.fit, "units": dict(UNITS), **groups, "trajectories": trajs}


def _check_ids(result: ProfileResult, ids: Sequence[int] | None) -> None:
    if ids is not None and len(ids) != result.peak.shape[0]:
        raise ValueError(f"{len(ids)} trajectory ids for {result.peak.shape[0]} trajectories")


def json_text(result: ProfileResult, meta: dict[str, Any], ids: Sequence[int] | None = None) -> str:
    """:func:`json_doc` as strict JSON text (``ValueError`` on NaN/inf, never ``Infinity``)."""
    return json.dumps(json_doc(result, meta, ids), indent=1, allow_nan=False)


def write_csv(
    fh: IO[str], result: ProfileResult, meta: dict[str, Any], ids: Sequence[int] | None = None
) -> None:
    """The CSV output (header lines, then one row per trajectory); ``ids`` as in
    :func:`json_doc`, written as a ``# traj`` header line."""
    _check_ids(result, ids)
    fh.write(f"# torch-hyper profile: {json.dumps(meta, allow_nan=False)}\n")
    fh.write(f"# fit: {json.dumps(result.fit, allow_nan=False)}\n")
    extras = _extras(result)
    units = [f"{k} {v}" for k, v in UNITS.items()] + [f"{k} {u}" for k, _, _, u in extras]
    fh.write("# units: " + ", ".join(units) + "\n")
    if ids is not None:
        fh.write(f"{TRAJ_IDS_LINE}{','.join(str(int(v)) for v in ids)}\n")
    w = csv.writer(fh, lineterminator="\n")
    head = ["index"] + [f"{q}_{s}" for q in QUANTITIES for s in ("peak", "rms")]
    for key, _, cols, _ in extras:
        head += [f"{key}_{c}_{s}" for c in cols for s in ("peak", "rms")]
    w.writerow(head)
    for i in range(result.peak.shape[0]):
        row = [str(i)]
        for j in range(len(QUANTITIES)):
            row += [repr(float(result.peak[i, j])), repr(float(result.rms[i, j]))]
        for tables in result.extra.values():
            for c in range(tables["peak"].shape[1]):
                row += [repr(float(tables["peak"][i, c])), repr(float(tables["rms"][i, c]))]
        w.writerow(row)


def csv_text(result: ProfileResult, meta: dict[str, Any], ids: Sequence[int] | None = None) -> str:
    """:func:`write_csv` into a string."""
    buf = io.StringIO(newline="")
    write_csv(buf, result, meta, ids)
    return buf.getvalue()


def plot(fh: IO[bytes], result: ProfileResult, data: ProfileInput, indices: Sequence[int]) -> None:
    """PNG of the per-sample norms of the trajectories ``indices`` (needs matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(QUANTITIES), 1, figsize=(7, 9), sharex=True)
    try:
        n_traj = data.shape[0]
        timed = data.sample_times(0) is not None
        for i in indices:
            k = i % n_traj
            curve = result.curves[k]
            x = data.sample_times(k)
            x = np.arange(curve.shape[1]) if x is None else x
            for j, ax in enumerate(axes):
                ax.plot(x, curve[j], label=data.label(k))
        for j, ax in enumerate(axes):
            ax.set_ylabel(f"|{QUANTITIES[j]}| [{UNITS[QUANTITIES[j]]}]")
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("t [s]" if timed else "sample")
        axes[0].legend(fontsize="small")
        fig.suptitle(f"end-link origin, fit: {result.fit['method']}", fontsize="medium")
        fig.tight_layout()
        fig.savefig(fh, format="png", dpi=110)
    finally:
        plt.close(fig)
