"""torch_hyper.pk loaders: pk chains with geometry exact in float64.

References are independent of pk's parsing and of the loader: numpy/scipy transforms built
from the XML text, and MuJoCo's own forward kinematics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import pytorch_kinematics as pk
import torch

import torch_hyper.pk as thpk
from tests.pk_models import MJCF_MODEL, mujoco_reference_fk, random_tree_urdf, urdf_reference_fk
from torch_hyper.robots import IIWA7_URDF_PATH, iiwa7

IIWA7 = IIWA7_URDF_PATH.read_text()


def _fk_errors(chain: pk.Chain, urdf: str, q: torch.Tensor) -> float:
    names = chain.get_joint_parameter_names()
    ref = urdf_reference_fk(urdf, dict(zip(names, q.tolist())))
    got = chain.forward_kinematics(q)
    assert set(got) == set(ref)
    return max(float(np.abs(got[k].get_matrix()[0].numpy() - ref[k]).max()) for k in ref)


@pytest.mark.parametrize("which", ["iiwa7", "random0", "random1"])
def test_urdf_exact_vs_pk_float32(which: str) -> None:
    urdf = IIWA7 if which == "iiwa7" else random_tree_urdf(int(which[-1]))
    exact = thpk.build_chain_from_urdf(urdf)
    ours_pk = pk.build_chain_from_urdf(urdf).to(dtype=torch.float64)
    assert exact.dtype == torch.float64 and exact._static_offsets.dtype == torch.float64
    assert exact.get_joint_parameter_names() == ours_pk.get_joint_parameter_names()
    assert exact.get_frame_names(False) == ours_pk.get_frame_names(False)
    g = torch.Generator().manual_seed(3)
    worst_exact, worst_pk = 0.0, 0.0
    for _ in range(5):
        q = 2 * torch.rand(exact.n_joints, generator=g, dtype=torch.float64) - 1
        worst_exact = max(worst_exact, _fk_errors(exact, urdf, q))
        worst_pk = max(worst_pk, _fk_errors(ours_pk, urdf, q))
    # Lengths are O(1) m: this is a relative error. Ours is rounding; pk's is float32 parsing.
    assert worst_exact < 5e-15, worst_exact
    assert worst_pk > 1e-9, worst_pk  # documents pk's float32 offsets (measured ~1e-8..5e-7)
    print(f"{which}: pk loader max FK error {worst_pk:.2e}, torch_hyper.pk {worst_exact:.2e}")


def test_urdf_float32_offsets_rounded_once() -> None:
    urdf = random_tree_urdf(0)
    c64 = thpk.build_chain_from_urdf(urdf, dtype=torch.float64)
    c32 = thpk.build_chain_from_urdf(urdf, dtype=torch.float32)
    assert c32.dtype == torch.float32
    for name in c64.get_frame_names(exclude_fixed=False):
        f64, f32 = c64.find_frame(name), c32.find_frame(name)
        for a, b in [(f64.link.offset, f32.link.offset), (f64.joint.offset, f32.joint.offset)]:
            if a is None:
                assert b is None
                continue
            # every entry is the float64 value rounded once to float32
            assert torch.equal(b.get_matrix(), a.get_matrix().to(torch.float32))
        assert torch.equal(f32.joint.axis, f64.joint.axis.to(torch.float32))


def test_serial_urdf_and_iiwa7_geometry() -> None:
    s = thpk.build_serial_chain_from_urdf(IIWA7, "iiwa_link_ee")
    assert isinstance(s, pk.SerialChain)
    assert s.get_joint_parameter_names() == [f"iiwa_joint_{i}" for i in range(1, 8)]
    # datasheet: flange 1266 mm above the base at the zero configuration
    m0 = s.forward_kinematics(torch.zeros(7, dtype=torch.float64)).get_matrix()[0]
    ref = torch.tensor([0.0, 0.0, 1.266], dtype=torch.float64)
    assert torch.allclose(m0[:3, 3], ref, atol=1e-15, rtol=0)
    # axes 2, 4, 6 at 340, 740, 1140 mm; bending A2 by 90 deg puts the flange 926 mm along x
    q = torch.zeros(7, dtype=torch.float64)
    q[1] = math.pi / 2
    p = s.forward_kinematics(q).get_matrix()[0, :3, 3]
    assert torch.allclose(p, torch.tensor([0.926, 0.0, 0.34], dtype=torch.float64), atol=1e-15)
    q = torch.zeros(7, dtype=torch.float64)
    q[3] = math.pi / 2  # A4 is -y: positive rotation swings the forearm towards -x
    p = s.forward_kinematics(q).get_matrix()[0, :3, 3]
    assert torch.allclose(p, torch.tensor([-0.526, 0.0, 0.74], dtype=torch.float64), atol=1e-15)
    q[5] = math.pi / 2  # A6 is +y: turns the flange from -x back up to +z
    p = s.forward_kinematics(q).get_matrix()[0, :3, 3]
    assert torch.allclose(p, torch.tensor([-0.4, 0.0, 0.866], dtype=torch.float64), atol=1e-15)


def test_iiwa7_limits_match_datasheet_and_urdf() -> None:
    robot = iiwa7()
    deg = torch.tensor([170, 120, 170, 120, 170, 120, 175], dtype=torch.float64)
    vel = torch.tensor([98, 98, 100, 130, 140, 180, 180], dtype=torch.float64)
    assert torch.allclose(robot.position_upper, deg * math.pi / 180, rtol=1e-15, atol=0)
    assert torch.equal(robot.position_lower, -robot.position_upper)
    assert torch.allclose(robot.velocity_limit, vel * math.pi / 180, rtol=1e-15, atol=0)
    lo, hi = robot.chain.get_joint_limits()
    vlo, vhi = robot.chain.get_joint_velocity_limits()
    assert torch.equal(torch.tensor(hi, dtype=torch.float64), robot.position_upper)
    assert torch.equal(torch.tensor(lo, dtype=torch.float64), robot.position_lower)
    assert torch.equal(torch.tensor(vhi, dtype=torch.float64), robot.velocity_limit)
    assert robot.joint_names == tuple(f"iiwa_joint_{i}" for i in range(1, 8))
    assert robot.urdf_path.is_file()


def test_mjcf_exact_vs_mujoco() -> None:
    chain = thpk.build_chain_from_mjcf(MJCF_MODEL)
    assert chain.get_joint_parameter_names() == ["h1", "sl2", "h3", "h4"]
    assert chain.get_joint_limits()[1][2] == 1.0  # limited hinge keeps its range
    assert chain.get_joint_limits()[1][0] == math.inf  # unlimited: no (0, 0) clamp
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(5):
        qpos = rng.uniform(-1, 1, 4)
        ref = mujoco_reference_fk(MJCF_MODEL, qpos)
        got = chain.forward_kinematics(torch.tensor(qpos))
        assert set(got) == set(ref)
        for k in ref:
            worst = max(worst, float(np.abs(got[k].get_matrix()[0].numpy() - ref[k]).max()))
    assert worst < 5e-15, worst


def test_mjcf_joint_pos_follows_mujoco() -> None:
    # issue 10's example: hinge about z at pos (0.05, 0, 0) in a body at (0, 0, 0.1), q = pi/2:
    # MuJoCo turns the body about the anchor, so its origin goes to (0.05, -0.05, 0.1)
    mj = """<mujoco><worldbody><body name="a" pos="0 0 0.1">
      <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
      <joint name="h" type="hinge" pos="0.05 0 0" axis="0 0 1"/></body></worldbody></mujoco>"""
    chain = thpk.build_chain_from_mjcf(mj)
    got = chain.forward_kinematics(torch.tensor([math.pi / 2], dtype=torch.float64))
    p = got["a"].get_matrix()[0, :3, 3].numpy()
    assert np.abs(p - np.array([0.05, -0.05, 0.1])).max() < 1e-15
    ref = mujoco_reference_fk(mj, np.array([math.pi / 2]))["a"]
    assert np.abs(got["a"].get_matrix()[0].numpy() - ref).max() < 1e-15


MJCF_JOINTS = """
<mujoco model="joint_pos_ref">
  <compiler angle="radian"/>
  <worldbody>
    <body name="torso" pos="0.1 -0.2 0.3" euler="0.3 -0.7 1.1">
      <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
      <joint name="rx" type="slide" axis="1 0 0" ref="0.2"/>
      <joint name="rz" type="slide" axis="0 0.6 0.8" pos="0.3 0 0"/>
      <joint name="ry" type="hinge" axis="0 1 0" pos="0.1 0.2 -0.3" ref="0.4"/>
      <site name="s0" pos="0.05 0.1 -0.2" quat="0.9 0.1 -0.3 0.2"/>
      <body pos="0.4 0.1 -0.1" quat="0.7 0.2 -0.5 0.4">
        <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
        <joint name="h1" type="hinge" axis="0.3 -1.2 0.5" pos="-0.2 0.1 0.05" ref="-0.3"/>
        <body name="leg" pos="-0.2 0.3 0.25" axisangle="1 1 0 0.8">
          <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
          <joint name="h2" type="hinge" axis="0 0.4 1" pos="0 0 0.1"/>
          <joint name="h3" type="hinge" axis="1 0 0" pos="0.1 0 0"/>
          <site pos="0.1 0 0.3" euler="0.2 0.1 -0.4"/>
        </body>
      </body>
      <body name="arm" pos="0 0.3 0.2" xyaxes="0 1 0 -1 0 0.3">
        <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
        <joint name="s1" type="slide" axis="1 0 0.2" ref="0.1" pos="1 2 3"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _mujoco_frames(chain: pk.Chain, mjcf: str, qpos: np.ndarray) -> float:
    """Largest difference of every body and site frame to MuJoCo's mj_kinematics."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(mjcf)
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    names = chain.get_joint_parameter_names()
    q = torch.tensor([qpos[int(m.joint(n).qposadr[0])] for n in names], dtype=torch.float64)
    got = chain.forward_kinematics(q)
    worst = 0.0
    for kind, count, xmat, xpos in (
        ("body", m.nbody, d.xmat, d.xpos),
        ("site", m.nsite, d.site_xmat, d.site_xpos),
    ):
        for i in range(1 if kind == "body" else 0, count):
            name = (m.body(i) if kind == "body" else m.site(i)).name or f"{kind}{i}"
            g = got[name].get_matrix()[0].numpy()
            worst = max(worst, float(np.abs(g[:3, :3] - xmat[i].reshape(3, 3)).max()))
            worst = max(worst, float(np.abs(g[:3, 3] - xpos[i]).max()))
    return worst


@pytest.mark.parametrize("which", ["joints", "hopper", "humanoid"])
def test_mjcf_matches_mujoco_kinematics(which: str) -> None:
    # joint pos and ref, several joints per body (hinge and slide), unnamed bodies and sites
    import mujoco

    text = MJCF_JOINTS if which == "joints" else open(f"tests/data/{which}/{which}.xml").read()
    chain = thpk.build_chain_from_mjcf(text)
    m = mujoco.MjModel.from_xml_string(text)
    frames = chain.get_frame_names(exclude_fixed=False)
    assert len(frames) == len(set(frames)) == chain._num_frames  # one key per frame
    assert chain.n_joints == m.njnt
    rng = np.random.default_rng(1)
    for _ in range(4):
        err = _mujoco_frames(chain, text, rng.uniform(-1.5, 1.5, m.nq))
        assert err < 5e-15, err


def test_mjcf_derivatives_match_central_differences_of_mujoco() -> None:
    import mujoco

    from torch_hyper import HyperTensor
    from torch_hyper.baselines import central_difference_derivatives

    m = mujoco.MjModel.from_xml_string(MJCF_JOINTS)
    d = mujoco.MjData(m)
    chain = thpk.build_chain_from_mjcf(MJCF_JOINTS)
    names = chain.get_joint_parameter_names()
    adr = [int(m.joint(n).qposadr[0]) for n in names]
    from tests.pk_models import Trajectory

    traj = Trajectory.random(len(names), seed=6)
    t = torch.tensor([-0.4, 0.3], dtype=torch.float64)
    bodies = [i for i in range(1, m.nbody)]

    def mujoco_poses(ts: torch.Tensor) -> torch.Tensor:
        out = []
        for q in traj(ts).numpy():
            qpos = np.zeros(m.nq)
            qpos[adr] = q
            d.qpos[:] = qpos
            mujoco.mj_kinematics(m, d)
            out.append(np.concatenate([d.xmat[bodies], d.xpos[bodies]], 1))
        return torch.tensor(np.array(out))

    ref = central_difference_derivatives(mujoco_poses, t, 2, step=1e-3, points=7)
    got = thpk.forward_kinematics(chain, HyperTensor.from_coeffs(traj.coeffs(t, 2)))
    for j in (1, 2):
        for k, b in enumerate(bodies):
            g = got[m.body(b).name or f"body{b}"].derivative(j)
            mine = torch.cat([g[:, :3, :3].reshape(-1, 9), g[:, :3, 3]], 1)
            err = float((mine - ref[j][:, k]).abs().max())
            assert err < 1e-7, (j, b, err)


def test_serial_mjcf() -> None:
    s = thpk.build_serial_chain_from_mjcf(MJCF_MODEL, "tip")
    assert s.get_joint_parameter_names() == ["h1", "sl2", "h3"]
    qpos = np.array([0.3, -0.2, 0.5, 0.0])
    ref = mujoco_reference_fk(MJCF_MODEL, qpos)["tip"]
    got = s.forward_kinematics(torch.tensor(qpos[:3])).get_matrix()[0].numpy()
    assert np.abs(got - ref).max() < 5e-15


def _one_line_error(exc: type[Exception], match: str, fn, *args, **kw) -> None:  # noqa: ANN001
    with pytest.raises(exc, match=match) as info:
        fn(*args, **kw)
    assert "\n" not in str(info.value), str(info.value)


def test_loader_errors() -> None:
    _one_line_error(
        ValueError,
        "neither XML text.*nor an existing file",
        thpk.build_chain_from_urdf,
        "nope.urdf",
    )
    _one_line_error(TypeError, "bytes or a path", thpk.build_chain_from_urdf, 42)
    _one_line_error(TypeError, "floating-point", thpk.build_chain_from_urdf, IIWA7, torch.int64)
    _one_line_error(
        ValueError,
        "end frame 'nope' is not in the chain",
        thpk.build_serial_chain_from_urdf,
        IIWA7,
        "nope",
    )
    for kind in ("ball", "free"):
        mj = f"""<mujoco><worldbody><body name="a"><inertial pos="0 0 0" mass="1"
          diaginertia="1 1 1"/><joint name="b" type="{kind}"/></body></worldbody></mujoco>"""
        _one_line_error(
            ValueError, f"joint 'b' of body 'a' is a {kind} joint", thpk.build_chain_from_mjcf, mj
        )
    dup = """<mujoco><worldbody><body name="a"><inertial pos="0 0 0" mass="1"
      diaginertia="1 1 1"/><site name="a"/></body></worldbody></mujoco>"""
    _one_line_error(
        ValueError,
        "frame name 'a' is used by body 1 and by site 0",
        thpk.build_chain_from_mjcf,
        dup,
    )
    two = """<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
      <joint name="j1" type="fixed"><parent link="a"/><child link="c"/></joint>
      <joint name="j2" type="fixed"><parent link="b"/><child link="c"/></joint></robot>"""
    _one_line_error(
        ValueError,
        "link 'c' is the child of two joints \\('j1' and 'j2'\\)",
        thpk.build_chain_from_urdf,
        two,
    )
    zero = """<robot name="r"><link name="a"/><link name="b"/>
      <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
      <axis xyz="0 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"""
    _one_line_error(
        ValueError,
        "joint 'j1' is a moving joint with a zero-length axis",
        thpk.build_chain_from_urdf,
        zero,
    )
    missing = """<robot name="r"><link name="a"/>
      <joint name="j1" type="fixed"><parent link="a"/><child link="x"/></joint></robot>"""
    _one_line_error(ValueError, "joint 'j1' names link 'x'", thpk.build_chain_from_urdf, missing)


# --------------------------------------------------------------------------------------------
# Real-world URDF text (files from pytorch_kinematics' tests, MIT licence, in tests/data)
# --------------------------------------------------------------------------------------------

REAL = {"ur5": "tests/data/ur5/ur5.urdf", "wx250s": "tests/data/wx250s/wx250s.urdf"}


@pytest.mark.parametrize("name", list(REAL))
def test_real_urdf_with_xml_declaration_as_str_bytes_and_path(name: str) -> None:
    from pathlib import Path

    path = Path(REAL[name])
    raw = path.read_bytes()
    text = raw.decode("utf-8")
    assert text.startswith("<?xml version=")  # both carry a declaration (wx250s: encoding)
    chains = [
        thpk.build_chain_from_urdf(text),
        thpk.build_chain_from_urdf(raw),
        thpk.build_chain_from_urdf(str(path)),
        thpk.build_chain_from_urdf(path),
    ]
    rng = np.random.default_rng(2)
    q = torch.tensor(rng.uniform(-1, 1, chains[0].n_joints))
    stripped = text.split("?>", 1)[1]  # the reference parser gets the same XML, declaration off
    for c in chains:
        assert c.get_frame_names(exclude_fixed=False) == chains[0].get_frame_names(
            exclude_fixed=False
        )
        assert _fk_errors(c, stripped, q) < 5e-15


def test_zero_axis_on_a_fixed_joint_is_ignored() -> None:
    urdf = random_tree_urdf(0)
    zero = urdf.replace('type="fixed">', 'type="fixed">\n    <axis xyz="0 0 0"/>')
    assert zero.count('<axis xyz="0 0 0"/>') == 3
    a, b = thpk.build_chain_from_urdf(urdf), thpk.build_chain_from_urdf(zero)
    q = torch.linspace(-1, 1, a.n_joints, dtype=torch.float64)
    fa, fb = a.forward_kinematics(q), b.forward_kinematics(q)
    assert list(fa) == list(fb)
    for k in fa:
        assert torch.equal(fa[k].get_matrix(), fb[k].get_matrix())
    assert _fk_errors(b, urdf, q) < 5e-15


def test_serial_chain_in_float64() -> None:
    chain = thpk.build_chain_from_urdf(random_tree_urdf(0))
    sub = thpk.serial_chain(chain, "tool_b")
    assert sub.dtype == torch.float64
    assert sub.get_joint_parameter_names() == [
        n for n in chain.get_joint_parameter_names() if n.split("_")[0] in ("j0", "j5", "j6", "j7")
    ]
    q = torch.tensor([0.3, -0.4, 0.2, 0.9], dtype=torch.float64)
    full = dict(zip(chain.get_joint_parameter_names(), [0.0] * chain.n_joints))
    full.update(dict(zip(sub.get_joint_parameter_names(), q.tolist())))
    ref = urdf_reference_fk(random_tree_urdf(0), full)["tool_b"]
    got = sub.forward_kinematics(q).get_matrix()[0].numpy()
    assert np.abs(got - ref).max() < 5e-15
    mid = thpk.serial_chain(chain, "tool_b", root="link_5")
    assert mid.get_joint_parameter_names()[0].startswith("j6")
    with pytest.raises(ValueError, match="root frame 'link_2' is not on the path to 'tool_b'"):
        thpk.serial_chain(chain, "tool_b", root="link_2")


# --------------------------------------------------------------------------------------------
# SDFormat, against a hand computation from the specification
# --------------------------------------------------------------------------------------------

SDF_FRAMES = """<?xml version="1.0" encoding="utf-8"?>
<sdf version="1.9"><model name="m">
  <link name="base"><pose>0.1 0 0.2 0 0 0.3</pose></link>
  <frame name="mount" attached_to="base"><pose relative_to="base">0.2 0.1 0 0.1 0.2 0.3</pose>
  </frame>
  <link name="arm"><pose relative_to="mount">0.3 0 0 0.4 -0.2 0.6</pose></link>
  <link name="hand"><pose degrees="true">0.5 0.2 0.1 30 -45 60</pose></link>
  <link name="slider"><pose>0 0.4 0.3 0 0.5 0</pose></link>
  <link name="tip"><pose relative_to="hand">0 0 0.1 0 0 0</pose></link>
  <joint name="shoulder" type="revolute"><parent>base</parent><child>arm</child>
    <pose>0.05 -0.1 0.02 0.2 0.1 0</pose>
    <axis><xyz>0 0 1</xyz><limit><lower>-2</lower><upper>2</upper></limit></axis></joint>
  <joint name="wrist" type="continuous"><parent>arm</parent><child>hand</child>
    <axis><xyz expressed_in="__model__">1 1 0</xyz></axis></joint>
  <joint name="rail" type="prismatic"><parent>base</parent><child>slider</child>
    <pose relative_to="base">0.1 0.1 0.1 0 0 0</pose>
    <axis><xyz>0 1 0</xyz><limit><lower>-1</lower><upper>1</upper></limit></axis></joint>
  <joint name="fix" type="fixed"><parent>hand</parent><child>tip</child></joint>
</model></sdf>"""


def _P(xyz, rpy, degrees=False):  # noqa: ANN001, ANN202, N802
    from scipy.spatial.transform import Rotation

    t = np.eye(4)
    # SDFormat euler_rpy: R = Rz(yaw) Ry(pitch) Rx(roll), i.e. extrinsic x-y-z
    t[:3, :3] = Rotation.from_euler("xyz", rpy, degrees=degrees).as_matrix()
    t[:3, 3] = xyz
    return t


def _motion(axis, q, prismatic=False):  # noqa: ANN001, ANN202
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    m = np.eye(4)
    if prismatic:
        m[:3, 3] = a * q
    else:
        m[:3, :3] = Rotation.from_rotvec(a * q).as_matrix()
    return m


def _sdf_by_hand(q: dict[str, float]) -> dict[str, np.ndarray]:
    inv = np.linalg.inv
    base0 = _P([0.1, 0, 0.2], [0, 0, 0.3])
    mount0 = base0 @ _P([0.2, 0.1, 0], [0.1, 0.2, 0.3])
    arm0 = mount0 @ _P([0.3, 0, 0], [0.4, -0.2, 0.6])
    hand0 = _P([0.5, 0.2, 0.1], [30, -45, 60], degrees=True)
    slider0 = _P([0, 0.4, 0.3], [0, 0.5, 0])
    tip0 = hand0 @ _P([0, 0, 0.1], [0, 0, 0])
    js0 = arm0 @ _P([0.05, -0.1, 0.02], [0.2, 0.1, 0])  # joint pose relative to its child
    jw0 = hand0
    jr0 = base0 @ _P([0.1, 0.1, 0.1], [0, 0, 0])
    w_axis = jw0[:3, :3].T @ np.array([1.0, 1.0, 0.0])  # expressed_in the model frame
    out = {"base": base0}
    out["arm"] = (
        out["base"] @ inv(base0) @ js0 @ _motion([0, 0, 1], q["shoulder"]) @ inv(js0) @ arm0
    )
    out["hand"] = out["arm"] @ inv(arm0) @ jw0 @ _motion(w_axis, q["wrist"]) @ inv(jw0) @ hand0
    out["slider"] = (
        out["base"] @ inv(base0) @ jr0 @ _motion([0, 1, 0], q["rail"], True) @ inv(jr0) @ slider0
    )
    out["tip"] = out["hand"] @ inv(hand0) @ tip0
    return out


def test_sdf_follows_the_specification() -> None:
    chain = thpk.build_chain_from_sdf(SDF_FRAMES)
    assert chain.get_joint_parameter_names() == ["shoulder", "wrist", "rail"]
    low, high = chain.get_joint_limits()
    assert low[0] == -2.0 and high[2] == 1.0 and low[1] == -math.inf
    assert (
        thpk.build_chain_from_sdf(SDF_FRAMES.encode()).get_frame_names() == chain.get_frame_names()
    )
    rng = np.random.default_rng(3)
    for _ in range(4):
        q = rng.uniform(-1.5, 1.5, 3)
        ref = _sdf_by_hand(dict(zip(["shoulder", "wrist", "rail"], q)))
        got = chain.forward_kinematics(torch.tensor(q))
        for k, r in ref.items():
            err = np.abs(got[k].get_matrix()[0].numpy() - r).max()
            assert err < 5e-15, (k, err)


def test_sdf_use_parent_model_frame_before_1_7() -> None:
    old = """<sdf version="1.6"><model name="m">
      <link name="a"><pose>0 0 0 0.3 0.2 0.1</pose></link>
      <link name="b"><pose>0.2 0 0 0.5 -0.4 0.7</pose></link>
      <joint name="j" type="revolute"><parent>a</parent><child>b</child>
        <axis><xyz>0 0 1</xyz><use_parent_model_frame>true</use_parent_model_frame></axis>
      </joint></model></sdf>"""
    chain = thpk.build_chain_from_sdf(old)
    a0, b0 = _P([0, 0, 0], [0.3, 0.2, 0.1]), _P([0.2, 0, 0], [0.5, -0.4, 0.7])
    axis = b0[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    ref = a0 @ np.linalg.inv(a0) @ b0 @ _motion(axis, 0.8)
    got = chain.forward_kinematics(torch.tensor([0.8], dtype=torch.float64))["b"]
    assert np.abs(got.get_matrix()[0].numpy() - ref).max() < 5e-15


def test_sdf_refusals_name_the_element() -> None:
    def sdf(body: str) -> str:
        links = '<link name="a"/><link name="b"/>'
        return f'<sdf version="1.9"><model name="m">{links}{body}</model></sdf>'

    uni = '<joint name="u" type="universal"><parent>a</parent><child>b</child></joint>'
    _one_line_error(
        ValueError, "joint 'u' is of type 'universal'", thpk.build_chain_from_sdf, sdf(uni)
    )
    two = (
        '<link name="c"/><joint name="j1" type="fixed"><parent>a</parent><child>c</child></joint>'
        '<joint name="j2" type="fixed"><parent>b</parent><child>c</child></joint>'
    )
    _one_line_error(
        ValueError, "link 'c' is the child of two joints", thpk.build_chain_from_sdf, sdf(two)
    )
    cyc = '<frame name="f" attached_to="g"/><frame name="g" attached_to="f"/>'
    _one_line_error(ValueError, "pose frames form a cycle", thpk.build_chain_from_sdf, sdf(cyc))
    _one_line_error(ValueError, "2 root links", thpk.build_chain_from_sdf, sdf(""))
