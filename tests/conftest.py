"""Test-suite settings.

One intra-op thread: the suite runs many tiny kernels, for which thread hand-off costs far more
than the work on a small shared CPU (a 12 us ``index_add`` took ~87 ms with 2 threads under load).
Tests that measure threading start their own subprocesses.

Default dtype float64: several test modules set it at import, and pytest imports every module at
collection, so the whole run uses it; setting it here makes that explicit and order-independent.
Library code follows its inputs' dtypes; a Python number passed to ``variable``/``constant``
becomes a tensor as ``torch.tensor(x)`` makes it.
"""

import pytest
import torch

torch.set_num_threads(1)
torch.set_default_dtype(torch.float64)


@pytest.fixture
def op_by_op(monkeypatch):
    """A context that turns the fused penalty route of ``torch_hyper.losses`` off inside it
    (every penalty then takes the op-by-op route: the reference of the fused-route tests)."""
    from torch_hyper.losses import _common

    class _Off:
        def __enter__(self):
            monkeypatch.setattr(_common, "fast_route", lambda *a, **k: False)

        def __exit__(self, *exc):
            monkeypatch.undo()

    return _Off
