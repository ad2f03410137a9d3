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


def test_mjcf_joint_pos_follows_pk_convention() -> None:
    # pk (and hence this chain) puts a body frame at its joint's pos and rotates there.
    mj = """<mujoco><worldbody><body name="a" pos="0.1 0.2 0.3" euler="10 20 30">
      <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
      <joint name="h" type="hinge" pos="0.3 -0.1 0.2" axis="1 2 3"/></body></worldbody></mujoco>"""
    chain = thpk.build_chain_from_mjcf(mj)
    q = 0.7
    import mujoco
    from scipy.spatial.transform import Rotation

    m = mujoco.MjModel.from_xml_string(mj)
    t = np.eye(4)
    t[:3, :3] = Rotation.from_quat(m.body("a").quat, scalar_first=True).as_matrix()
    t[:3, 3] = m.body("a").pos
    jp = np.eye(4)
    jp[:3, 3] = [0.3, -0.1, 0.2]
    rot = np.eye(4)
    rot[:3, :3] = Rotation.from_rotvec(np.array([1, 2, 3]) / math.sqrt(14) * q).as_matrix()
    ref = t @ jp @ rot
    got = chain.forward_kinematics(torch.tensor([q], dtype=torch.float64))["a"].get_matrix()[0]
    assert np.abs(got.numpy() - ref).max() < 5e-16 * 10


def test_serial_mjcf() -> None:
    s = thpk.build_serial_chain_from_mjcf(MJCF_MODEL, "tip")
    assert s.get_joint_parameter_names() == ["h1", "sl2", "h3"]
    qpos = np.array([0.3, -0.2, 0.5, 0.0])
    ref = mujoco_reference_fk(MJCF_MODEL, qpos)["tip"]
    got = s.forward_kinematics(torch.tensor(qpos[:3])).get_matrix()[0].numpy()
    assert np.abs(got - ref).max() < 5e-15


def test_loader_errors() -> None:
    with pytest.raises(TypeError, match="URDF text"):
        thpk.build_chain_from_urdf(IIWA7_URDF_PATH)  # a path, not the text
    with pytest.raises(TypeError, match="floating-point"):
        thpk.build_chain_from_urdf(IIWA7, dtype=torch.int64)
    with pytest.raises(ValueError, match="end frame 'nope' is not in the model"):
        thpk.build_serial_chain_from_urdf(IIWA7, "nope")
    ball = """<mujoco><worldbody><body name="a"><inertial pos="0 0 0" mass="1"
      diaginertia="1 1 1"/><joint name="b" type="ball"/></body></worldbody></mujoco>"""
    with pytest.raises(ValueError, match="not a hinge or slide joint"):
        thpk.build_chain_from_mjcf(ball)
