"""``torch-hyper profile`` against independent end-effector derivatives.

References, none computed by torch_hyper:

* iiwa 7: nested reverse-mode autograd through pytorch-kinematics' own FK (pk's own URDF reader,
  float64 chain) of the sinusoidal joint trajectory, batched over the samples (each sample
  depends only on its own time, so the gradient of the sum over samples is the per-sample
  derivative);
* a generated RRP URDF (two revolute z joints, a prismatic z joint, a fixed tool offset): the
  closed-form position of its tool frame, differentiated the same way;
* the spline fit: ``scipy.interpolate.make_interp_spline`` (degree 5 and 7, not-a-knot).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import pytorch_kinematics as pk
import torch
from scipy.interpolate import make_interp_spline

from torch_hyper import cli
from torch_hyper.pk import build_serial_chain_from_urdf, screw_chain_from_pk
from torch_hyper.profile import InterpolatingSpline, end_link_derivatives, load_input
from torch_hyper.robots import IIWA7_URDF_PATH

ORDER = 4
NAMES = ("velocity", "acceleration", "jerk", "snap")
NAMES_Q = ("qd", "qdd", "qddd", "qdddd")

# ------------------------------------------------------------------------------ trajectories


def _sinusoid_params(n_traj: int, n_joints: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.2, 0.8, (n_traj, 1, n_joints))
    omega = rng.uniform(0.8, 2.5, (n_traj, 1, n_joints))
    phase = rng.uniform(-math.pi, math.pi, (n_traj, 1, n_joints))
    offset = rng.uniform(-0.5, 0.5, (n_traj, 1, n_joints))
    return amp, omega, phase, offset


def sinusoid_derivatives(params: tuple[np.ndarray, ...], t: np.ndarray) -> list[np.ndarray]:
    """Closed form: d^j/dt^j [a sin(w t + p) + b] = a w^j sin(w t + p + j pi/2) (+ b at j=0)."""
    amp, omega, phase, offset = params
    arg = omega * t[None, :, None] + phase
    out = [amp * np.sin(arg) + offset]
    out += [amp * omega**j * np.sin(arg + j * math.pi / 2) for j in range(1, ORDER + 1)]
    return out


def _autograd_derivatives(position, params, t: np.ndarray) -> np.ndarray:
    """(ORDER+1, N, T, 3) derivatives of ``position(q)`` along the sinusoid, nested autograd."""
    amp, omega, phase, offset = (torch.as_tensor(p, dtype=torch.float64) for p in params)
    tt = torch.as_tensor(t, dtype=torch.float64).expand(amp.shape[0], -1).clone()
    tt.requires_grad_(True)
    q = amp * torch.sin(omega * tt[..., None] + phase) + offset  # (N, T, n)
    r = position(q)  # (N, T, 3)
    out = np.zeros((ORDER + 1,) + tuple(r.shape))
    out[0] = r.detach().numpy()
    for c in range(3):
        d = r[..., c]
        for j in range(1, ORDER + 1):
            (d,) = torch.autograd.grad(d.sum(), tt, create_graph=True)
            out[j, ..., c] = d.detach().numpy()
    return out


def _peak_rms(dr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norms = np.linalg.norm(dr[1:], axis=-1)  # (4, N, T)
    return norms.max(-1).T, np.sqrt((norms**2).mean(-1)).T


def _iiwa_pk_position():
    chain = pk.build_chain_from_urdf(IIWA7_URDF_PATH.read_text()).to(dtype=torch.float64)
    ee = chain.frame_to_idx["iiwa_link_ee"]

    def position(q):
        # analytical_grad=False: pk's default attaches a first-order-only custom backward,
        # whose second derivatives are wrong
        m = chain.forward_kinematics_tensor(q.reshape(-1, 7), analytical_grad=False)[ee]
        return m[:, :3, 3].reshape(q.shape[:-1] + (3,))

    return position


RRP = dict(h=0.3, l1=0.45, l2=0.35, l3=0.12)


def rrp_urdf() -> str:
    """Two revolute z joints, a prismatic z joint and a fixed tool offset along x."""
    h, l1, l2, l3 = RRP["h"], RRP["l1"], RRP["l2"], RRP["l3"]
    joints = [
        ("j1", "revolute", "base", "link1", f"0 0 {h}", "0 0 1"),
        ("j2", "revolute", "link1", "link2", f"{l1} 0 0", "0 0 1"),
        ("j3", "prismatic", "link2", "link3", f"{l2} 0 0", "0 0 1"),
        ("tool_joint", "fixed", "link3", "tool", f"{l3} 0 0", None),
    ]
    out = ['<robot name="rrp">'] + [
        f'  <link name="{n}"/>' for n in ("base", "link1", "link2", "link3", "tool")
    ]
    for name, kind, parent, child, xyz, axis in joints:
        out.append(f'  <joint name="{name}" type="{kind}">')
        out.append(f'    <parent link="{parent}"/><child link="{child}"/>')
        out.append(f'    <origin xyz="{xyz}" rpy="0 0 0"/>')
        if axis:
            out.append(f'    <axis xyz="{axis}"/>')
            out.append('    <limit lower="-3" upper="3" effort="1" velocity="1"/>')
        out.append("  </joint>")
    return "\n".join(out + ["</robot>"])


def rrp_position(q):
    """Closed-form tool position of :func:`rrp_urdf`."""
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    reach = RRP["l2"] + RRP["l3"]
    x = RRP["l1"] * torch.cos(q1) + reach * torch.cos(q1 + q2)
    y = RRP["l1"] * torch.sin(q1) + reach * torch.sin(q1 + q2)
    z = RRP["h"] + q3
    return torch.stack([x, y, z], -1)


def _run_main(args, capsys):
    rc = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def _doc_arrays(doc) -> tuple[np.ndarray, np.ndarray]:
    trajs = doc["trajectories"]
    peak = np.array([[t[k]["peak"] for k in NAMES] for t in trajs])
    rms = np.array([[t[k]["rms"] for k in NAMES] for t in trajs])
    return peak, rms


def _rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-12)))


# ------------------------------------------------------------------------------------- tests


def test_screw_chain_from_urdf_matches_pk_fk_and_autograd():
    """The fast path (pk bridge screws + Theorem 2) against nested autograd through pk's FK."""
    params = _sinusoid_params(2, 7, seed=1)
    t = np.linspace(0.0, 2.0, 5)
    dq = sinusoid_derivatives(params, t)
    chain = build_serial_chain_from_urdf(IIWA7_URDF_PATH.read_text(), "iiwa_link_ee")
    screw = screw_chain_from_pk(chain)
    got = end_link_derivatives(screw, torch.as_tensor(np.stack(dq))).numpy()
    ref = _autograd_derivatives(_iiwa_pk_position(), params, t)
    for j in range(ORDER + 1):
        scale = np.abs(ref[j]).max()
        # pk's own reader rounds the geometry to float32: about 1e-7 relative
        assert np.abs(got[j] - ref[j]).max() <= 1e-6 * scale, j


def test_profile_json_contract_iiwa_given_derivatives(tmp_path):
    """The contract, as a subprocess: --urdf F --end-link L --input X.npz --json."""
    params = _sinusoid_params(3, 7, seed=2)
    t = np.linspace(0.0, 3.0, 7)
    q, qd, qdd, qddd, qdddd = sinusoid_derivatives(params, t)
    path = tmp_path / "sin.npz"
    np.savez(path, q=q, qd=qd, qdd=qdd, qddd=qddd, qdddd=qdddd)
    r = subprocess.run(
        [sys.executable, "-m", "torch_hyper", "profile", "--urdf", str(IIWA7_URDF_PATH)]
        + ["--end-link", "iiwa_link_ee", "--input", str(path), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)  # stdout is clean JSON (no progress bar)
    assert len(doc["trajectories"]) == 3
    assert doc["fit"]["method"] == "given derivatives"
    peak, rms = _doc_arrays(doc)
    ref_peak, ref_rms = _peak_rms(_autograd_derivatives(_iiwa_pk_position(), params, t))
    assert _rel_err(peak, ref_peak) <= 1e-6
    assert _rel_err(rms, ref_rms) <= 1e-6


def test_profile_rrp_closed_form_derivatives_and_spline(tmp_path, capsys):
    """Small generated URDF with a prismatic joint: closed form; and the dt (spline) path."""
    urdf = tmp_path / "rrp.urdf"
    urdf.write_text(rrp_urdf())
    params = _sinusoid_params(4, 3, seed=3)
    t = np.arange(401) * 0.005  # 2 s
    dq = sinusoid_derivatives(params, t)
    ref_peak, ref_rms = _peak_rms(_autograd_derivatives(rrp_position, params, t))
    exact = tmp_path / "exact.npz"
    np.savez(exact, q=dq[0], qd=dq[1], qdd=dq[2], qddd=dq[3], qdddd=dq[4])
    sampled = tmp_path / "sampled.npz"
    np.savez(sampled, q=dq[0], dt=np.float64(0.005))
    base = ["profile", "--urdf", urdf, "--end-link", "tool", "--json", "--no-progress"]
    rc, out, _ = _run_main(base + ["--input", exact, "--chunk", "3"], capsys)
    assert rc == 0
    peak, rms = _doc_arrays(json.loads(out))
    assert _rel_err(peak, ref_peak) <= 1e-10
    assert _rel_err(rms, ref_rms) <= 1e-10
    # Spline path: quintic not-a-knot fit of samples 5 ms apart. Its derivative error is
    # O(dt^(6-j)), largest at the one-sided ends; observed relative errors of peak and RMS:
    # velocity 1e-13, acceleration 1e-8, jerk 4e-9, snap 1e-5. Tolerances about 10x that.
    rc, out, _ = _run_main(base + ["--input", sampled, "--threads", "2", "--chunk", "1"], capsys)
    assert rc == 0
    doc = json.loads(out)
    assert doc["fit"]["method"] == "interpolating B-spline" and doc["fit"]["degree"] == 5
    assert doc["fit"]["end_conditions"] == "not-a-knot" and doc["fit"]["dt"] == 0.005
    peak, rms = _doc_arrays(doc)
    tol = np.array([1e-11, 1e-7, 5e-8, 1e-4])  # velocity .. snap
    assert np.all(np.abs(peak - ref_peak) / ref_peak <= tol)
    assert np.all(np.abs(rms - ref_rms) / ref_rms <= tol)


@pytest.mark.parametrize("degree", [5, 7])
def test_interpolating_spline_is_scipys_not_a_knot_spline(degree):
    rng = np.random.default_rng(degree)
    for n in (degree + 1, degree + 2, 40):
        dt = 0.03
        y = rng.standard_normal((n, 5))
        got = InterpolatingSpline(n, dt, degree).derivatives(y, ORDER)
        ref = make_interp_spline(np.arange(n) * dt, y, k=degree)
        for j in range(ORDER + 1):
            want = ref(np.arange(n) * dt, nu=j)
            assert np.abs(got[j] - want).max() <= 1e-9 * np.abs(want).max(), (n, j)


def test_csv_input_and_csv_output_and_plot(tmp_path, capsys):
    urdf = tmp_path / "rrp.urdf"
    urdf.write_text(rrp_urdf())
    params = _sinusoid_params(2, 3, seed=4)
    t = 0.25 + np.arange(6) * 0.1
    dq = sinusoid_derivatives(params, t)
    ref_peak, ref_rms = _peak_rms(_autograd_derivatives(rrp_position, params, t))
    lines = [
        "# sinusoids",
        "traj,t," + ",".join(f"{g}{i}" for g in ("q",) + NAMES_Q for i in range(3)),
    ]
    for k in range(2):
        for i in range(len(t)):
            vals = [7 - k, t[i]] + [dq[j][k, i, m] for j in range(5) for m in range(3)]
            lines.append(",".join(repr(float(v)) for v in vals))
    src = tmp_path / "traj.csv"
    src.write_text("\n".join(lines) + "\n")
    out_csv, png = tmp_path / "out.csv", tmp_path / "plot.png"
    args = ["profile", "--urdf", urdf, "--end-link", "tool", "--input", src, "--output", out_csv]
    rc, out, err = _run_main(args + ["--plot", png, "--plot-index", "1", "0"], capsys)
    assert rc == 0, err
    assert out == ""
    text = out_csv.read_text().splitlines()
    assert text[1].startswith("# fit:") and "given derivatives" in text[1]
    rows = [r for r in text if not r.startswith("#")]
    assert rows[0].split(",")[:3] == ["index", "velocity_peak", "velocity_rms"]
    vals = np.array([[float(v) for v in r.split(",")[1:]] for r in rows[1:]])
    assert _rel_err(vals[:, 0::2], ref_peak) <= 1e-10
    assert _rel_err(vals[:, 1::2], ref_rms) <= 1e-10
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def _npz(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


def _bad_files(tmp: Path) -> list[tuple[Path, str]]:
    good = np.zeros((2, 8, 7))
    nan = good.copy()
    nan[1, 3, 2] = np.nan
    garbage = tmp / "garbage.npz"
    garbage.write_bytes(b"this is not a zip file")
    ragged = tmp / "ragged.csv"
    ragged.write_text("traj,t,q0,q1,q2,q3,q4,q5,q6\n0,0,1,2,3,4,5,6,7\n0,0.1,1,2\n")
    uneven = tmp / "uneven.csv"
    rows = ["traj,t," + ",".join(f"q{i}" for i in range(7))]
    rows += [f"{k},{i * 0.1}," + ",".join(["0"] * 7) for k, m in ((0, 8), (1, 9)) for i in range(m)]
    uneven.write_text("\n".join(rows) + "\n")
    nonuniform = tmp / "nonuniform.csv"
    rows = ["traj,t," + ",".join(f"q{i}" for i in range(7))]
    rows += [f"0,{(i * 0.1) ** 1.5}," + ",".join(["0"] * 7) for i in range(8)]
    nonuniform.write_text("\n".join(rows) + "\n")
    return [
        (garbage, "not a readable .npz"),
        (_npz(tmp / "noq.npz", x=good, dt=0.1), "no array 'q'"),
        (_npz(tmp / "nodt.npz", q=good), "needs either 'dt'"),
        (_npz(tmp / "partial.npz", q=good, qd=good, qdd=good), "not qddd, qdddd"),
        (_npz(tmp / "joints.npz", q=np.zeros((2, 8, 6)), dt=0.1), "6 joints, the robot has 7"),
        (_npz(tmp / "nan.npz", q=nan, dt=0.1), "trajectory 1, sample 3, joint 2"),
        (
            _npz(tmp / "shape.npz", q=good, qd=good, qdd=good, qddd=good, qdddd=good[:, :5]),
            "'qdddd' has shape (2, 5, 7)",
        ),
        (_npz(tmp / "dt.npz", q=good, dt=-0.1), "'dt' must be positive"),
        (_npz(tmp / "short.npz", q=good[:, :4], dt=0.1), "at least 6 samples"),
        (_npz(tmp / "flat.npz", q=np.zeros((8, 7)), dt=0.1), "shape (N, T, n)"),
        (ragged, "data row 2"),
        (uneven, "different numbers of samples"),
        (nonuniform, "one uniform grid"),
        (tmp / "missing.npz", "no such file"),
    ]


def test_bad_files_fail_with_one_line_exit_2_and_write_nothing(tmp_path, capsys):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    target = out_dir / "result.json"
    for path, message in _bad_files(tmp_path):
        args = ["profile", "--robot", "iiwa7", "--input", path, "--output", target]
        rc, out, err = _run_main(args + ["--plot", out_dir / "p.png"], capsys)
        assert rc == 2, (path, err)
        assert out == ""
        lines = err.strip().splitlines()
        assert len(lines) == 1, err
        assert lines[0].startswith("torch-hyper profile: error: ")
        assert str(path) in lines[0] and message in lines[0], (message, lines[0])
        assert os.listdir(out_dir) == [], path


def test_bad_robot_arguments(tmp_path, capsys):
    urdf = tmp_path / "rrp.urdf"
    urdf.write_text(rrp_urdf())
    src = _npz(tmp_path / "ok.npz", q=np.zeros((1, 8, 3)), dt=0.1)
    rc, _, err = _run_main(["profile", "--urdf", urdf, "--input", src], capsys)
    assert rc == 2 and "--end-link" in err
    rc, _, err = _run_main(
        ["profile", "--urdf", urdf, "--end-link", "nope", "--input", src], capsys
    )
    assert rc == 2 and str(urdf) in err and "nope" in err and err.count("\n") == 1
    rc, _, err = _run_main(
        ["profile", "--urdf", urdf, "--end-link", "tool", "--input", src, "--output", "x.txt"],
        capsys,
    )
    assert rc == 2 and ".json or .csv" in err
    missing_dir = tmp_path / "no" / "such" / "out.json"
    rc, _, err = _run_main(
        ["profile", "--urdf", urdf, "--end-link", "tool", "--input", src, "--output", missing_dir],
        capsys,
    )
    assert rc == 2 and "not writable" in err and err.count("\n") == 1


def test_csv_samples_fit_equals_npz_dt_fit(tmp_path, capsys):
    """CSV with only q columns on a uniform grid (start 1.5 s) takes the spline path too."""
    urdf = tmp_path / "rrp.urdf"
    urdf.write_text(rrp_urdf())
    params = _sinusoid_params(2, 3, seed=6)
    t = np.arange(30) * 0.02
    q = sinusoid_derivatives(params, t)[0]
    npz = _npz(tmp_path / "s.npz", q=q, dt=0.02)
    lines = ["traj,t,q0,q1,q2"] + [
        ",".join(repr(float(v)) for v in [k, 1.5 + t[i], *q[k, i]])
        for k in range(2)
        for i in range(len(t))
    ]
    src = tmp_path / "s.csv"
    src.write_text("\n".join(lines) + "\n")
    # the same file as a spreadsheet exports it: UTF-8 with a byte-order mark
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + src.read_bytes())
    base = ["profile", "--urdf", urdf, "--end-link", "tool", "--json"]
    docs = []
    for path in (npz, src, bom):
        rc, out, err = _run_main(base + ["--input", path], capsys)
        assert rc == 0, err
        docs.append(json.loads(out))
    assert docs[1]["fit"]["method"] == "interpolating B-spline"
    assert docs[2]["trajectories"] == docs[1]["trajectories"]
    a, b = _doc_arrays(docs[0]), _doc_arrays(docs[1])
    # dt recovered from the CSV times differs from 0.02 by rounding (~1e-15 relative); the knots
    # i * dt then round differently, and the fit's 4th differences amplify rounding by about
    # |q| / (dt^4 |q|): ~3e-9 relative in snap here
    np.testing.assert_allclose(a[0], b[0], rtol=1e-7)
    np.testing.assert_allclose(a[1], b[1], rtol=1e-7)


def test_load_input_errors_are_value_errors(tmp_path):
    path = _npz(tmp_path / "x.npz", q=np.zeros((1, 8, 7)))
    with pytest.raises(ValueError, match="x.npz"):
        load_input(path, 7)


# ------------------------------------------------------------- issue 13: hardened profile CLI


def _rrp(tmp_path: Path) -> Path:
    urdf = tmp_path / "rrp.urdf"
    urdf.write_text(rrp_urdf())
    return urdf


def _one_line_error(rc: int, out: str, err: str) -> str:
    assert rc == 2, err
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("torch-hyper profile: error: ")
    return lines[0]


def _csv_q(path: Path, t: np.ndarray, q: np.ndarray) -> Path:
    """CSV with only q columns: t (T,), q (N, T, n)."""
    n = q.shape[2]
    lines = ["traj,t," + ",".join(f"q{i}" for i in range(n))]
    for k in range(q.shape[0]):
        for i in range(len(t)):
            lines.append(",".join(repr(float(v)) for v in [k, t[i], *q[k, i]]))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_epoch_time_stamps_relative_grid_tolerance(tmp_path, capsys):
    """Finding: with epoch stamps (1.7e9 s) a grid alternating 10 ms and 20 ms steps passed the
    absolute test (1e-9 max|t|) and was fitted as uniform (velocity peak 2.53 instead of 0.47).
    Expected: refused, naming the worst step; the same stamps on a uniform 10 ms grid accepted
    and fitted as the npz with dt = 0.01 is."""
    urdf = _rrp(tmp_path)
    params = _sinusoid_params(1, 3, seed=11)
    steps = np.tile([0.01, 0.02], 30)[:59]
    t_bad = 1.7e9 + np.r_[0.0, np.cumsum(steps)]
    q = sinusoid_derivatives(params, t_bad - 1.7e9)[0]
    bad = _csv_q(tmp_path / "alternating.csv", t_bad, q)
    base = ["profile", "--urdf", urdf, "--end-link", "tool", "--json"]
    line = _one_line_error(*_run_main(base + ["--input", bad], capsys))
    assert "one uniform grid" in line and "the worst step is trajectory 0, samples" in line
    assert "relative deviation" in line
    t_ok = np.arange(60) * 0.01
    q_ok = sinusoid_derivatives(params, t_ok)[0]
    good = _csv_q(tmp_path / "epoch.csv", 1.7e9 + t_ok, q_ok)
    rc, out, err = _run_main(base + ["--input", good], capsys)
    assert rc == 0, err
    npz = _npz(tmp_path / "epoch.npz", q=q_ok, dt=0.01)
    rc, out_npz, err = _run_main(base + ["--input", npz], capsys)
    assert rc == 0, err
    a, b = _doc_arrays(json.loads(out)), _doc_arrays(json.loads(out_npz))
    # the stamps carry 2.4e-7 s of rounding at 1.7e9 s: dt differs from 0.01 by ~1e-8
    # relative, which moves velocity by as much and snap by a few 1e-7
    np.testing.assert_allclose(a[0][:, :2], b[0][:, :2], rtol=1e-6)


@pytest.mark.parametrize(
    "arrays,first",
    [
        ({"dt": 1e-300}, 0),  # the spline's derivatives overflow (1 / dt^j): every trajectory
        ({"scale": 1e200}, 1),  # |q| = 1e200 with derivatives: trajectory 1's squares overflow
    ],
    ids=["dt=1e-300", "q=1e200"],
)
def test_non_finite_results_exit_2_and_write_nothing(tmp_path, capsys, arrays, first):
    """Finding: dt = 1e-300 or |q| = 1e200 exited 0 with inf/NaN, and --json printed
    ``Infinity``. Expected: exit 2 naming the first non-finite trajectory; no output at all."""
    urdf = _rrp(tmp_path)
    q = np.zeros((3, 40, 3))
    q[1] = np.sin(np.arange(40) * 0.1)[:, None]
    if "dt" in arrays:
        src = _npz(tmp_path / "x.npz", q=q, dt=arrays["dt"])
    else:
        big = q * arrays["scale"]
        src = _npz(tmp_path / "x.npz", q=big, qd=big, qdd=big, qddd=big, qdddd=big)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    base = ["profile", "--urdf", urdf, "--end-link", "tool", "--input", src]
    line = _one_line_error(*_run_main(base + ["--json"], capsys))
    assert f"x.npz: trajectory {first}:" in line and "not finite" in line
    args = base + ["--output", out_dir / "r.json", "--plot", out_dir / "p.png"]
    line = _one_line_error(*_run_main(args, capsys))
    assert f"trajectory {first}:" in line
    assert os.listdir(out_dir) == []  # the PNG used to be written before the failure


def test_json_output_is_strict():
    """Whatever reaches the writer, it never prints ``Infinity``/``NaN`` (not JSON)."""
    from torch_hyper.profile import ProfileResult, json_text

    result = ProfileResult(np.full((1, 4), np.inf), np.ones((1, 4)), {"method": "x"})
    with pytest.raises(ValueError):
        json_text(result, {})
    with pytest.raises(ValueError, match="trajectory 0: velocity peak is inf"):
        result.check_finite()


def test_npy_saved_under_npz_name_is_one_line(tmp_path, capsys):
    """Finding: a ``.npy`` saved under a ``.npz`` name gave a traceback."""
    path = tmp_path / "q.npz"
    with open(path, "wb") as fh:
        np.save(fh, np.zeros((2, 8, 7)))
    line = _one_line_error(*_run_main(["profile", "--robot", "iiwa7", "--input", path], capsys))
    assert str(path) in line and "is a .npy file" in line and "numpy.savez" in line


def test_output_paths_are_checked_before_any_work(tmp_path, capsys):
    """Finding: --output / --plot naming a directory or an unwritable place failed only after the
    whole run (traceback). Expected: exit 2 up front, before even the input is read (here the
    input does not exist, and the error is about the output)."""
    missing_input = tmp_path / "does-not-exist.npz"
    a_dir = tmp_path / "a_dir.json"
    a_dir.mkdir()
    cases = [
        (["--output", a_dir], "is a directory"),
        (["--plot", tmp_path], "is a directory"),
        (["--plot", "/proc/self/plot.png"], "is not writable"),
        (["--output", tmp_path / "f.json", "--plot", tmp_path / "f.json"], "the same file"),
    ]
    for extra, message in cases:
        args = ["profile", "--robot", "iiwa7", "--input", missing_input, *extra]
        line = _one_line_error(*_run_main(args, capsys))
        assert message in line and "does-not-exist" not in line, line


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write any file")
def test_read_only_output_file_is_refused_up_front(tmp_path, capsys):
    target = tmp_path / "ro.json"
    target.write_text("keep")
    target.chmod(0o444)
    args = ["profile", "--robot", "iiwa7", "--input", tmp_path / "nope.npz", "--output", target]
    line = _one_line_error(*_run_main(args, capsys))
    assert "not writable" in line
    assert target.read_text() == "keep"


def test_urdf_link_with_two_parent_joints_is_refused(tmp_path, capsys):
    """Finding: a link that is the child of two joints was accepted (pk keeps one parent: the
    geometry then differed from the file's by 0.7 m)."""
    text = rrp_urdf().replace(
        "</robot>",
        '  <joint name="extra" type="fixed"><parent link="base"/><child link="link2"/>'
        '<origin xyz="0.7 0 0"/></joint>\n</robot>',
    )
    urdf = tmp_path / "two_parents.urdf"
    urdf.write_text(text)
    src = _npz(tmp_path / "ok.npz", q=np.zeros((1, 8, 3)), dt=0.1)
    args = ["profile", "--urdf", urdf, "--end-link", "tool", "--input", src]
    line = _one_line_error(*_run_main(args, capsys))
    assert str(urdf) in line
    assert "link 'link2' is the child of 2 joints ('j2', 'extra')" in line


def test_robot_registry_feeds_the_robot_option(tmp_path, capsys, monkeypatch):
    """A robot = one registry entry: --robot NAME then gives what --urdf/--end-link give."""
    from torch_hyper.robots import ROBOTS, Limits, Robot

    assert ROBOTS["iiwa7"].urdf == IIWA7_URDF_PATH and ROBOTS["iiwa7"].end_link == "iiwa_link_ee"
    urdf = _rrp(tmp_path)
    entry = Robot(urdf, "tool", Limits((3.0,) * 3, (1.0,) * 3, (1.0,) * 3), "test RRP")
    monkeypatch.setitem(ROBOTS, "rrp", entry)
    params = _sinusoid_params(2, 3, seed=12)
    q = sinusoid_derivatives(params, np.arange(30) * 0.02)[0]
    src = _npz(tmp_path / "s.npz", q=q, dt=0.02)
    rc, out_robot, err = _run_main(["profile", "--robot", "rrp", "--input", src, "--json"], capsys)
    assert rc == 0, err
    rc, out_urdf, err = _run_main(
        ["profile", "--urdf", urdf, "--end-link", "tool", "--input", src, "--json"], capsys
    )
    assert rc == 0, err
    assert json.loads(out_robot)["trajectories"] == json.loads(out_urdf)["trajectories"]
    assert json.loads(out_robot)["robot"] == "rrp"


def test_windows_along_time_equal_the_whole_trajectory_fit():
    """Chunking along T: windowed spline fits (plus margin) equal scipy's fit of all samples."""
    rng = np.random.default_rng(5)
    n, dt = 3000, 0.004
    y = np.cumsum(rng.standard_normal((n, 4)), 0)  # a rough signal: the slowest decay case
    spline = InterpolatingSpline(n, dt, 5)
    ref = make_interp_spline(np.arange(n) * dt, y, k=5)
    for s0, s1 in [(0, 300), (300, 700), (1500, 1800), (2700, 3000)]:
        w0, w1 = spline.window(s0, s1)
        assert w1 - w0 < n  # a real window, not the whole trajectory
        got = spline.window_derivatives(y[w0:w1], w0, s0, s1, ORDER)
        for j in range(ORDER + 1):
            want = ref(np.arange(s0, s1) * dt, nu=j)
            assert np.abs(got[j] - want).max() <= 1e-9 * np.abs(want).max(), (s0, j)


def test_profile_tiles_along_time_give_the_same_numbers(tmp_path):
    """profile() with small windows along T (and several threads) equals one tile per
    trajectory, and both equal the closed-form reference."""
    from torch_hyper.profile import ProfileInput, profile

    urdf = rrp_urdf()
    screw = screw_chain_from_pk(build_serial_chain_from_urdf(urdf, "tool"))
    params = _sinusoid_params(3, 3, seed=13)
    t = np.arange(1000) * 0.002
    dq = sinusoid_derivatives(params, t)
    ref_peak, ref_rms = _peak_rms(_autograd_derivatives(rrp_position, params, t))
    given = ProfileInput("x", dq[0], dq[1:], None)
    whole = profile(screw, given, chunk=3, window=1000)
    tiled = profile(screw, given, chunk=2, window=97, threads=2)
    np.testing.assert_allclose(tiled.peak, whole.peak, rtol=1e-14)
    np.testing.assert_allclose(tiled.rms, whole.rms, rtol=1e-12)
    assert _rel_err(tiled.peak, ref_peak) <= 1e-10 and _rel_err(tiled.rms, ref_rms) <= 1e-10
    sampled = ProfileInput("x", dq[0], None, 0.002)
    a = profile(screw, sampled, chunk=3, window=1000)
    b = profile(screw, sampled, chunk=1, window=150, threads=2, keep=[1])
    np.testing.assert_allclose(b.peak, a.peak, rtol=1e-9)
    np.testing.assert_allclose(b.rms, a.rms, rtol=1e-9)
    assert b.curves[1].shape == (4, 1000) and np.isclose(b.curves[1].max(1), b.peak[1]).all()


def test_streamed_inputs_equal_in_memory_arrays(tmp_path, capsys):
    """CSV read in blocks (rows across block boundaries) and a compressed .npz (copied to a
    temporary file) give the numbers of the plain .npz."""
    urdf = _rrp(tmp_path)
    params = _sinusoid_params(2, 3, seed=14)
    t = np.arange(5000) * 0.002
    q = sinusoid_derivatives(params, t)[0]
    plain = _npz(tmp_path / "plain.npz", q=q, dt=0.002)
    packed = tmp_path / "packed.npz"
    np.savez_compressed(packed, q=q, dt=0.002)
    csv_path = _csv_q(tmp_path / "rows.csv", t, q)
    docs = []
    for src in (plain, packed, csv_path):
        args = ["profile", "--urdf", urdf, "--end-link", "tool", "--input", src, "--json"]
        rc, out, err = _run_main(args, capsys)
        assert rc == 0, err
        docs.append(_doc_arrays(json.loads(out)))
    np.testing.assert_array_equal(docs[1][0], docs[0][0])
    np.testing.assert_allclose(docs[2][0], docs[0][0], rtol=1e-6)  # dt from stamps: ~1e-15
    np.testing.assert_allclose(docs[2][1], docs[0][1], rtol=1e-6)


_RSS_CHILD = """
import sys
import matplotlib, numpy, scipy.interpolate, torch  # noqa: F401  (imports are not the run)
from torch_hyper import cli
import torch_hyper.profile  # noqa: F401


def status(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key):
                return int(line.split()[1]) / 1024


with open("/proc/self/clear_refs", "w") as fh:
    fh.write("5")  # reset the peak-RSS mark
base = status("VmRSS:")
rc = cli.main(sys.argv[1:])
print("GROWTH", rc, status("VmHWM:") - base)
"""


@pytest.mark.skipif(not Path("/proc/self/clear_refs").exists(), reason="needs Linux /proc")
def test_profile_peak_memory_is_bounded_in_T(tmp_path):
    """Finding: memory grew with T (one trajectory of T = 1e6 took 2.1 GB, --chunk could not
    help). Expected: bounded by the tile size. Two trajectories of T = 2e5 with --chunk 1 take
    about 140 MB here (the old code needed ~0.8 GB for this); asserted: < 400 MB growth."""
    t = np.arange(200_000) * 1e-3
    q = 0.3 * np.sin(t[None, :, None] * np.linspace(0.5, 2.0, 7)) * np.ones((2, 1, 1))
    src = _npz(tmp_path / "long.npz", q=q, dt=1e-3)
    del q, t
    r = subprocess.run(
        [sys.executable, "-c", _RSS_CHILD, "profile", "--robot", "iiwa7", "--input", str(src)]
        + ["--chunk", "1", "--output", str(tmp_path / "r.json")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    _, rc, growth = r.stdout.strip().splitlines()[-1].split()
    assert rc == "0"
    assert float(growth) < 400.0, growth
    doc = json.loads((tmp_path / "r.json").read_text())
    assert len(doc["trajectories"]) == 2 and doc["fit"]["samples"] == 200_000


def test_ctrl_c_stops_within_a_tile_exit_130_one_line(tmp_path):
    """Finding: with --threads >= 2 Ctrl-C waited for every chunk and printed a 20-line
    traceback. Expected: the pending tiles are cancelled, one line, exit 130, nothing written."""
    pytest.importorskip("tqdm")
    import signal
    import threading

    n = 40_000  # ~100 s of tiles at --chunk 1 here; stopped after the first ones
    q = 0.3 * np.sin(np.arange(16)[None, :, None] * 0.1 + np.arange(n)[:, None, None])
    src = _npz(tmp_path / "many.npz", q=q * np.ones((1, 1, 7)), dt=0.01)
    target = tmp_path / "r.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "torch_hyper", "profile", "--robot", "iiwa7", "--input", str(src)]
        + ["--chunk", "1", "--threads", "2", "--progress", "--output", str(target)],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
    )
    started = threading.Event()
    chunks: list[bytes] = []

    def read_stderr() -> None:
        assert proc.stderr is not None
        while data := proc.stderr.read1(4096):  # type: ignore[attr-defined]
            chunks.append(data)
            if b"traj" in b"".join(chunks):  # the progress bar: the tiles are running
                started.set()
        started.set()

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    assert started.wait(120), "the profile never started"
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=60)  # generous; a tile takes milliseconds
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(10)
    err = b"".join(chunks).decode()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = [ln.split("\r")[-1] for ln in err.splitlines() if ln.strip()]
    assert lines[-1] == "torch-hyper profile: interrupted; nothing written", err
    assert "interrupted" not in "".join(lines[:-1])  # the progress bar ended its own line
    done = [int(m) for m in __import__("re").findall(rf"(\d+)/{n}", err)]
    assert done and max(done) < n  # stopped early, not after every tile
    assert not target.exists() and not list(tmp_path.glob("*.tmp"))


# ------------------------------------------------------------ issue 11: profile --torques

IIWA_JOINTS = [f"iiwa_joint_{i}" for i in range(1, 8)]


def _pin_torques(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, qddd: np.ndarray):
    """(N, T, 7) tau and tau' of the iiwa 7 by Pinocchio: ``rnea``, and the chain rule
    ``dtau/dq q' + dtau/dv q'' + M q'''`` with ``computeRNEADerivatives`` (whose third output
    is the mass matrix M, upper triangle)."""
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromUrdf(str(IIWA7_URDF_PATH))
    assert list(model.names)[1:] == IIWA_JOINTS and model.nq == model.nv == 7
    data = model.createData()
    tau, rate = np.zeros(q.shape), np.zeros(q.shape)
    for i in np.ndindex(q.shape[:2]):
        tau[i] = pin.rnea(model, data, q[i], qd[i], qdd[i])
        dq, dv, m = pin.computeRNEADerivatives(model, data, q[i], qd[i], qdd[i])
        m = np.triu(m) + np.triu(m, 1).T
        rate[i] = dq @ qd[i] + dv @ qdd[i] + m @ qddd[i]
    return tau, rate


def _peak_rms_per_joint(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, T, n) -> (N, n) peak of |x| and RMS over the samples."""
    return np.abs(x).max(1), np.sqrt((x**2).mean(1))


def _close(got, want, rtol: float) -> None:
    """Per element, relative to the joint's largest reference value over all trajectories."""
    want = np.asarray(want)
    scale = np.abs(want).max(0, keepdims=True)
    assert np.all(np.abs(np.asarray(got) - want) <= rtol * scale), np.abs(got - want).max()


def _doc_torques(doc) -> dict[str, np.ndarray]:
    keys = ("tau_peak", "tau_rms", "tau_rate_peak", "tau_rate_rms")
    return {k: np.array([t["torques"][k] for t in doc["trajectories"]]) for k in keys}


def test_torques_given_derivatives_match_pinocchio_json_and_csv(tmp_path, capsys):
    """--robot iiwa7 --torques, qd..qdddd given: tau and tau' peak/RMS per joint against
    Pinocchio on the same samples; the CSV carries the same numbers; the end-link numbers are
    the ones without --torques, byte for byte."""
    params = _sinusoid_params(3, 7, seed=21)
    t = np.linspace(0.0, 2.0, 41)
    dq = sinusoid_derivatives(params, t)
    src = _npz(tmp_path / "sin.npz", **dict(zip(("q",) + NAMES_Q, dq)))
    tau, rate = _pin_torques(*dq[:4])
    ref = dict(zip(("tau_peak", "tau_rms"), _peak_rms_per_joint(tau)))
    ref.update(zip(("tau_rate_peak", "tau_rate_rms"), _peak_rms_per_joint(rate)))
    base = ["profile", "--robot", "iiwa7", "--input", src, "--no-progress"]
    rc, out, err = _run_main(base + ["--json", "--torques", "--chunk", "2"], capsys)
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["torques"] == {"columns": IIWA_JOINTS, "units": {"tau": "N m", "tau_rate": "N m/s"}}
    assert doc["torque_model"]["gravity"] == [0.0, 0.0, -9.81]
    got = _doc_torques(doc)
    for k in ref:
        _close(got[k], ref[k], 1e-10)
    # CSV: named columns, same values
    rc, out_t, err = _run_main(base + ["--torques"], capsys)
    assert rc == 0, err
    lines = out_t.splitlines()
    assert lines[2] == (
        "# units: velocity m/s, acceleration m/s^2, jerk m/s^3, snap m/s^4, tau N m, tau_rate N m/s"
    )
    head = lines[3].split(",")
    want_head = [f"{q}_{s}" for q in NAMES for s in ("peak", "rms")]
    want_head += [
        f"{m}_{j}_{s}" for m in ("tau", "tau_rate") for j in IIWA_JOINTS for s in ("peak", "rms")
    ]
    assert head == ["index"] + want_head
    vals = np.array([[float(v) for v in r.split(",")[1:]] for r in lines[4:]])
    # the JSON run took --chunk 2, this one the default chunk: the same numbers up to the
    # rounding of a differently vectorised batch (1 ulp seen on an AMD EPYC, none on a Xeon)
    for k, m in enumerate(("tau", "tau_rate")):
        block = vals[:, 8 + 14 * k : 8 + 14 * (k + 1)]
        np.testing.assert_allclose(block[:, 0::2], got[f"{m}_peak"], rtol=1e-14, atol=0)
        np.testing.assert_allclose(block[:, 1::2], got[f"{m}_rms"], rtol=1e-14, atol=0)
    # without the flag: the end-link part of every row is the same text
    rc, out_d, err = _run_main(base, capsys)
    assert rc == 0, err
    plain = out_d.splitlines()
    assert len(plain) == len(lines) and plain[2] == lines[2].split(", tau ")[0]
    for a, b in zip(plain[3:], lines[3:]):
        assert b.startswith(a + ",")


def test_torques_spline_fit_tiles_and_threads_match_pinocchio():
    """dt input: the quintic fit provides q''' (scipy's global fit as the reference's joint
    motion); tiles along T (window 37, RMS folded from sums of squares, peaks by max) on two
    threads give the one-tile numbers and Pinocchio's."""
    from torch_hyper.dynamics import from_urdf
    from torch_hyper.profile import ProfileInput, profile, torque_metrics

    params = _sinusoid_params(3, 7, seed=22)
    dt, n_t = 0.01, 120
    q = sinusoid_derivatives(params, np.arange(n_t) * dt)[0]
    fit = make_interp_spline(np.arange(n_t) * dt, q.transpose(1, 0, 2), k=5)
    dq = [q] + [fit(np.arange(n_t) * dt, nu=j).transpose(1, 0, 2) for j in (1, 2, 3)]
    tau, rate = _pin_torques(*dq)
    tau_peak, tau_rms = _peak_rms_per_joint(tau)
    rate_peak, rate_rms = _peak_rms_per_joint(rate)
    screw = screw_chain_from_pk(
        build_serial_chain_from_urdf(IIWA7_URDF_PATH.read_text(), "iiwa_link_ee")
    )
    metrics = torque_metrics(from_urdf(IIWA7_URDF_PATH))
    data = ProfileInput("x", q, None, dt)
    whole = profile(screw, data, chunk=3, window=n_t, metrics=metrics)
    tiled = profile(screw, data, chunk=2, window=37, threads=2, metrics=metrics)
    for res in (whole, tiled):
        assert [m.name for m in res.metrics] == ["tau", "tau_rate"]
        _close(res.extra["tau"]["peak"], tau_peak, 1e-9)
        _close(res.extra["tau"]["rms"], tau_rms, 1e-9)
        _close(res.extra["tau_rate"]["peak"], rate_peak, 1e-9)
        _close(res.extra["tau_rate"]["rms"], rate_rms, 1e-9)
    np.testing.assert_allclose(
        tiled.extra["tau_rate"]["rms"], whole.extra["tau_rate"]["rms"], 1e-12
    )
    np.testing.assert_array_equal(tiled.peak, whole.peak)  # the end-link numbers as before


def test_torques_without_inertials_or_off_chain_joints_exit_2_one_line(tmp_path, capsys):
    """A URDF without <inertial> (the RRP arm) and a tree whose extra moving joint is not on
    the profiled chain: exit 2, one line naming the problem, nothing written."""
    src = _npz(tmp_path / "z.npz", q=np.zeros((1, 10, 3)), dt=0.01)
    out_json = tmp_path / "out.json"
    args = ["profile", "--urdf", _rrp(tmp_path), "--end-link", "tool", "--input", src]
    rc, out, err = _run_main(args + ["--torques", "--output", out_json], capsys)
    line = _one_line_error(rc, out, err)
    assert "--torques" in line and "<inertial>" in line and "'j1'" in line
    assert not out_json.exists() and not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]
    rc, out, err = _run_main(args, capsys)  # the flag is what needs the inertials
    assert rc == 0 and out.startswith("# torch-hyper profile:")
    # iiwa 7 plus a moving gripper finger beside the flange: the model has 8 joints
    finger = (
        '<link name="finger"><inertial><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" '
        'iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link><joint name="finger_joint" '
        'type="prismatic"><parent link="iiwa_link_7"/><child link="finger"/><axis xyz="1 0 0"/>'
        '<limit lower="0" upper="0.04" effort="10" velocity="0.1"/></joint></robot>'
    )
    tree = tmp_path / "tree.urdf"
    tree.write_text(IIWA7_URDF_PATH.read_text().replace("</robot>", finger))
    src7 = _npz(tmp_path / "z7.npz", q=np.zeros((1, 10, 7)), dt=0.01)
    args = ["profile", "--urdf", tree, "--end-link", "iiwa_link_ee", "--input", src7]
    line = _one_line_error(*_run_main(args + ["--torques"], capsys))
    assert "finger_joint" in line and "serial chain" in line


def test_plot_index_without_plot_is_an_error(tmp_path, capsys):
    """--plot-index alone was silently ignored."""
    src = _npz(tmp_path / "t.npz", q=np.zeros((2, 8, 3)), dt=0.01)
    args = ["profile", "--urdf", _rrp(tmp_path), "--end-link", "tool", "--input", src]
    line = _one_line_error(*_run_main(args + ["--plot-index", "1"], capsys))
    assert "--plot-index" in line and "--plot" in line
