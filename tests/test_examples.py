"""The examples run end to end in their small (CI) mode."""

from __future__ import annotations

import json
import subprocess
import sys

from tests._examples import EXAMPLES, run_quick


def test_optimize_trajectory_quick(tmp_path):
    doc = run_quick("optimize_trajectory.py", tmp_path)
    res = doc["results"]
    start, exact = res["start"], res["exact"]
    # the exact-snap optimum has lower true flange snap than the unoptimised start ...
    assert exact["rms_snap"] < start["rms_snap"]
    assert exact["peak_snap"] < start["peak_snap"]
    # ... while still passing through the waypoints (sigma = 1 mm in the loss)
    assert exact["waypoint_error_mm"] < 0.5
    # the nested-jvp penalty computes the same number as the exact one
    assert abs(doc["nested_jvp_value"] - doc["exact_value"]) <= 1e-9 * abs(doc["exact_value"])
    for name in doc["plots"]:
        assert (tmp_path / name).stat().st_size > 1000
    assert set(res) == {"start", "exact", "fd", "fd-fine", "joint", "nested-jvp"}
    # each Cartesian method's own snap integral on its grid, against a converged exact one: the
    # exact snap is exact at every sample (Simpson's error only); the 4th-difference stencil on
    # the same grid misses the ends and carries its own dt^2 error
    assert 0.0 <= res["exact"]["penalty_rel_error"] < res["fd"]["penalty_rel_error"]
    assert res["fd"]["penalty_rel_error"] > 0.1
    # 16 times the samples bring the stencil nearer (its error falls as 1/N), not to the exact
    assert res["exact"]["penalty_rel_error"] < res["fd-fine"]["penalty_rel_error"]
    assert res["fd-fine"]["penalty_rel_error"] < 0.5 * res["fd"]["penalty_rel_error"]


def test_optimize_trajectory_runs_without_the_examples_extra(tmp_path):
    """After a plain install (no tqdm) the example runs, says what it skips and names the extra.

    (matplotlib cannot be hidden here: pytorch_kinematics, a core dependency, imports it.)
    """
    script = EXAMPLES / "optimize_trajectory.py"
    code = (
        "import runpy, sys\n"
        "sys.modules['tqdm'] = None\n"  # None in sys.modules: 'import tqdm' raises ImportError
        f"sys.argv = [{str(script)!r}, '--quick', '--adam', '2', '--lbfgs', '2', '--out', "
        f"{str(tmp_path)!r}]\n"
        f"runpy.run_path({str(script)!r}, run_name='__main__')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-4000:]
    assert "tqdm not installed (no progress bar)" in r.stderr
    assert "pip install -e '.[examples]'" in r.stderr
    doc = json.loads(r.stdout.strip().splitlines()[-1][len("RESULT ") :])
    assert doc == json.loads((tmp_path / "results.json").read_text())


def test_optimize_trajectory_exact_grid_of_its_own():
    """``--exact-samples`` gives the exact method its own grid (the others keep ``--samples``);
    its Simpson integral of the exact snap converges to the nested-jvp one on a fine grid."""
    import importlib.util

    import pytest
    import torch

    spec = importlib.util.spec_from_file_location("_opt_traj", EXAMPLES / "optimize_trajectory.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    args = mod.parse_args(["--quick", "--exact-samples", "21"])
    pb = mod.build_problem(args)
    assert mod.grid_for(pb, args, "exact").times.shape == (21,)
    assert mod.grid_for(pb, args, "fd").times.shape == (args.samples,)
    spline = mod.BSpline(pb["full"](pb["free0"]), mod.DEGREE, pb["T"])

    def grid(n):
        return mod.Grid(torch.linspace(0.0, pb["T"], n, dtype=mod.DTYPE), pb["t_way"])

    with torch.no_grad():
        ref = float(mod.nested_jvp_snap(pb, spline, grid(161))[0])
        errs = [abs(float(mod.exact_snap(pb, spline, grid(n))[0]) - ref) for n in (21, 41, 81)]
    assert errs[2] < errs[1] < errs[0] and errs[2] < 0.01 * ref
    with pytest.raises(SystemExit):
        mod.parse_args(["--quick", "--exact-samples", "20"])
