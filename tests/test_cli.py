"""The ``torch-hyper`` command line, run as a subprocess."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import pytest

from torch_hyper.cli import main, parse_number

PHI4_ROW0 = [-257.5302, 393.9938, 219.1441]
A4 = [-236158.9, -85392.0, 85789.63]


def _run(*args, exe=(sys.executable, "-m", "torch_hyper")):
    return subprocess.run([*exe, *args], capture_output=True, text=True, timeout=300)


def test_table1_default_prints_the_table_with_paper_and_diff():
    r = _run("table1")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "TABLE I" in out and "0.7 pi" in out
    # every printed paper entry appears (as computed, rounded to 4 decimals, and as paper)
    for j, value in [(1, "1.7673"), (2, "-10.4905"), (3, "66.7533"), (4, "393.9938")]:
        assert out.count(value) >= 2, (j, value)
    assert "-236158.8850" in out and "-236158.9000" in out
    assert "all printed entries reproduced: yes" in out
    rows = [line for line in out.splitlines() if line.lstrip().startswith(("1 ", "4 "))]
    assert len(rows) == 2


def test_table1_json():
    r = _run("table1", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc) == {"t", "order", "orders"}
    assert doc["order"] == 4 and math.isclose(doc["t"], 0.7 * math.pi)
    assert sorted(doc["orders"]) == ["1", "2", "3", "4"]
    o4 = doc["orders"]["4"]
    assert len(o4["Phi"]) == 3 and all(len(row) == 3 for row in o4["Phi"])
    assert all(abs(a - b) <= 5e-5 for a, b in zip(o4["Phi"][0], PHI4_ROW0))
    assert all(abs(a - b) <= max(3e-4, 2e-7 * abs(b)) for a, b in zip(o4["a"], A4))


def test_table1_order6_and_expression_time():
    r = _run("table1", "--order", "6", "--t", "7*pi/10", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert sorted(doc["orders"]) == [str(j) for j in range(1, 7)]
    assert abs(doc["orders"]["4"]["Phi"][0][1] - PHI4_ROW0[1]) <= 5e-5
    text = _run("table1", "--order", "6").stdout
    assert any(line.lstrip().startswith("6 ") for line in text.splitlines())


def test_table1_other_time_has_no_paper_columns():
    r = _run("table1", "--t", "1.0")
    assert r.returncode == 0
    assert "paper prints values only at t = 0.7*pi" in r.stdout
    assert "Phi_j paper" not in r.stdout


def test_table1_float32():
    r = _run("table1", "--dtype", "float32", "--json")
    assert r.returncode == 0, r.stderr
    phi = json.loads(r.stdout)["orders"]["4"]["Phi"][0]
    assert all(abs(a - b) <= 1e-3 for a, b in zip(phi, PHI4_ROW0))


BAD_INPUTS = [
    ("table1", "--t", "abc"),
    ("table1", "--t", "__import__('os').system('echo hi')"),
    ("table1", "--t", "1/0"),
    ("table1", "--t", "10**10**10"),
    ("table1", "--order", "0"),
    ("table1", "--order", "-3"),
    ("table1", "--order", "two"),
    ("table1", "--dtype", "float16"),
    ("table1", "--bogus"),
]


@pytest.mark.parametrize("args", [BAD_INPUTS[1], BAD_INPUTS[4]])
def test_bad_input_one_line_exit_2_subprocess(args):
    r = _run(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "error" in lines[0] and "Traceback" not in r.stderr
    assert r.stdout == ""


@pytest.mark.parametrize("args", BAD_INPUTS)
def test_bad_input_one_line_exit_2(args, capsys):
    """Same contract in-process (faster): SystemExit(2) or return 2, one stderr line."""
    try:
        code = main(list(args))
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("torch-hyper") and ": error: " in lines[0]
    assert captured.out == ""


def test_console_script():
    exe = shutil.which("torch-hyper")
    if exe is None:
        pytest.skip("torch-hyper console script not installed in this environment")
    r = _run("table1", "--json", exe=(exe,))
    assert r.returncode == 0 and json.loads(r.stdout)["order"] == 4


def test_no_command_is_usage_error():
    r = _run()
    assert r.returncode == 2


@pytest.mark.parametrize(
    "text,value",
    [
        ("0.7*pi", 0.7 * math.pi),
        ("2", 2.0),
        ("-1.5e-3", -1.5e-3),
        ("(1+2)*3/4", 2.25),
        ("2**-1", 0.5),
        ("tau/2 - pi", 0.0),
        ("+e", math.e),
    ],
)
def test_parse_number_accepts(text, value):
    assert math.isclose(parse_number(text), value, abs_tol=1e-15)


@pytest.mark.parametrize(
    "text",
    [
        "",
        "pi()",
        "x",
        "1 if 1 else 2",
        "[1]",
        "True",
        "1j",
        "().__class__",
        "2 % 3",
        "'1'",
        "1e400",
        "9" * 300,
    ],
)
def test_parse_number_rejects(text):
    with pytest.raises(ValueError):
        parse_number(text)


def test_order_upper_bound_is_one_line():
    r = _run("table1", "--order", "65")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "torch-hyper table1: error: argument --order: order must be <= 64, got 65"
    ]


def test_shared_checks_one_wording_for_library_and_cli():
    """Positive ints, choices and dims are checked in one place (torch_hyper._checks)."""
    import numpy as np

    from torch_hyper._checks import check_choice, check_dims, check_positive_int
    from torch_hyper.profile import ProfileInput, profile
    from torch_hyper.robots import iiwa7

    for bad in (0, -1, True, 1.5, "2"):
        with pytest.raises(ValueError, match="chunk must be a positive integer"):
            check_positive_int("chunk", bad)
    assert check_positive_int("chunk", 3) == 3
    data = ProfileInput("x", np.zeros((1, 8, 7)), None, 0.1)
    for kw in ({"chunk": 0}, {"threads": 0}, {"window": -2}):
        name = next(iter(kw))
        with pytest.raises(ValueError, match=f"{name} must be a positive integer"):
            profile(iiwa7().screw_chain, data, **kw)
    with pytest.raises(ValueError, match="dtype must be one of 'float64', 'float32'"):
        check_choice("dtype", "float16", ("float64", "float32"))
    with pytest.raises(ValueError, match=r"q must have shape \(N, T, n\), got \(8, 7\)"):
        check_dims("q", (8, 7), 3, "(N, T, n)")


def test_library_modules_never_import_the_command_line():
    """No cycle: cli imports the libraries (profile, table1, robots), never the reverse."""
    import ast
    from pathlib import Path

    import torch_hyper

    root = Path(torch_hyper.__file__).parent
    files = [*sorted((root / "profile").glob("*.py")), *sorted((root / "robots").glob("*.py"))]
    files.append(root / "table1.py")
    for path in files:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                module = ("." * node.level) + (node.module or "")
                names = [a.name for a in node.names]
                assert "cli" not in module.split(".") and "cli" not in names, (path, module)
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys, torch_hyper.profile, torch_hyper.table1; "
            "print('torch_hyper.cli' in sys.modules)",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.stdout.strip() == "False", r.stderr


@pytest.mark.parametrize("dtype, rtol", [("float64", 1e-12), ("float32", 1e-5)])
def test_profile_torques_at_rest_are_pinocchio_gravity_torques(tmp_path, capsys, dtype, rtol):
    """A robot held still (given derivatives all zero): per joint, peak and RMS of tau are
    |g(q)| (Pinocchio's computeGeneralizedGravity), and the torque rate is exactly zero."""
    np = pytest.importorskip("numpy")
    pin = pytest.importorskip("pinocchio")
    from torch_hyper.robots import IIWA7_URDF_PATH

    q = np.array([[0.3, -0.7, 0.4, 1.1, -0.2, 0.6, 0.1], [0.0, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0]])
    qs = np.repeat(q[:, None, :], 5, axis=1)  # (2, 5, 7) samples of a pose held still
    zeros = np.zeros_like(qs)
    src = tmp_path / "still.npz"
    np.savez(src, q=qs, qd=zeros, qdd=zeros, qddd=zeros, qdddd=zeros)
    rc = main(
        ["profile", "--robot", "iiwa7", "--input", str(src), "--torques", "--json"]
        + ["--dtype", dtype, "--no-progress"]
    )
    out, err = capsys.readouterr()
    assert rc == 0, err
    doc = json.loads(out)
    model = pin.buildModelFromUrdf(str(IIWA7_URDF_PATH))
    data = model.createData()
    for k, traj in enumerate(doc["trajectories"]):
        g = np.abs(pin.computeGeneralizedGravity(model, data, q[k]))
        tol = rtol * g.max()
        for key in ("tau_peak", "tau_rms"):
            assert np.all(np.abs(np.array(traj["torques"][key]) - g) <= tol), (k, key)
        assert traj["torques"]["tau_rate_peak"] == [0.0] * 7
        assert traj["torques"]["tau_rate_rms"] == [0.0] * 7
        assert traj["snap"] == {"peak": 0.0, "rms": 0.0}


def test_profile_torques_needs_inertials_subprocess(tmp_path):
    """--torques on a URDF without <inertial>: exit 2, one line on stderr naming the joint."""
    np = pytest.importorskip("numpy")
    urdf = tmp_path / "bare.urdf"
    urdf.write_text(
        '<robot name="bare"><link name="base"/><link name="arm"/>'
        '<joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        "</robot>"
    )
    src = tmp_path / "q.npz"
    np.savez(src, q=np.zeros((1, 8, 1)), dt=0.01)
    r = _run("profile", "--urdf", str(urdf), "--end-link", "arm", "--input", str(src), "--torques")
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("torch-hyper profile: error: ")
    assert "--torques" in lines[0] and "'shoulder'" in lines[0] and "<inertial>" in lines[0]


def _has_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def test_profile_csv_outputs_carry_the_files_traj_ids(tmp_path, capsys):
    """Finding: for a CSV input every output named trajectories by their order of appearance
    (ids 7, 3, 5 came out as 0, 1, 2) with no trace of the file's own ``traj`` ids. Expected:
    ``index``/the JSON order/--plot-index stay positions (as for .npz), and the outputs carry
    the ids: ``"traj"`` in JSON, a ``# traj`` line in CSV, and the ids in error messages. The
    trajectory with id 3 is held still: its entry alone has zero velocity and snap."""
    np = pytest.importorskip("numpy")
    rng = np.random.default_rng(5)
    ids = [7, 3, 5]
    arrays = [rng.uniform(-1.0, 1.0, (3, 6, 7)) for _ in range(5)]  # q, qd, ..., qdddd
    for d in arrays[1:]:
        d[1] = 0.0  # id 3 (position 1) at rest
    groups = ("q", "qd", "qdd", "qddd", "qdddd")
    header = "traj,t," + ",".join(f"{g}{i}" for g in groups for i in range(7))
    rows = [header]
    for k, tid in enumerate(ids):
        for s in range(6):
            vals = [tid, 0.1 * s] + [a[k, s, j] for a in arrays for j in range(7)]
            rows.append(",".join(repr(float(v)) for v in vals))
    src = tmp_path / "ids.csv"
    src.write_text("\n".join(rows) + "\n")
    npz = tmp_path / "same.npz"
    np.savez(npz, **dict(zip(groups, arrays)))
    base = ["profile", "--robot", "iiwa7", "--no-progress", "--json", "--input"]
    docs = []
    for path in (src, npz):
        assert main(base + [str(path)]) == 0
        docs.append(json.loads(capsys.readouterr().out))
    by_csv, by_npz = docs[0]["trajectories"], docs[1]["trajectories"]
    assert [e["traj"] for e in by_csv] == ids
    assert all("traj" not in e for e in by_npz)  # an .npz has no ids: its output is unchanged
    assert [{k: v for k, v in e.items() if k != "traj"} for e in by_csv] == by_npz
    assert by_csv[1]["velocity"] == {"peak": 0.0, "rms": 0.0} == by_csv[1]["snap"]
    assert all(by_csv[k]["velocity"]["peak"] > 0 for k in (0, 2))
    out = tmp_path / "out.csv"
    assert main(base[:-2] + ["--input", str(src), "--output", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert "# traj (ids of the input, row by row): 7,3,5" in lines
    table = [r.split(",") for r in lines if not r.startswith("#")]
    assert [r[0] for r in table] == ["index", "0", "1", "2"]
    assert float(table[2][1]) == 0.0 and float(table[1][1]) == by_csv[0]["velocity"]["peak"]
    # errors name the id too: a time grid that is not uniform (no derivative columns)
    bad = tmp_path / "grid.csv"
    head = "traj,t," + ",".join(f"q{i}" for i in range(7))
    grids = {4: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6], 9: [0.0, 0.1, 0.2, 0.3, 0.45, 0.5, 0.6]}
    body = [f"{tid},{t}," + ",".join(["0.1"] * 7) for tid, ts in grids.items() for t in ts]
    bad.write_text("\n".join([head, *body]) + "\n")
    assert main(base + [str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "worst step is trajectory 1, samples 3..4 (traj id 9)" in err[0]
    if _has_matplotlib():  # --plot needs the extra
        png = tmp_path / "p.png"
        args = base[:-2] + ["--input", str(src), "--plot", str(png), "--plot-index", "7"]
        assert main(args) == 2
        assert "is a position, not a traj id" in capsys.readouterr().err and not png.exists()
    huge = tmp_path / "huge.csv"
    huge.write_text(f"{head}\n9007199254740993,0," + ",".join(["0"] * 7) + "\n")
    assert main(base + [str(huge)]) == 2
    assert "below 2^53" in capsys.readouterr().err
