"""``examples/train_with_snap_penalty.py``: gradients, DDP, torch.compile, vmap, end to end.

References: central finite differences of the loss (float64) for the gradient step; the
single-process loss for the 2-process DDP run; the eager penalty for ``torch.compile``; a Python
loop for ``torch.func.vmap``.
"""

from __future__ import annotations

import importlib.util
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "train_with_snap_penalty.py"


def _load_example():
    spec = importlib.util.spec_from_file_location("train_with_snap_penalty", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up by name
    spec.loader.exec_module(mod)
    return mod


ex = _load_example()


def _small_chain():
    """A 3-joint RRP ScrewChain (cheap to trace for torch.compile)."""
    from torch_hyper._chain import ScrewChain

    axes = [[0, 0, 1], [0, 1, 0], [1, 0, 0]]
    points = [[0, 0, 0.3], [0.2, 0, 0.3], [0, 0, 0]]
    home = torch.eye(4, dtype=torch.float64)
    home[:3, 3] = torch.tensor([0.5, 0.1, 0.3])
    return ScrewChain(axes, points, ["revolute", "revolute", "prismatic"], home=home)


def test_one_gradient_step_matches_central_finite_differences():
    torch.manual_seed(3)
    problem = ex.make_problem(n_mid=1, samples=5, snap_weight=0.7)
    model = ex.GoalNet(problem.dof, problem.n_mid, hidden=3).to(torch.float64)
    goals = ex.sample_goals(2, seed=5, chain=problem.chain)
    loss = ex.loss_fn(model, goals, problem)
    assert float(loss.detach()) > 0
    params = list(model.parameters())
    grads = torch.autograd.grad(loss, params)
    # both terms matter in this loss: the check covers the snap path, not only reaching
    with torch.no_grad():
        assert float(ex.snap_penalty_of(ex.control_points(model(goals), problem), problem)) > 0
    eps = 1e-6
    with torch.no_grad():
        for p, g in zip(params, grads):
            flat, gflat = p.view(-1), g.reshape(-1)
            fd = torch.empty_like(flat)
            for i in range(flat.numel()):
                old = float(flat[i])
                flat[i] = old + eps
                up = float(ex.loss_fn(model, goals, problem))
                flat[i] = old - eps
                down = float(ex.loss_fn(model, goals, problem))
                flat[i] = old
                fd[i] = (up - down) / (2 * eps)
            scale = float(gflat.abs().max())
            assert torch.allclose(gflat, fd, rtol=1e-6, atol=1e-6 * scale), (gflat, fd)


def test_adam_step_decreases_the_loss():
    """One optimiser step along the gradient lowers the loss (it is a descent direction)."""
    torch.manual_seed(0)
    problem = ex.make_problem(n_mid=1, samples=5)
    model = ex.GoalNet(problem.dof, problem.n_mid, hidden=8).to(torch.float64)
    goals = ex.sample_goals(4, seed=1, chain=problem.chain)
    opt = torch.optim.SGD(model.parameters(), lr=1e-5)
    before = ex.loss_fn(model, goals, problem)
    before.backward()
    opt.step()
    with torch.no_grad():
        assert float(ex.loss_fn(model, goals, problem)) < float(before.detach())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ddp_two_processes_match_single_process_loss(capsys):
    args = ["--quick", "--print-loss", "--steps", "4"]
    single = ex.main(args)
    capsys.readouterr()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2"]
    cmd += ["--master_addr=127.0.0.1", f"--master_port={_free_port()}", str(EXAMPLE), "--ddp"]
    r = subprocess.run(cmd + args, capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = [line for line in r.stdout.splitlines() if line.startswith("{")]
    assert len(lines) == 1, r.stdout  # printed by rank 0 only
    ddp = json.loads(lines[0])
    assert ddp["world_size"] == 2 and single["world_size"] == 1
    # same data, shards of 4 + 4 goals vs one batch of 8: equal up to reduction-order rounding
    for key in ("loss_before", "loss_after"):
        assert abs(ddp[key] - single[key]) <= 1e-9 * abs(single[key]), (key, ddp, single)
    assert single["loss_after"] < single["loss_before"]


@pytest.mark.filterwarnings("ignore:Dynamo does not know how to trace:UserWarning")
def test_snap_penalty_under_torch_compile_matches_eager():
    # backend="aot_eager": dynamo + AOTAutograd trace the penalty and its backward, without
    # inductor's C++ code generation. Inductor also works on this machine (gcc present), but
    # compiling the iiwa penalty's forward and backward took about 4 minutes on 2 shared
    # cores, too slow for a test. Graph breaks (expected, results unaffected): dynamo cannot
    # trace torch._C._functorch.is_functorch_wrapped_tensor (ScrewChain's AD-mode check),
    # threading.get_ident (its buffer cache key) and Tensor._make_wrapper_subclass (building a
    # HyperTensor inside losses.snap_penalty); it runs those in Python and compiles the plain-
    # tensor regions between them.
    torch._dynamo.reset()
    chain = _small_chain()
    problem = ex.make_problem(chain, torch.tensor([0.2, -0.4, 0.1]), n_mid=1, samples=5)
    torch.manual_seed(1)
    cp = (problem.q_start + 0.3 * torch.randn(problem.n_ctrl, 3, dtype=torch.float64)).detach()

    def penalty(c):
        return ex.snap_penalty_of(c, problem)

    compiled = torch.compile(penalty, backend="aot_eager")
    c1 = cp.clone().requires_grad_(True)
    c2 = cp.clone().requires_grad_(True)
    eager_value = penalty(c1)
    compiled_value = compiled(c2)
    assert float(eager_value.detach()) > 0
    torch.testing.assert_close(compiled_value, eager_value, rtol=1e-12, atol=0)
    eager_value.backward()
    compiled_value.backward()
    torch.testing.assert_close(
        c2.grad, c1.grad, rtol=1e-10, atol=1e-12 * float(c1.grad.abs().max())
    )


def test_snap_penalty_under_vmap_matches_loop():
    problem = ex.make_problem(samples=7)
    torch.manual_seed(2)
    cps = problem.q_start + 0.2 * torch.randn(3, problem.n_ctrl, problem.dof, dtype=torch.float64)

    def penalty(c):
        return ex.snap_penalty_of(c, problem)

    batched = torch.func.vmap(penalty)(cps)
    loop = torch.stack([penalty(c) for c in cps])
    torch.testing.assert_close(batched, loop, rtol=1e-12, atol=0)
    # per-sample gradients: vmap(grad) against a loop of autograd
    grads = torch.func.vmap(torch.func.grad(penalty))(cps)
    for c, g in zip(cps, grads):
        c = c.clone().requires_grad_(True)
        (ref,) = torch.autograd.grad(penalty(c), c)
        torch.testing.assert_close(g, ref, rtol=1e-10, atol=1e-12 * float(ref.abs().max()))


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_quick_run_writes_table_plot_and_lowers_snap(tmp_path, capsys):
    result = ex.main(["--quick", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert "reach only" in out and "snap penalty" in out and "RESULT " in out
    assert (tmp_path / "snap.png").read_bytes()[:4] == b"\x89PNG"
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["rows"] == result["rows"]
    plain, penalised = result["rows"]
    assert penalised["peak_snap_mean"] < plain["peak_snap_mean"]
