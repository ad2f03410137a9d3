"""Independent references for the tests: derivatives by nested torch autograd.

Nothing here uses torch_hyper's algebra: the tests compare it against torch's own
differentiation of the same real function of time, by nested ``torch.autograd.grad`` with
``create_graph=True`` (here) or nested ``torch.func.jvp`` (``torch_hyper.baselines``, pure torch,
shared with the benchmarks and examples).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import torch
from torch import Tensor

from torch_hyper.baselines import nested_jvp_derivatives as nested_jvp_derivatives

__all__ = [
    "autograd_node_names",
    "central_difference_errors",
    "compiled_matches_eager",
    "nested_derivatives",
    "nested_jvp_derivatives",
    "skew",
    "to_coeffs",
]


def nested_derivatives(f: Callable[[Tensor], Tensor], t0: Tensor | float, order: int) -> Tensor:
    """Derivatives ``[f(t0), f'(t0), ..., f^(order)(t0)]`` by nested reverse-mode autograd.

    Each output component is differentiated on its own (reverse mode of a scalar), which for a
    scalar time is far cheaper than nested ``jacfwd`` at high order.

    Args:
        f: function of a 0-d float64 time tensor, returning a tensor of any shape.
        t0: time (0-d).
        order: highest derivative.

    Returns:
        (order+1, *f(t0).shape) stacked derivatives, float64.
    """
    t = torch.as_tensor(t0, dtype=torch.float64).detach().clone().requires_grad_(True)
    y = f(t)
    flat = y.reshape(-1)
    out = torch.zeros((order + 1, flat.numel()), dtype=torch.float64)
    out[0] = flat.detach()
    for i in range(flat.numel()):
        d = flat[i]
        for k in range(1, order + 1):
            if not d.requires_grad:
                break  # this component is a polynomial of lower degree: the rest are zero
            (d,) = torch.autograd.grad(d, t, create_graph=True, allow_unused=True)
            if d is None:
                break
            out[k, i] = d.detach()
    return out.reshape((order + 1,) + tuple(y.shape))


def to_coeffs(derivs: Tensor) -> Tensor:
    """Derivatives (K+1, ...) -> normalised Taylor coefficients (divide slot j by j!)."""
    k = derivs.shape[0]
    fact = torch.tensor([float(math.factorial(j)) for j in range(k)], dtype=derivs.dtype)
    return derivs / fact.reshape((-1,) + (1,) * (derivs.ndim - 1))


def assert_grads_match_central(
    loss: Callable[..., Tensor],
    params: Sequence[Tensor],
    grads: Sequence[Tensor],
    *,
    every: int = 1,
    h: float = 1e-5,
    rtol: float = 1e-6,
) -> None:
    """Check ``grads`` of ``loss(*params)`` against central differences (float64).

    Every ``every``-th entry of each parameter is stepped by ``+-h`` (under no_grad, on detached
    copies); each gradient entry must match within ``rtol * max(1, |fd|)``.
    """
    with torch.no_grad():
        for which, grad in enumerate(grads):
            base = [p.detach().clone() for p in params]
            flat = base[which].view(-1)
            for i in range(0, flat.numel(), every):
                old = float(flat[i])
                flat[i] = old + h
                up = loss(*base)
                flat[i] = old - h
                down = loss(*base)
                flat[i] = old
                fd = (up - down) / (2 * h)
                assert abs(float(grad.reshape(-1)[i]) - float(fd)) <= rtol * max(1.0, abs(fd))


def autograd_node_names(t: Tensor) -> set[str]:
    """Names of the autograd nodes behind ``t`` (its whole recorded graph)."""
    seen, todo, names = set(), [t.grad_fn], set()
    while todo:
        f = todo.pop()
        if f is None or f in seen:
            continue
        seen.add(f)
        names.add(type(f).__name__)
        todo.extend(nf for nf, _ in f.next_functions)
    return names


def compiled_matches_eager(f: Callable[[Tensor], Tensor], x: Tensor) -> tuple[Tensor, Tensor]:
    """Assert that ``torch.compile(f, backend="aot_eager")`` equals eager ``f`` at ``x``, value and
    gradient (to 1e-13). Returns ``(gradient, leaf)``: the compiled gradient and the leaf it is
    taken at, for further comparisons."""
    compiled = torch.compile(f, backend="aot_eager")
    torch.testing.assert_close(compiled(x), f(x), rtol=1e-13, atol=0)
    leaf = x.clone().requires_grad_(True)
    (g_c,) = torch.autograd.grad(compiled(leaf), leaf)
    (g_e,) = torch.autograd.grad(f(leaf), leaf)
    torch.testing.assert_close(g_c, g_e, rtol=1e-13, atol=0)
    return g_c, leaf


def skew(w: Tensor) -> Tensor:
    """(3,) -> (3, 3) cross-product matrix ``[w]x`` (differentiable, of ``w``'s dtype)."""
    z = torch.zeros((), dtype=w.dtype, device=w.device)
    return torch.stack(
        [
            torch.stack([z, -w[2], w[1]]),
            torch.stack([w[2], z, -w[0]]),
            torch.stack([-w[1], w[0], z]),
        ]
    )


def central_difference_errors(
    got: Mapping[str, Tensor], poses: Callable[[float], Mapping[str, object]], h: float = 1e-3
) -> tuple[float, float]:
    """Max errors of every frame's hyper derivatives 1 and 2 against 5-point central
    differences of an independent FK along the same path.

    Args:
        got: {frame: hyper transform} (``derivative(j)`` per frame), the library's result at
            t = 0.
        poses: ``t -> {frame: (4, 4) array}``, the reference FK at ``q(t)``; the frames of
            ``poses(0.0)`` are compared.
        h: the step (the stencil's own error is ~h^4 and rounding / h^2).

    Returns:
        ``(e1, e2)``.
    """
    p = [poses(t) for t in (-2 * h, -h, 0.0, h, 2 * h)]
    e1 = e2 = 0.0
    for frame in p[2]:
        m2, m1, c, p1, p2 = (p[i][frame] for i in range(5))
        d1 = (-p2 + 8 * p1 - 8 * m1 + m2) / (12 * h)
        d2 = (-p2 + 16 * (p1 + m1) - 30 * c - m2) / (12 * h * h)
        e1 = max(e1, float(abs(got[frame].derivative(1).numpy() - d1).max()))
        e2 = max(e2, float(abs(got[frame].derivative(2).numpy() - d2).max()))
    return e1, e2
