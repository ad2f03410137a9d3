"""Structural ops: linear in their tensor inputs, with no mixing across coefficients.

Such an op acts on a series by acting on every coefficient slice alike (jax jet's
``deflinear``, MaskedTensor's passthrough). Three generic families cover them, each of which
lets torch itself decide the op's semantics (dims, negative dims, keyword spellings, errors):

* :func:`per_slice`: run the op on every coefficient slice and stack the results (a plain
  floating operand is a constant series: itself in slice 0, zeros above). Exact for any such
  op; the result is a new tensor.
* :func:`reshape_like`: ops whose result is a reshape (reshape, flatten, unsqueeze, squeeze,
  atleast_*): torch runs the op on the primal, the stack is reshaped to that shape (a view
  where torch's is one). ``view``/``view_as`` are views of the stack, raising where torch's
  view of the primal raises (never a silent copy); a dtype view is refused.
* :func:`expand_like`: expand / expand_as / broadcast_to: torch gives the output shape, the
  stack is padded with leading singleton axes and expanded (new leading dims are logical dims,
  never the order axis).

Hot view ops (indexing, transpose, permute, select, narrow, split, ...) keep a shifted-dim fast
path that returns views; torch validates their arguments on the primal first. Every op here is
covered by the op sweep (tests/test_rules_sweep.py).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor
from torch.utils._pytree import tree_flatten, tree_unflatten

from .. import _series as S
from .._tensor import HyperTensor, _name, implements
from ._common import align, common_order, dim, is_hyper, no_out, ops, plain, wrap

_shift = dim  # (``dim`` is also a parameter name of several rules below)


def _stack_out(outs: list[Any], name: str) -> Any:
    first = outs[0]
    if isinstance(first, Tensor):
        if not (first.is_floating_point() or first.is_complex()):
            raise NotImplementedError(f"torch_hyper: {name} returned a non-float tensor")
        return wrap(torch.stack(outs, 0))
    if isinstance(first, (tuple, list)):
        return type(first)(_stack_out(list(parts), name) for parts in zip(*outs))
    raise NotImplementedError(f"torch_hyper: {name} returned {type(first).__name__}")


def per_slice(func: Callable[..., Any]) -> Callable[..., Any]:
    """Rule for a linear op: apply ``func`` to every coefficient slice and stack."""
    name = _name(func)

    def impl(*args: Any, **kwargs: Any) -> Any:
        no_out(name, kwargs)
        leaves, spec = tree_flatten((args, kwargs))
        order = common_order(*leaves)
        outs = []
        for j in range(order + 1):
            cur = list(leaves)
            for i, x in enumerate(leaves):
                if is_hyper(x):
                    cur[i] = x._coeffs[j]
                elif j and isinstance(x, Tensor) and (x.is_floating_point() or x.is_complex()):
                    cur[i] = torch.zeros_like(x)
            a, kw = tree_unflatten(cur, spec)
            outs.append(func(*a, **kw))
        return _stack_out(outs, name)

    return impl


def reshape_like(func: Callable[..., Any]) -> Callable[..., Any]:
    """Rule for an op whose result is a reshape of its (single) input."""

    def one(a: Any, *args: Any, **kwargs: Any) -> Any:
        if not is_hyper(a):
            return func(a, *args, **kwargs)
        args = tuple(x.primal if is_hyper(x) else x for x in args)
        shape = func(a.primal, *args, **kwargs).shape
        return wrap(a._coeffs.reshape((a.order + 1,) + tuple(shape)))

    return one


def expand_like(func: Callable[..., Any]) -> Callable[..., Any]:
    """Rule for expand / expand_as / broadcast_to (the input is the first argument)."""

    def impl(a: HyperTensor, *args: Any, **kwargs: Any) -> HyperTensor:
        args = tuple(x.primal if is_hyper(x) else x for x in args)
        shape = tuple(func(a.primal, *args, **kwargs).shape)
        c = align(a._coeffs, len(shape))
        return wrap(c.expand((a.order + 1,) + shape))

    return impl


# ------------------------------------------------------------------ generic registrations
_PER_SLICE = [
    *ops("flip"),
    *ops("fliplr"),
    *ops("flipud"),
    *ops("roll"),
    *ops("rot90"),
    Tensor.repeat,
    *ops("tile"),
    *ops("tril"),
    *ops("triu"),
    *ops("diag"),
    *ops("diag_embed"),
    *ops("clone"),
    Tensor.contiguous,
    torch.stack,
    torch.hstack,
    torch.vstack,
    torch.dstack,
    torch.column_stack,
    *ops("index_select"),
    *ops("gather"),
    *ops("take_along_dim"),
    *ops("masked_select"),
    *ops("repeat_interleave"),
]
for _f in _PER_SLICE:
    implements(_f)(per_slice(_f))

for _f in [
    *ops("reshape"),
    Tensor.view,
    Tensor.view_as,
    Tensor.reshape_as,
    *ops("flatten"),
    *ops("unflatten"),
    *ops("ravel"),
    *ops("unsqueeze"),
    *ops("squeeze"),
]:
    implements(_f)(reshape_like(_f))

for _f in [Tensor.expand, Tensor.expand_as, *ops("broadcast_to")]:
    implements(_f)(expand_like(_f))


# ------------------------------------------------ fast paths for the hottest of the above
# (pytorch-kinematics under lift calls these thousands of times per forward pass; each is
# exercised by the op sweep like every other entry of the table)
def _shape_arg(shape: tuple, kwargs: dict) -> tuple:
    if "shape" in kwargs or "size" in kwargs:
        s = kwargs.pop("shape", None) or kwargs.pop("size")
        return tuple(s)
    if len(shape) == 1 and isinstance(shape[0], (tuple, list, torch.Size)):
        return tuple(shape[0])
    return tuple(shape)


def _reshape_fast(slow: Callable[..., Any]) -> Callable[..., Any]:
    def impl(a: Any, *shape: Any, **kwargs: Any) -> Any:
        if not is_hyper(a) or (len(shape) == 1 and isinstance(shape[0], torch.dtype)):
            return slow(a, *shape, **kwargs)
        s = _shape_arg(shape, kwargs)
        if kwargs or not all(isinstance(n, int) for n in s):
            return slow(a, *shape, **kwargs)
        return wrap(a._coeffs.reshape((a.order + 1,) + s))

    return impl


for _f in ops("reshape"):
    implements(_f)(_reshape_fast(reshape_like(_f)))


@implements(Tensor.view)
def _view(a: HyperTensor, *shape: Any, **kwargs: Any) -> HyperTensor:
    """``x.view(shape)``: a view of the stack exactly when torch's view of the primal is one.

    (The stack's order axis is outermost, so the stack's view exists iff the primal's does; a
    reshape would silently copy where torch raises, and later in-place writes would be lost.)
    """
    dt = kwargs.pop("dtype", None)
    if dt is None and len(shape) == 1 and isinstance(shape[0], torch.dtype):
        dt = shape[0]
    if dt is not None:
        if dt == a.dtype and not kwargs and len(shape) <= 1:
            return wrap(a._coeffs.view(a._coeffs.shape))
        raise NotImplementedError(
            f"torch_hyper: Tensor.view({dt}) reinterprets the bits of the coefficients, which "
            "is meaningless for a Taylor series; use x.to(dtype) or view x.coeffs explicitly"
        )
    s = _shape_arg(shape, kwargs)
    if kwargs:
        raise TypeError(f"view() got unexpected keyword arguments {sorted(kwargs)}")
    if not all(isinstance(n, int) for n in s):
        s = tuple(a.primal.view(s).shape)
    try:
        return wrap(a._coeffs.view((a.order + 1,) + s))
    except RuntimeError:
        a.primal.view(s)  # torch's own error for the logical tensor
        raise


@implements(Tensor.view_as)
def _view_as(a: HyperTensor, other: Tensor) -> HyperTensor:
    return _view(a, tuple(other.shape))


def _unsqueeze(a: HyperTensor, dim: int) -> HyperTensor:
    return wrap(a._coeffs.unsqueeze(_shift(dim, a.ndim + 1)))


implements(*ops("unsqueeze"))(_unsqueeze)


@implements(Tensor.expand)
def _expand(a: HyperTensor, *sizes: Any, **kwargs: Any) -> HyperTensor:
    s = _shape_arg(sizes, kwargs)
    kwargs.pop("implicit", None)
    new = len(s) - a.ndim
    if kwargs or new < 0 or any(n == -1 for n in s[:new]):
        return expand_like(Tensor.expand)(a, *sizes, **kwargs)  # torch's error
    return wrap(align(a._coeffs, len(s)).expand((a.order + 1,) + s))


@implements(torch.stack)
def _stack(tensors: Sequence[Any], dim: int = 0, **kw: Any) -> HyperTensor:
    no_out("torch.stack", kw)
    if kw:
        raise TypeError(f"stack() got unexpected keyword arguments {sorted(kw)}")
    tensors = list(tensors)
    order = common_order(*tensors)
    like = next(t._coeffs for t in tensors if is_hyper(t))
    cs = [
        t._coeffs if is_hyper(t) else S.constant(plain(t, like).to(like.device), order)
        for t in tensors
    ]
    return wrap(torch.stack(cs, dim=_shift(dim, cs[0].ndim)))


def _same(method: str) -> Callable[..., Any]:
    slow = per_slice(getattr(Tensor, method))

    def impl(a: HyperTensor, *args: Any, **kwargs: Any) -> HyperTensor:
        if args or kwargs:
            return slow(a, *args, **kwargs)  # memory_format: a layout of the logical shape
        return wrap(getattr(a._coeffs, method)())

    return impl


implements(*ops("clone"))(_same("clone"))
implements(Tensor.contiguous)(_same("contiguous"))


def _atleast(real: Callable[..., Any]) -> Callable[..., Any]:
    one = reshape_like(real)

    def impl(*tensors: Any) -> Any:
        if len(tensors) == 1 and not isinstance(tensors[0], (list, tuple)):
            return one(tensors[0])
        seq = tensors[0] if len(tensors) == 1 else tensors
        return tuple(one(t) for t in seq)

    return impl


for _f in [torch.atleast_1d, torch.atleast_2d, torch.atleast_3d]:
    # A list argument skips the Python-level override and arrives as the _VF builtin.
    implements(_f, getattr(torch._C._VariableFunctions, _f.__name__))(_atleast(_f))


# ------------------------------------------------- view ops with a shifted-dim fast path
def _checked_view(real: Callable[..., Any], fast: Callable[..., Any]) -> Callable[..., Any]:
    """torch validates (and normalises) the call on the primal; ``fast`` builds the view."""

    def impl(a: HyperTensor, *args: Any, **kwargs: Any) -> Any:
        real(a.primal, *args, **kwargs)
        return fast(a, *args, **kwargs)

    return impl


def _dims_arg(args: tuple, kwargs: dict, key: str) -> tuple:
    if key in kwargs:
        v = kwargs[key]
        return tuple(v) if isinstance(v, (tuple, list, torch.Size)) else (v,)
    if len(args) == 1 and isinstance(args[0], (tuple, list, torch.Size)):
        return tuple(args[0])
    return tuple(args)


def _permute(a: HyperTensor, *args: Any, **kwargs: Any) -> HyperTensor:
    d = _dims_arg(args, kwargs, "dims")
    if a.ndim == 0:
        a.primal.permute(d)  # torch's checks (dim() would accept dim 0 of a 0-d tensor)
        return a
    return wrap(a._coeffs.permute(0, *[dim(x, a.ndim) for x in d]))


def _transpose(a: HyperTensor, dim0: int, dim1: int) -> HyperTensor:
    if a.ndim == 0:
        a.primal.transpose(dim0, dim1)  # torch's range check
        return a  # torch: a 0-d tensor is its own transpose
    return wrap(a._coeffs.transpose(dim(dim0, a.ndim), dim(dim1, a.ndim)))


def _t(a: HyperTensor) -> HyperTensor:
    return a if a.ndim < 2 else _transpose(a, 0, 1)


def _movedim(a: HyperTensor, source: Any, destination: Any) -> HyperTensor:
    if a.ndim == 0:
        a.primal.movedim(source, destination)  # torch's checks
        return a

    def sh(x: Any) -> Any:
        return dim(x, a.ndim) if isinstance(x, int) else tuple(dim(d, a.ndim) for d in x)

    return wrap(a._coeffs.movedim(sh(source), sh(destination)))


def _narrow(a: HyperTensor, dim_: int, start: Any, length: int) -> HyperTensor:
    start = int(start)  # torch accepts a 0-d integer tensor
    return wrap(a._coeffs.narrow(dim(dim_, a.ndim), start, length))


def _select(a: HyperTensor, dim_: int, index: Any) -> HyperTensor:
    return wrap(a._coeffs.select(dim(dim_, a.ndim), int(index)))


def _diagonal(a: HyperTensor, offset: int = 0, dim1: int = 0, dim2: int = 1) -> HyperTensor:
    return wrap(a._coeffs.diagonal(offset, dim(dim1, a.ndim), dim(dim2, a.ndim)))


def _unbind(a: HyperTensor, dim_: int = 0) -> tuple[HyperTensor, ...]:
    return tuple(wrap(c) for c in a._coeffs.unbind(dim(dim_, a.ndim)))


def _split(a: HyperTensor, split_size_or_sections: Any, dim_: int = 0) -> tuple:
    return tuple(wrap(c) for c in a._coeffs.split(split_size_or_sections, dim(dim_, a.ndim)))


def _chunk(a: HyperTensor, chunks: int, dim_: int = 0) -> tuple:
    return tuple(wrap(c) for c in a._coeffs.chunk(chunks, dim(dim_, a.ndim)))


def _kw(fast: Callable[..., Any], rename: dict[str, str]) -> Callable[..., Any]:
    """Accept torch's keyword names (``dim``) for a fast path whose parameter is ``dim_``."""

    def impl(a: HyperTensor, *args: Any, **kwargs: Any) -> Any:
        return fast(a, *args, **{rename.get(k, k): v for k, v in kwargs.items()})

    return impl


_D = {"dim": "dim_"}
_FAST: list[tuple[tuple[str, ...], Callable[..., Any]]] = [
    (("permute",), _permute),
    (("transpose", "swapaxes", "swapdims"), _transpose),
    (("t",), _t),
    (("movedim", "moveaxis"), _movedim),
    (("narrow",), _kw(_narrow, _D)),
    (("select",), _kw(_select, _D)),
    (("diagonal",), _diagonal),
    (("unbind",), _kw(_unbind, _D)),
    (("split",), _kw(_split, _D)),
    (("chunk",), _kw(_chunk, _D)),
]
_UNCHECKED = {"permute", "transpose", "swapaxes", "swapdims", "movedim", "moveaxis"}
for _names, _fast in _FAST:
    for _n in _names:
        for _f in ops(_n):
            # dim() already raises torch's range error for these; the others need torch's checks
            implements(_f)(_fast if _n in _UNCHECKED else _checked_view(_f, _fast))

implements(Tensor.mT.__get__)(  # type: ignore[attr-defined]
    _checked_view(lambda p: p.mT, lambda a: _transpose(a, -2, -1))
)
implements(Tensor.T.__get__)(  # type: ignore[attr-defined]
    _checked_view(lambda p: p.T, lambda a: _permute(a, *reversed(range(a.ndim))))
)


@implements(Tensor.__iter__)
def _iter(a: HyperTensor):
    if a.ndim == 0:
        raise TypeError("iteration over a 0-d tensor")
    return iter(_unbind(a, 0))


@implements(torch.cat, torch.concat, torch.concatenate, takes_out=True)
def cat(tensors: Sequence[Any], dim: int = 0, **kw: Any) -> HyperTensor:
    """torch.cat on series (``out=`` must be a HyperTensor of the result's shape and order)."""
    out = kw.pop("out", None)
    if "axis" in kw:
        dim = kw.pop("axis")
    if kw:
        raise TypeError(f"cat() got unexpected keyword arguments {sorted(kw)}")
    tensors = list(tensors)
    order = common_order(*tensors)
    like = next(t._coeffs for t in tensors if is_hyper(t))
    for i, t in enumerate(tensors):
        if not isinstance(t, Tensor):
            raise TypeError(
                f"expected Tensor as element {i} in argument 0, but got {type(t).__name__}"
            )
    # logical shapes from the stacks (a HyperTensor's own ndim/shape go through dispatch)
    shapes = [t._coeffs.shape[1:] if isinstance(t, HyperTensor) else t.shape for t in tensors]
    top = max(len(sh) for sh in shapes)
    cs = []
    for i, (t, sh) in enumerate(zip(tensors, shapes)):
        if len(sh) == 0:
            raise RuntimeError(f"zero-dimensional tensor (at position {i}) cannot be concatenated")
        if top > 1 and len(sh) == 1 and sh[0] == 0:
            continue  # torch skips legacy empty (0,) pieces
        if isinstance(t, HyperTensor):
            cs.append(t._coeffs)
        else:
            cs.append(S.constant(plain(t, like).to(like.device), order))
    res = torch.cat(cs, dim=_shift(dim, cs[0].ndim - 1))  # torch's range check and message
    if out is None:
        return wrap(res)
    if not is_hyper(out) or out.order != order or tuple(out.shape) != tuple(res.shape[1:]):
        raise NotImplementedError(
            "torch_hyper: torch.cat(..., out=buf) needs buf to be a HyperTensor of the result's "
            f"shape {tuple(res.shape[1:])} and order {order}; use the returned value instead"
        )
    out._coeffs.copy_(res)
    return out
