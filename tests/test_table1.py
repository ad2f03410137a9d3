"""Table I of the paper (Section VI) reproduced by the paper chain, every printed entry."""

from __future__ import annotations

import math

import pytest
import torch

import torch_hyper as th
from torch_hyper.robots._paper import (
    PAPER_DELTA,
    TABLE1,
    iiwa7_paper,
    paper_hyper_state,
    paper_trajectory,
)

torch.set_default_dtype(torch.float64)

# Table I as printed (copied from the paper, independent of the module's copy)
PAPER = {
    1: (
        [[0.0000, 1.7673, -0.1831], [-1.7673, 0.0000, 0.7012], [0.1831, -0.7012, 0.0000]],
        [-104.7147, -633.1116, 42.0102],
    ),
    2: (
        [[-3.1569, -10.4905, 3.1640], [10.7473, -3.6150, -4.6457], [-0.6855, 5.2929, -0.5252]],
        [-1102.3410, 4633.7610, -12.8407],
    ),
    3: (
        [[57.3573, -22.6716, -37.8453], [15.8928, 66.7533, -1.1788], [-10.8391, -14.8594, 11.5108]],
        [34622.1900, -7395.5170, -6284.6980],
    ),
    4: (
        [
            [-257.5302, 393.9938, 219.1441],
            [-290.9113, -334.8075, 153.9624],
            [118.8654, 57.0856, -120.0204],
        ],
        [-236158.9000, -85392.0000, 85789.6300],
    ),
}
# unrounded orders 3-4 from an independent 40-digit computation (table1.json), 4 decimals
EXACT_A = {3: [34622.1867, -7395.5167, -6284.6978], 4: [-236158.885, -85391.9959, 85789.6341]}


@pytest.fixture(scope="module")
def state():
    return paper_hyper_state(0.7 * math.pi, 4)


@pytest.mark.parametrize("j", [1, 2, 3, 4])
def test_every_printed_entry_within_rounding(state, j):
    phi_paper, a_paper = (torch.tensor(x) for x in PAPER[j])
    phi, a = state.phi(j), state.a(j)
    # Phi is printed with 4 decimals: half a unit of the last digit
    assert (phi - phi_paper).abs().max() <= 5e-5
    # a_j: 4 decimals, or ~7 significant digits for the large entries
    tol = torch.clamp(2e-7 * a_paper.abs(), min=3e-4)
    assert torch.all((a - a_paper).abs() <= tol), (a - a_paper).tolist()


@pytest.mark.parametrize("j", [3, 4])
def test_against_unrounded_values(state, j):
    assert torch.allclose(state.a(j), torch.tensor(EXACT_A[j]), rtol=0, atol=6e-5)


def test_module_copy_of_table_is_the_paper(state):
    for j, (phi, a) in PAPER.items():
        assert torch.allclose(torch.tensor(TABLE1[j][0]), torch.tensor(phi), atol=0)
        assert torch.allclose(torch.tensor(TABLE1[j][1]), torch.tensor(a), atol=0)


def test_trajectory_closed_form_equals_hyper_evaluation():
    """q_k = delta_k sin t cos t evaluated on t + e with HyperTensor arithmetic (eq. (51))."""
    t = th.variable(torch.tensor(0.7 * math.pi), 6)
    delta = torch.tensor(PAPER_DELTA)
    q_hyper = delta * (torch.sin(t) * torch.cos(t)).unsqueeze(-1)
    q_closed = paper_trajectory(0.7 * math.pi, 6)
    assert torch.allclose(q_hyper.coeffs, q_closed.coeffs, atol=1e-13)


def test_plain_route_reproduces_table_too():
    s = iiwa7_paper().hyper_state(paper_trajectory(0.7 * math.pi, 4), method="poe")
    for j in range(1, 5):
        assert (s.phi(j) - torch.tensor(PAPER[j][0])).abs().max() <= 5e-5


def test_batched_times_contain_table_instant():
    t = torch.tensor([0.1, 0.7 * math.pi, 2.0])
    s = paper_hyper_state(t, 4)
    assert s.shape == (3,)
    assert (s.phi(4)[1] - torch.tensor(PAPER[4][0])).abs().max() <= 5e-5


def test_docstring_states_the_geometry_honestly():
    doc = iiwa7_paper.__doc__ or ""
    assert "not" in doc and "datasheet" in doc and "Schunk LWA 4D" in doc


def test_table1_chain_is_the_truthful_name_and_iiwa7_paper_its_alias():
    assert th.robots.iiwa7_paper is th.robots.table1_chain
    assert iiwa7_paper is th.robots.table1_chain


# the two routes agree to 1e-14 relative up to order 30; rounding grows with the order
# (coefficients ~1e5 from cancelling terms): 2.5e-7 relative observed at order 64
@pytest.mark.parametrize("order,rtol", [(21, 1e-12), (30, 1e-12), (64, 1e-5)])
def test_table1_any_order_no_overflow(order, rtol):
    """Finding: ``torch-hyper table1 --order 21..64`` printed an ``OverflowError`` traceback
    (``math.factorial(j) * tensor`` past int64). Expected: values for every order; orders 1-4
    still the paper's; the top order equals j! times the coefficient of the product-of-
    exponentials route (HyperTensor arithmetic, not Theorem 2)."""
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "torch_hyper", "table1", "--order", str(order), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    doc = __import__("json").loads(r.stdout)
    assert sorted(doc["orders"], key=int) == [str(j) for j in range(1, order + 1)]
    phi4 = torch.tensor(doc["orders"]["4"]["Phi"])
    assert (phi4 - torch.tensor(PAPER[4][0])).abs().max() <= 5e-5
    poe = iiwa7_paper().hyper_state(paper_trajectory(0.7 * math.pi, order), method="poe")
    top = poe.coeffs[order] * float(math.prod(range(1, order + 1)))  # exact j!, one rounding
    got_a = torch.tensor(doc["orders"][str(order)]["a"])
    got_phi = torch.tensor(doc["orders"][str(order)]["Phi"])
    scale = top.abs().max()
    assert (got_a - top[:, 3]).abs().max() <= rtol * scale
    assert (got_phi - top[:, :3]).abs().max() <= rtol * scale


def test_table1_text_at_order_21_prints_the_table():
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-m", "torch_hyper", "table1", "--order", "21"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert any(line.lstrip().startswith("21 ") for line in r.stdout.splitlines())
    assert "all printed entries reproduced: yes" in r.stdout


def test_table1_library_module_formats_without_the_cli():
    from torch_hyper.table1 import format_table1, paper_values_at, table1_values

    values = table1_values(0.7 * math.pi, 4)
    text = format_table1(values, paper_values_at(0.7 * math.pi), 0.7 * math.pi, 4, "float64")
    assert "all printed entries reproduced: yes" in text
    assert paper_values_at(1.0) == {}
