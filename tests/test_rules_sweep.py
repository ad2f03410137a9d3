"""The op sweep: every op in the rule table against torch's own OpInfo samples.

For every torch function registered in ``torch_hyper._tensor._TABLE`` this runs the sample
inputs of its OpInfo in ``torch.testing._internal.common_methods_invocations.op_db`` (torch
2.13 as installed; our own samples in ``tests/_sweep.EXTRA`` where an op has no OpInfo) on
hyper inputs in four configurations (``tests/_sweep.CONFIGS``): float64 order 4 with every
floating input a random series; float64 order 1 with the first input a series and the others
plain; float32 order 4 with the first input a hyper constant and the others series; float32
order 1 with all series. It checks the primal against torch and the derivatives against nested
``torch.func.jvp`` (50-digit mpmath for ``linalg.solve``, where torch's nested jvp is wrong at
order >= 2): see ``tests/_sweep.py``.

Every sample either matches or raises ``NotImplementedError``; a sample torch rejects must be
rejected too. An op is *confirmed* when at least one sample matched; ops that only raise by
design (``RAISING``) must raise on every sample. A registered op the sweep cannot confirm fails
``test_op`` (so adding a rule without a sample fails), which ties the table to this test.

Subsampling (deterministic, to keep the sweep near a minute on a small CPU; the expensive part
is torch's four-deep nested jvp): for an entry's primary spelling (the first, in name order, of
the entries sharing one rule) the order-1 configurations run up to ``MAX_SAMPLES`` of the
OpInfo's samples, evenly spaced in torch's order (first and last included), and the order-4
configurations the middle sample among those with no empty tensor; an alias spelling
(``Tensor.sin`` after ``torch.sin``) runs its first sample in the two order-1 configurations.
The random higher coefficients are seeded from the op's name and the sample's position.
"""

from __future__ import annotations

import functools
import sys
import types
import unittest
from collections.abc import Callable
from typing import Any

import pytest
import torch
from torch import Tensor
from torch.utils._pytree import tree_flatten

import torch_hyper  # noqa: F401  (fills the table)
from tests._sweep import (
    CONFIGS,
    EMPTY,
    EXTRA,
    FORMULA,
    NAME_MAP,
    RAISING,
    SETITEM_CASES,
    Sample,
    _setitem,
    _t,
    check,
)
from torch_hyper._tensor import _TABLE, _name

try:
    import expecttest  # noqa: F401  (torch's internal test utilities import it)
except ImportError:
    # torch.testing._internal.common_utils imports expecttest only for a TestCase base class
    # that the sweep never uses; without the package, a stand-in keeps the sweep running.
    _shim = types.ModuleType("expecttest")
    _shim.TestCase = unittest.TestCase  # type: ignore[attr-defined]
    sys.modules["expecttest"] = _shim
from torch.testing._internal.common_methods_invocations import op_db  # noqa: E402

MAX_SAMPLES = 4


@functools.cache
def _index() -> tuple[dict, dict]:
    by_obj: dict[Any, list] = {}
    by_name: dict[str, list] = {}
    for op in op_db:
        variants = [(op.op, "key"), (op.method_variant, "key"), (op.inplace_variant, "inplace")]
        names = [op.name]
        for a in op.aliases:
            variants += [(a.op, "key"), (a.method_variant, "key"), (a.inplace_variant, "inplace")]
            names.append(a.name)
        for obj, how in variants:
            if obj is not None:
                by_obj.setdefault(obj, []).append((op, how))
        for n in names:
            by_name.setdefault(n, []).append(op)
    return by_obj, by_name


_SAMPLES: dict[tuple[int, torch.dtype], tuple[Sample, ...]] = {}


def _opinfo_samples(op: Any, dtype: torch.dtype) -> tuple[Sample, ...]:
    key = (id(op), dtype)
    if key not in _SAMPLES:
        out = []
        if dtype in op.supported_dtypes("cpu"):
            for s in op.sample_inputs("cpu", dtype, requires_grad=False):
                out.append(Sample(s.input, tuple(s.args), dict(s.kwargs), bool(s.broadcasts_input)))
        _SAMPLES[key] = tuple(out)
    return _SAMPLES[key]


def _spaced(samples: tuple, m: int) -> list:
    n = len(samples)
    if n <= m:
        return list(samples)
    if m == 1:
        return [samples[0]]
    return [samples[round(i * (n - 1) / (m - 1))] for i in range(m)]


def _plan(key: Any) -> list[tuple[Callable, list[Sample], Callable | None, str]]:
    """(call, samples for float64, reference call, reference kind) lists for one entry."""
    name = _name(key)
    ref = "mp-solve" if name == "torch.linalg.solve" else "jvp"
    if name == "torch.Tensor.__setitem__":
        return [(_setitem(idx), [Sample(_t(3, 4), (v(),))], None, ref) for idx, v in SETITEM_CASES]
    if name in EXTRA:
        call, samples, refcall = EXTRA[name]
        return [(call, samples, refcall, ref)]
    by_obj, by_name = _index()
    plans = []
    if key in by_obj:
        for op, how in by_obj[key]:
            plans.append((op, key, how))
    elif name in NAME_MAP:
        opname, how = NAME_MAP[name]
        for op in by_name.get(opname, []):
            plans.append((op, op.op if how == "op" else key, how))
    out = []
    for op, call, how in plans:
        out.append((call, [op, how], FORMULA.get(name), ref))  # samples resolved per dtype in _run
    return out  # type: ignore[return-value]


# The first entry (in name order) of each rule is its primary spelling; aliases sharing the rule
# (``Tensor.sin`` after ``torch.sin``) run a smaller order-1 subsample.
KEYS = sorted(_TABLE, key=_name)
_PRIMARY: dict[int, str] = {}
for _k in KEYS:
    _PRIMARY.setdefault(id(_TABLE[_k]), _name(_k))
ALIAS_CONFIGS = (CONFIGS[1], CONFIGS[3])


def _nonempty(s: Sample) -> bool:
    leaves = tree_flatten((s.input, s.args, s.kwargs))[0]
    return all(x.numel() > 0 for x in leaves if isinstance(x, Tensor))


def _choose(samples: tuple, order: int, primary: bool) -> list:
    """The deterministic subsample: order 1 up to MAX_SAMPLES evenly spaced (first and last
    included); order 4 (nested jvp four deep is the expensive part) the middle non-empty one."""
    if not samples:
        return []
    if not primary:
        return list(samples[:1])
    if order >= 2:
        full = [s for s in samples if _nonempty(s)] or list(samples)
        return [full[len(full) // 2]]
    return _spaced(samples, MAX_SAMPLES)


def _run(key: Any) -> dict[str, int]:
    name = _name(key)
    primary = _PRIMARY[id(_TABLE[key])] == name
    counts: dict[str, int] = {}
    for call, spec, refcall, ref in _plan(key):
        for cfg in CONFIGS if primary else ALIAS_CONFIGS:
            if isinstance(spec, list) and spec and not isinstance(spec[0], Sample):
                op, how = spec
                samples = _opinfo_samples(op, cfg.dtype)
                if how == "inplace":
                    samples = tuple(s for s in samples if not s.broadcasts_input)
            else:
                samples = tuple(spec)
            for i, s in enumerate(_choose(samples, cfg.order, primary)):
                try:
                    outcome = check(call, s, cfg, (name, i), ref, refcall, name not in EMPTY)
                except AssertionError as e:
                    raise AssertionError(
                        f"{name}, sample {i} {s.input!r:.200} args={s.args!r:.200} "
                        f"kwargs={s.kwargs!r:.200}, {cfg}: {e}"
                    ) from None
                counts[outcome] = counts.get(outcome, 0) + 1
    return counts


@pytest.mark.parametrize("key", KEYS, ids=[_name(k) for k in KEYS])
def test_op(key: Any) -> None:
    name = _name(key)
    counts = _run(key)
    if name in RAISING:
        refused = counts.get("raises", 0) + counts.get("torch-rejects", 0)
        assert refused > 0 and not counts.get("match"), (name, counts)
    else:
        assert counts.get("match", 0) > 0, (
            f"{name} is in the rule table but the sweep confirms no sample of it ({counts}); "
            "add a sample (tests/_sweep.py: EXTRA / NAME_MAP) or take the op out of the table"
        )


def test_table_has_no_untested_spelling() -> None:
    """Every entry has a plan (an OpInfo, a NAME_MAP spelling or our own samples)."""
    missing = [_name(k) for k in KEYS if not _plan(k)]
    assert not missing, f"rule-table entries with no sweep samples: {missing}"
