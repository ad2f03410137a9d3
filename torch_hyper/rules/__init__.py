"""The hypercomplex rule table, one module per family (importing this package fills it).

Families (``jax.experimental.jet`` style, most ops register in one line):

* :mod:`.arithmetic` -- ring arithmetic and powers,
* :mod:`.elementary` -- functions with a series kernel (exp, log, sin/cos, tanh, sqrt, ...),
* :mod:`.derivative_defined` -- functions known by their derivative (atan, asin, ..., atan2),
* :mod:`.zero_derivative` -- piecewise-constant ops (sign, floor, round, ...),
* :mod:`.primal_decided` -- selections and comparisons decided on the primal (where, clamp,
  maximum, max/min/amax/argmax, sort/topk/median/kthvalue/cummax, ...),
* :mod:`.bilinear` -- Cauchy products (matmul family, dot/inner/outer, cross, einsum),
* :mod:`.reductions` -- sum, mean, trace, 2-/Frobenius norms,
* :mod:`.linalg` -- inverse and solve,
* :mod:`.composite` -- ops built from exact ones: ``F.linear`` and the ``add*`` family,
  softmax/logsumexp, prod/cumprod/cumsum, var/std, det, layer_norm, p-norms, the losses,
* :mod:`.activations` -- erf, GELU, SiLU, softplus, the ELU family, hardtanh, mish, sinc, ...,
* :mod:`.structural` -- linear ops that act on every coefficient slice alike (one generic rule),
* :mod:`.indexing` -- ``x[idx]`` and ``x[idx] = v``,
* :mod:`.conversions` -- dtype/device conversions, autograd flags, factories.

To add an op: register it in the family it belongs to and add a sample to the op sweep
(``tests/test_rules_sweep.py``), which fails for any registered op it does not check.
"""

from . import activations as activations
from . import arithmetic as arithmetic
from . import bilinear as bilinear
from . import composite as composite
from . import conversions as conversions
from . import derivative_defined as derivative_defined
from . import elementary as elementary
from . import indexing as indexing
from . import linalg as linalg
from . import primal_decided as primal_decided
from . import reductions as reductions
from . import structural as structural
from . import zero_derivative as zero_derivative
