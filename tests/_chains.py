"""Shared helpers of the chain-backward tests: random screw chains, a relative error, and a
counter of the plan's forward runs."""

from __future__ import annotations

import torch

from torch_hyper.chain import ScrewChain

F64 = torch.float64


def random_chain(n: int, seed: int, prismatic: tuple[int, ...] = (1,)) -> ScrewChain:
    """A chain of ``n`` joints with random axes and points; joints in ``prismatic`` slide."""
    g = torch.Generator().manual_seed(seed)
    types = ["prismatic" if k in prismatic else "revolute" for k in range(n)]
    return ScrewChain(
        torch.randn(n, 3, generator=g, dtype=F64), torch.randn(n, 3, generator=g, dtype=F64), types
    )


def rel(a: torch.Tensor, b: torch.Tensor) -> float:
    """Largest absolute difference relative to ``1 + max |b|``."""
    return ((a - b).abs().max() / (1.0 + b.abs().max())).item()


def count_runs(monkeypatch, chain: ScrewChain, order: int) -> list[object]:
    """Record every ``_Plan.run`` (its ``tape`` flag) and ``rerun_tape`` (``"rerun"``) call."""
    runs: list[object] = []
    plan_cls = type(chain._consts(F64, torch.device("cpu"))[3].plan(order, 16))
    orig, orig_rerun = plan_cls.run, plan_cls.rerun_tape

    def counting_run(self, tape=False):
        runs.append(tape)
        return orig(self, tape)

    def counting_rerun(self):
        runs.append("rerun")
        return orig_rerun(self)

    monkeypatch.setattr(plan_cls, "run", counting_run)
    monkeypatch.setattr(plan_cls, "rerun_tape", counting_rerun)
    return runs
