"""Joint trajectories that take hyper time and return hyper joint values.

Every family here is a callable ``q = traj(t)``:

* ``t`` a :class:`~torch_hyper.HyperTensor` of shape ``(...)`` (usually
  ``torch_hyper.variable(times, K)``, i.e. ``t0 + e``) gives a HyperTensor ``(..., n)`` whose
  coefficient j is ``q^(j)(t0) / j!`` (paper eq. (32)), ready for
  :meth:`torch_hyper.ScrewChain.hyper_state` (the joint series of eq. (51));
* a plain tensor (or number) ``t`` of shape ``(...)`` gives plain joint values ``(..., n)``.

Evaluation is exact: each family is a polynomial (per piece) or a composition of ``sin``/``cos``
with a polynomial, evaluated in hyper arithmetic, so every Taylor coefficient is that of the true
function, with no truncation other than the order K of ``t``. The results are differentiable
(ordinary autograd, ``torch.func.grad``/``vmap``) with respect to the tensors the trajectory was
built from: pass leaf tensors with ``requires_grad=True`` and give them to an optimiser.

Every family is linear in its parameters: at a fixed time, ``q(t) = traj.basis(t) @
traj.parameter_matrix()``. When ``t`` is not itself differentiated, ``traj(t)`` uses that form:
the basis (the family evaluated in hyper arithmetic for unit parameters) is cached per family
structure and time values, and each call is one matrix product, whose backward pass is one more.
``traj(t, method="hyper")`` forces the hyper-arithmetic evaluation (the reference; equal up to
rounding), ``method="basis"`` the contraction. The cache (:data:`BASIS_CACHE`, shared by all
families, ``BASIS_CACHE.clear()`` empties it) holds at most 32 bases and 2^23 elements (64 MiB in
float64); a basis of more than 2^21 elements is not kept, and ``"auto"`` then evaluates in hyper
arithmetic. A :class:`BSpline` has a third form: a degree-d spline has only d+1 non-zero basis
functions per sample, and ``"auto"`` keeps just those (the *banded* basis, cached up to 2^23
elements, rebuilt at each call beyond) where the dense basis would be too large to cache or
where the banded contraction is measured cheaper; ``traj.basis(t)`` and ``method="basis"``
stay dense. Under ``torch.compile`` the cache lookup is a graph break.

Time outside ``[0, duration]`` (families with a duration): ``outside="raise"`` (default) raises
``ValueError``; ``"extrapolate"`` continues the first/last polynomial piece (what
``scipy.interpolate.BSpline(..., extrapolate=True)`` does); ``"hold"`` holds the end value with
zero derivatives (at rest), which for the rest-to-rest profiles is the physical continuation.
The decision is taken on the primal of ``t``.
"""

from ._base import Trajectory as Trajectory
from ._basis import BASIS_CACHE as BASIS_CACHE
from ._bspline import BSpline as BSpline
from ._families import Fourier as Fourier
from ._families import MinimumJerk as MinimumJerk
from ._families import MinimumSnap as MinimumSnap
from ._families import Polynomial as Polynomial
from ._families import Sinusoid as Sinusoid

__all__ = [
    "BASIS_CACHE",
    "Trajectory",
    "Polynomial",
    "BSpline",
    "Sinusoid",
    "Fourier",
    "MinimumJerk",
    "MinimumSnap",
]
