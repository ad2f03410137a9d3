"""The README shows real output: every Python example followed by an output block reproduces it.

Each ```python block that is immediately followed by a plain ``` block is executed in a fresh
namespace, and what it prints must equal that block character for character.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
import pytest
import torch

README = Path(__file__).resolve().parents[1] / "README.md"
# a python block (never crossing a fence) immediately followed by a plain output block
PAIRS = re.findall(
    r"```python\n((?:(?!```).)*?)```\n\n```\n(.*?)```", README.read_text(), flags=re.S
)


def test_readme_has_examples_with_output():
    assert len(PAIRS) >= 2


@pytest.mark.parametrize("code,expected", PAIRS, ids=[f"example{i}" for i in range(len(PAIRS))])
def test_readme_example_prints_what_it_shows(code, expected):
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float32)  # a fresh interpreter's default, as a reader runs it
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})
    finally:
        torch.set_default_dtype(previous)
    assert buf.getvalue() == expected


def test_readme_table1_is_the_real_output():
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "torch_hyper", "table1"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    assert out.strip() in README.read_text()


def test_readme_speed_tables_are_rendered_from_the_benchmark_results():
    """The README's tables are exactly what the benchmark scripts wrote (no hand-pasted numbers)."""
    import importlib.util

    path = README.parent / "benchmarks" / "render_readme.py"
    spec = importlib.util.spec_from_file_location("render_readme", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = README.read_text()
    assert "<!-- bench:" in text
    assert mod.render(text) == text, "run python benchmarks/render_readme.py"


def test_readme_profile_example_is_the_real_output(tmp_path, monkeypatch):
    """The profile section's input script and CLI call reproduce the CSV rows it shows."""
    import subprocess
    import sys

    text = README.read_text()
    script = re.search(
        r"```python\n(import numpy as np.*?np\.savez\(\"traj\.npz\".*?)```", text, re.S
    )
    shown = re.search(r"\$ torch-hyper profile (.*?)\n(.*?)```", text, re.S)
    assert script and shown
    monkeypatch.chdir(tmp_path)
    exec(compile(script.group(1), str(README), "exec"), {"__name__": "__readme__"})
    args = shown.group(1).split()
    root = README.parent
    args[args.index("--urdf") + 1] = str(root / args[args.index("--urdf") + 1])
    out = subprocess.run(
        [sys.executable, "-m", "torch_hyper", "profile", *args, "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    rows = [ln for ln in out.splitlines() if not ln.startswith("#")]
    expected = [ln for ln in shown.group(2).splitlines() if ln and not ln.startswith("#")]
    assert len(rows) == len(expected) and rows[0] == expected[0]  # the same header
    # the same numbers up to the machine's rounding: the fitted spline's snap amplifies the
    # rounding of its solve by about 1/dt^4 = 1e8 (the last 8 of 17 digits differ between an
    # Intel Xeon and an AMD EPYC), so the digits shown are compared to 1e-6
    for got, want in zip(rows[1:], expected[1:]):
        g, w = got.split(","), want.split(",")
        assert g[0] == w[0] and len(g) == len(w)
        np.testing.assert_allclose([float(v) for v in g[1:]], [float(v) for v in w[1:]], rtol=1e-6)
