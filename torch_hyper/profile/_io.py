"""Trajectory files for ``torch-hyper profile``: validated, read in bounded pieces.

Layouts (``--input``):

* ``.npz`` with ``q`` (N, T, n) joint values [rad or m] and either ``dt`` (a scalar: samples on
  the uniform grid ``t_i = i dt``, fitted by :class:`~torch_hyper.profile.InterpolatingSpline`)
  or all of ``qd``, ``qdd``, ``qddd``, ``qdddd`` (each (N, T, n): the joint velocity .. snap at
  the samples, used as given; ``dt``, when also present, only labels the time axis of plots).
* ``.csv``: one row per sample, a header line naming the columns, ``#`` lines ignored::

      traj,t,q0,q1,...,q{n-1}[,qd0,...,qd{n-1},qdd0,...,qddd0,...,qdddd0,...]

  ``traj`` is an integer trajectory id (magnitude below 2^53); the rows of one trajectory are
  contiguous, in time order, and every trajectory has the same number T of rows. Outputs
  refer to a trajectory by its position in the file, in the order of first appearance
  (``index``, ``--plot-index``), not by its id; the ids are carried alongside
  (:attr:`ProfileInput.ids`: ``"traj"`` in JSON, a ``# traj`` line in CSV output, the plot's
  legend, error messages; layouts in :mod:`torch_hyper.profile._write`). With only the ``q``
  columns the times must form one uniform grid (the same step for all trajectories, start
  arbitrary; every step within a relative ``1e-6`` of the grid step, plus the rounding of the
  time stamps themselves) and are fitted; with all four derivative groups the derivatives are
  used as given and ``t`` only labels plots.

Nothing is loaded whole: the arrays of an ``.npz`` (members stored uncompressed, as
``np.savez`` writes them) are read in place, slice by slice; compressed members and CSV rows
are first copied, in blocks, to an anonymous temporary file (float64 rows for CSV) and read from
there. Validation (shapes, non-finite values, the time grid) also runs in blocks.
"""

from __future__ import annotations

import os
from pathlib import Path

from ._arrays import DERIV_NAMES as DERIV_NAMES
from ._arrays import FileArray as FileArray
from ._arrays import InputError as InputError
from ._arrays import ProfileInput as ProfileInput
from ._arrays import blocks as blocks
from ._arrays import fail
from ._csv import load_csv
from ._npz import load_npz

__all__ = ["DERIV_NAMES", "FileArray", "InputError", "ProfileInput", "blocks", "load_input"]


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
        data = load_npz(p)
    elif suffix == ".csv":
        data = load_csv(p)
    else:
        raise fail(p, f"unknown input format {suffix!r}; expected .npz or .csv")
    n_traj, n_t, n_j = data.shape
    if num_joints is not None and n_j != num_joints:
        raise fail(p, f"trajectories have {n_j} joints, the robot has {num_joints}")
    if n_t < 1:
        raise fail(p, "trajectories have no samples (T = 0)")
    return data
