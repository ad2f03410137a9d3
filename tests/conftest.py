"""Test-suite settings.

One intra-op thread: the suite runs many tiny kernels, for which thread hand-off costs far more
than the work on a small shared CPU (a 12 us ``index_add`` took ~87 ms with 2 threads under load).
Tests that measure threading start their own subprocesses.
"""

import torch

torch.set_num_threads(1)
