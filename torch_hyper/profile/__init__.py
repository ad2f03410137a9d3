"""End-effector velocity, acceleration, jerk and snap of many joint trajectories.

The library behind ``torch-hyper profile``: given a serial robot and a file of joint
trajectories, the norms of the first four time derivatives of the end link's origin (world
frame) at every sample, and their peak and RMS per trajectory. The derivatives are exact for the
joint motion given: the joint series at every sample goes through the Theorem-2 product of
:class:`torch_hyper.ScrewChain` (paper eq. (48)), whose screws come from the URDF through
:func:`torch_hyper.pk.screw_chain_from_pk`. Joints are in the order of the pk serial chain
(``chain.get_joint_parameter_names()``).

Modules, in data-flow order:

* :mod:`._io`: input files (layouts; :func:`load_input`), read by :mod:`._npz` and
  :mod:`._csv` into the bounded-slice arrays of :mod:`._arrays`;
* :mod:`._fit`: joint derivatives from samples (interpolating spline, scipy);
* :mod:`._compute`: tiles -> end-link derivatives -> peak / RMS (and extra metrics);
* :mod:`._torques`: joint torques and torque rates as extra metrics (``--torques``);
* :mod:`._write`: JSON / CSV / PNG, written all or nothing.
"""

from ._compute import QUANTITIES as QUANTITIES
from ._compute import UNITS as UNITS
from ._compute import NonFiniteResultError as NonFiniteResultError
from ._compute import ProfileResult as ProfileResult
from ._compute import SampleMetric as SampleMetric
from ._compute import end_link_derivatives as end_link_derivatives
from ._compute import profile as profile
from ._fit import InterpolatingSpline as InterpolatingSpline
from ._io import InputError as InputError
from ._io import ProfileInput as ProfileInput
from ._io import load_input as load_input
from ._torques import TORQUE_GROUP as TORQUE_GROUP
from ._torques import TORQUE_UNITS as TORQUE_UNITS
from ._torques import torque_metrics as torque_metrics
from ._write import Outputs as Outputs
from ._write import check_output_path as check_output_path
from ._write import csv_text as csv_text
from ._write import json_doc as json_doc
from ._write import json_text as json_text
from ._write import plot as plot
from ._write import write_csv as write_csv

__all__ = [
    "QUANTITIES",
    "UNITS",
    "InputError",
    "InterpolatingSpline",
    "NonFiniteResultError",
    "Outputs",
    "ProfileInput",
    "ProfileResult",
    "SampleMetric",
    "TORQUE_GROUP",
    "TORQUE_UNITS",
    "check_output_path",
    "csv_text",
    "end_link_derivatives",
    "json_doc",
    "json_text",
    "load_input",
    "plot",
    "profile",
    "torque_metrics",
    "write_csv",
]
