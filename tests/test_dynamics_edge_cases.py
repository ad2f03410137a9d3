"""Edge cases of torch_hyper.dynamics: URDF input forms, malformed inertials, argument checks.

References: Pinocchio's ``rnea``, ``crba`` and ``computeRNEADerivatives`` (via urdfdom, which
also defines what a URDF may omit), MuJoCo's ``mj_inverse``, and literal expected names.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

import torch_hyper as th
from torch_hyper import dynamics as D
from torch_hyper.robots import iiwa7

from ._pin import PinModel

IIWA = str(iiwa7().urdf_path)

# Two massive links joined by a fixed joint with a rotated origin (their inertias merge), rotated
# inertia frames with off-diagonal inertias, joint origins with rpy, axes off the coordinate axes
# and not of unit length; JT1 / JT2 and AX1 / AX2 are filled in per test.
_URDF = """<?xml version="1.0"?>
<robot name="edge">
<link name="base"/>
<link name="a"><inertial><origin xyz="0.1 0.2 0.05" rpy="0.3 -0.4 1.1"/><mass value="2.0"/>
<inertia ixx="0.3" ixy="0.01" ixz="-0.02" iyy="0.25" iyz="0.03" izz="0.2"/></inertial></link>
<link name="a2"><inertial><origin xyz="0.0 0.1 0.3" rpy="0.2 0.1 0.5"/><mass value="1.0"/>
<inertia ixx="0.1" ixy="0.0" ixz="0.0" iyy="0.12" iyz="0.0" izz="0.08"/></inertial></link>
<link name="JOINT2CHILD"><inertial><origin xyz="0.2 0 0"/><mass value="1.5"/>
<inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.07"/></inertial></link>
<joint name="j1" type="JT1"><parent link="base"/><child link="a"/>
<origin xyz="0.1 0 0.3" rpy="0.5 0.2 -0.3"/><axis xyz="AX1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
<joint name="fx" type="fixed"><parent link="a"/><child link="a2"/>
<origin xyz="0.3 0.1 -0.2" rpy="1.0 0.4 0.2"/></joint>
<joint name="JOINT2" type="JT2"><parent link="a2"/><child link="JOINT2CHILD"/>
<origin xyz="0.0 0.4 0.1" rpy="-0.2 0.7 0.1"/><axis xyz="AX2"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def edge_urdf(jt1="revolute", jt2="revolute", ax1="0 0 1", ax2="1 0 0", j2="j2", b="b") -> str:
    return (
        _URDF.replace("JT1", jt1)
        .replace("JT2", jt2)
        .replace("AX1", ax1)
        .replace("AX2", ax2)
        .replace("JOINT2CHILD", b)
        .replace("JOINT2", j2)
    )


def _one_line(e: pytest.ExceptionInfo) -> str:
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def _assert_plain_matches_pinocchio(model: D.RigidBodyModel, ref: PinModel, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(3):
        q, v, a = rng.normal(size=(3, model.dof))
        tau = model.inverse_dynamics(*(torch.tensor(x) for x in (q, v, a))).numpy()
        want = ref.rnea(q, v, a)
        np.testing.assert_allclose(tau, want, rtol=0, atol=1e-12 * (1 + np.abs(want).max()))


# ------------------------------------------------------------------ URDF text and encodings
def test_leading_whitespace_and_byte_order_marks_are_read(tmp_path):
    """Fails before the fix: text with whitespace before ``<?xml`` (a triple-quoted literal)
    was refused as not well-formed, a str with a byte-order mark was taken for a file path."""
    text = edge_urdf()
    ref = PinModel(text, ("j1", "j2"))
    path = tmp_path / "indented.urdf"
    path.write_text("\n   " + text)
    for data in ("\n   " + text, "\ufeff" + text, b"\r\n" + text.encode(), path, str(path)):
        model = D.from_urdf(data)
        assert model.joint_names == ("j1", "j2")
        _assert_plain_matches_pinocchio(model, ref)


def test_text_with_a_non_utf8_encoding_declaration_keeps_its_names():
    """Fails before the fix: str text was encoded to UTF-8 and then decoded as the declared
    Latin-1, so the joint 'jö' became 'jÃ¶' (a silently wrong joint name)."""
    text = edge_urdf(j2="jö").replace(
        '<?xml version="1.0"?>', '<?xml version="1.0" encoding="ISO-8859-1"?>'
    )
    assert D.from_urdf(text).joint_names == ("j1", "jö")
    assert D.from_urdf(text.encode("latin-1")).joint_names == ("j1", "jö")  # bytes: already right


# ------------------------------------------------------------------ malformed URDF elements
def test_duplicate_link_and_joint_names_are_refused():
    """Fails before the fix: a second link of one name silently replaced the first's inertial
    (here the 9 kg one would be lost or used), two joints of one name were both kept.
    urdfdom (Pinocchio's parser) refuses both."""
    dup_link = edge_urdf().replace(
        '<link name="b">',
        '<link name="a2"><inertial><mass value="9"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" '
        'iyz="0" izz="1"/></inertial></link><link name="b">',
    )
    with pytest.raises(ValueError) as e:
        D.from_urdf(dup_link)
    assert "link 'a2' is defined twice" in _one_line(e)
    with pytest.raises(ValueError) as e:
        D.from_urdf(edge_urdf(j2="j1"))
    assert "joint 'j1' is defined twice" in _one_line(e)
    nameless = edge_urdf().replace('<joint name="fx" type="fixed">', '<joint type="fixed">')
    with pytest.raises(ValueError, match="a <joint> has no name"):
        D.from_urdf(nameless)


@pytest.mark.parametrize(
    "old, new, missing",
    [
        ('<inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.07"/>', "", None),
        ('ixy="0" ixz="0" iyy="0.06"', 'ixz="0" iyy="0.06"', "ixy"),
        ('ixx="0.05"', 'Ixx="0.05"', "ixx"),  # a misspelt attribute read as zero inertia
    ],
    ids=["no-inertia", "no-ixy", "misspelt-ixx"],
)
def test_incomplete_inertia_is_refused(old, new, missing):
    """Fails before the fix: a missing <inertia> or attribute silently read as 0 (urdfdom
    refuses both: 'Inertial element must have inertia element')."""
    text = edge_urdf()
    assert old in text
    with pytest.raises(ValueError) as e:
        D.from_urdf(text.replace(old, new))
    msg = _one_line(e)
    assert "link 'b' <inertial>" in msg
    assert ("no <inertia" in msg) if missing is None else (f"lacks {missing}" in msg)


# ------------------------------------------------------------------ argument checks
def test_mass_matrix_takes_lists_and_refuses_a_0d_q():
    """Fails before the fix: ``mass_matrix([...])`` refused a list (read as float32) while
    ``inverse_dynamics`` and ``gravity_torques`` take lists in the model's dtype; a 0-d q of
    a one-joint model was accepted (its coefficient axis taken for the joint axis) where
    ``inverse_dynamics`` refuses it, and for others the error said '1 joint values'."""
    model = D.from_urdf(IIWA)
    ref = PinModel(open(IIWA).read(), model.joint_names)
    q = [0.3, -0.5, 0.7, 1.1, -0.2, 0.4, 0.9]
    np.testing.assert_allclose(model.mass_matrix(q).numpy(), ref.mass(np.array(q)), atol=1e-13)
    with pytest.raises(ValueError) as e:
        model.mass_matrix(torch.tensor(0.3, dtype=torch.float64))
    assert "no joint values" in _one_line(e)
    text = edge_urdf()
    one = text.replace(text[text.index('<joint name="j2"') : text.index("</robot>")], "")
    one = one.replace(text[text.index('<link name="b">') : text.index('<joint name="j1"')], "")
    single = D.from_urdf(one)
    assert single.dof == 1
    with pytest.raises(ValueError, match="no joint values"):
        single.mass_matrix(torch.tensor(0.3, dtype=torch.float64))
    with pytest.raises(ValueError, match="no joint values"):
        single.inverse_dynamics(*(torch.tensor(0.3, dtype=torch.float64),) * 3)
    np.testing.assert_allclose(
        single.mass_matrix(torch.tensor([0.3], dtype=torch.float64)).numpy(),
        PinModel(one, ("j1",)).mass(np.array([0.3])),
        atol=1e-14,
    )


def test_plain_argument_errors_name_the_problem():
    """Fails before the fix: shapes that do not broadcast gave torch's RuntimeError (the
    docstring promises ValueError), integer joint values suggested building the model with
    ``dtype=torch.int64``, a hyper q in gravity_torques said 'do not pass qd / qdd'."""
    model = D.from_urdf(IIWA)
    z = torch.zeros(7, dtype=torch.float64)
    with pytest.raises(ValueError) as e:
        model.inverse_dynamics(
            torch.zeros(3, 7, dtype=torch.float64), torch.zeros(2, 7, dtype=torch.float64), z
        )
    assert "(3, 7), (2, 7), (7,)" in _one_line(e) and "broadcast" in str(e.value)
    with pytest.raises(TypeError) as e:
        model.inverse_dynamics(torch.zeros(7, dtype=torch.int64), z, z)
    msg = _one_line(e)
    assert "floating-point" in msg and "dtype=torch.int64" not in msg
    with pytest.raises(TypeError) as e:
        model.gravity_torques(th.HyperTensor(torch.zeros(3, 7, dtype=torch.float64)))
    assert "gravity_torques takes plain joint values" in _one_line(e)


def test_model_arguments_that_are_not_numbers():
    """Fails before the fix: torch's 'new(): invalid data type str' TypeError."""
    with pytest.raises(ValueError) as e:
        D.from_urdf(IIWA, gravity="down")
    assert "gravity must be 3 finite numbers" in _one_line(e)
    with pytest.raises(ValueError) as e:
        D.from_urdf(IIWA, armature="stiff")
    assert "armature must be" in _one_line(e)


def test_payload_inertia_must_be_symmetric():
    """Fails before the fix: an asymmetric payload inertia was used as given, torques of no
    rigid body."""
    model = D.from_urdf(IIWA)
    with pytest.raises(ValueError) as e:
        model.with_payload("iiwa_link_ee", 1.0, inertia=[[1, 2, 0], [0, 1, 0], [0, 0, 1]])
    assert "symmetric" in _one_line(e)
    model.with_payload("iiwa_link_ee", 1.0, inertia=[[1, 0.2, 0], [0.2, 1, 0], [0, 0, 1]])


def test_penalty_arguments():
    """Fails before the fix: negative and NaN weights were accepted (a negative weight makes
    the penalty unbounded below), an integer tau truncated the limits and reported 'limit must
    be positive', an empty sample axis gave torch's amax error."""
    model = D.from_urdf(IIWA)
    q = th.HyperTensor(
        torch.randn(4, 5, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    )
    tau = model.inverse_dynamics(q)
    for w in (-1.0, float("nan"), [1.0, 1, 1, 1, 1, 1, -0.5]):
        with pytest.raises(ValueError) as e:
            D.torque_rate_penalty(tau, weights=w)
        assert "weights must be finite and non-negative" in _one_line(e)
    d1 = tau.derivative(1)
    w = torch.tensor([0.0, 1, 2, 0, 1, 3, 0.5], dtype=torch.float64)
    torch.testing.assert_close(
        D.torque_rate_penalty(tau, weights=w), (d1**2 * w).sum(-1).mean(), rtol=1e-14, atol=0
    )
    with pytest.raises(TypeError) as e:
        D.torque_limit_penalty(torch.ones(3, 7, dtype=torch.int64), 0.5)
    assert "floating-point" in _one_line(e)
    with pytest.raises(ValueError) as e:
        D.torque_profile(model, th.HyperTensor(torch.zeros(4, 0, 7, dtype=torch.float64)))
    assert "no samples" in _one_line(e)


# ------------------------------------------------------------------ guards (already right)
@pytest.mark.parametrize(
    "jt1, jt2, ax1, ax2",
    [
        ("revolute", "revolute", "0 0 1", "1 0 0"),
        ("prismatic", "revolute", "0.3 0.4 0.5", "0 2 -1"),
        ("revolute", "prismatic", "1 2 3", "0 -1 0"),
        ("continuous", "continuous", "0 0 -2", "0.1 0.1 0"),
    ],
)
def test_merged_rotated_inertias_match_pinocchio(jt1, jt2, ax1, ax2):
    """Guard (passed before the fix): fixed-joint merging of rotated, off-diagonal inertias,
    joint origins with rpy, prismatic and continuous joints, non-unit axes; tau, tau' and the
    mass matrix against Pinocchio."""
    text = edge_urdf(jt1, jt2, ax1, ax2)
    model = D.from_urdf(text, gravity=(1.0, 2.0, -9.0))
    ref = PinModel(text, model.joint_names)
    ref.model.gravity.linear = np.array([1.0, 2.0, -9.0])
    _assert_plain_matches_pinocchio(model, ref)
    rng = np.random.default_rng(1)
    q, v, a, j = rng.normal(size=(4, 5, 2))
    out = model.inverse_dynamics(
        th.HyperTensor.from_derivatives(torch.tensor(np.stack([q, v, a, j])))
    )
    mm = model.mass_matrix(torch.tensor(q))
    for b in range(5):
        np.testing.assert_allclose(
            out.derivative(0)[b].numpy(), ref.rnea(q[b], v[b], a[b]), atol=1e-12
        )
        np.testing.assert_allclose(
            out.derivative(1)[b].numpy(), ref.rate(q[b], v[b], a[b], j[b]), atol=1e-12
        )
        np.testing.assert_allclose(mm[b].numpy(), ref.mass(q[b]), atol=1e-13)


def test_damping_and_armature_match_mujoco():
    """Guard (passed before the fix): MuJoCo's mj_inverse (damping from the URDF's
    <dynamics damping>, armature set on the MuJoCo model)."""
    mujoco = pytest.importorskip("mujoco")
    text = re.sub(
        r"<visual>.*?</visual>|<collision>.*?</collision>", "", open(IIWA).read(), flags=re.S
    )
    text = re.sub(
        r'(<joint name="iiwa_joint_(\d)" type="revolute">)',
        lambda m: m.group(1) + f'<dynamics damping="{0.3 * int(m.group(2))}"/>',
        text,
    )
    arm = [0.1 * i for i in range(1, 8)]
    model = D.from_urdf(text, damping=True, armature=arm)
    mj = mujoco.MjModel.from_xml_string(text)
    assert [mj.joint(i).name for i in range(mj.njnt)] == list(model.joint_names)
    mj.dof_armature[:] = arm
    mj.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # no joint-limit forces
    data = mujoco.MjData(mj)
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, v, a = rng.normal(size=(3, 7))
        data.qpos[:], data.qvel[:], data.qacc[:] = q, v, a
        mujoco.mj_inverse(mj, data)
        tau = model.inverse_dynamics(*(torch.tensor(x) for x in (q, v, a))).numpy()
        np.testing.assert_allclose(
            tau, data.qfrc_inverse, rtol=0, atol=1e-12 * (1 + np.abs(tau).max())
        )
