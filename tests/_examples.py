"""Running an example script in its small (CI) mode and reading its machine-readable result."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_quick(script: str, out: Path) -> dict:
    """Run ``examples/<script> --quick --out <out>``; return its ``RESULT {...}`` line as a dict.

    Checks the exit code, that the last printed line is the result, and that it equals the
    ``results.json`` the script wrote.
    """
    cmd = [sys.executable, str(EXAMPLES / script), "--quick", "--out", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-4000:]
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("RESULT ")
    doc = json.loads(last[len("RESULT ") :])
    assert doc == json.loads((out / "results.json").read_text())
    return doc
