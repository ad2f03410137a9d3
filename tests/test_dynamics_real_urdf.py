"""Real URDF files through the dynamics parser (``from_urdf``), against Pinocchio.

The files in ``tests/data/<robot>/`` are unchanged copies of public files (see each directory's
SOURCE.txt and LICENSE.txt). The reference is Pinocchio's own URDF reader (urdfdom) on the same
text, without a root joint, each ``<mimic>`` joint read as a joint of its own (``mimic=False``)
and joints mapped by name (a continuous joint is a (cos, sin) pair in Pinocchio's q, one
velocity in v): ``rnea``, ``crba`` (symmetrised) and ``computeGeneralizedGravity`` at random
states, and the torque rate against fourth-order central differences of ``rnea`` along a cubic
joint path.

The last tests are one per parser fix found on real files (example-robot-data at 39aa943,
urdf_files_dataset at 81f4cda, robot-assets at 12f1a3c: 445 files); each failed before its fix.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

import torch_hyper.pk as thpk
from tests._pin import PinModel
from tests.test_pk_loader import _one_line_error
from torch_hyper import HyperTensor
from torch_hyper.dynamics import from_urdf

pin = pytest.importorskip("pinocchio")

DATA = Path(__file__).parent / "data"
F64 = torch.float64

#: id -> file; what each one brings (each carries an <inertial> on every moving link)
MODELS = {
    "kinova": "kinova/kinova.urdf",  # continuous joints, fixed joints with <axis xyz="0 0 0"/>
    "motoman_sia10d": "motoman_sia10d/sia10d.urdf",  # an identity link <origin>
    "ur5": "ur5/ur5.urdf",  # links fixed to the base without <inertial>
    "wx250s": "wx250s/wx250s.urdf",  # prismatic fingers, fixed joints merged into the gripper
    # fixed joints that carry <mimic> (the gripper): refused as mimic joints before the fix
    "talos_left_arm": "talos_left_arm/talos_left_arm.urdf",
}


def _rel(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.abs(got - want).max() / max(1.0, float(np.abs(want).max())))


def _check_against_pinocchio(text: str, model, seed: int) -> None:  # noqa: ANN001
    ref = PinModel(text, model.joint_names)
    assert ref.model.nv == model.dof  # no joint of Pinocchio's left out
    rng = np.random.default_rng(seed)
    for _ in range(3):
        q, v, a = (rng.uniform(-2.0, 2.0, size=model.dof) for _ in range(3))
        tq, tv, ta = (torch.tensor(x, dtype=F64) for x in (q, v, a))
        assert _rel(model.inverse_dynamics(tq, tv, ta).numpy(), ref.rnea(q, v, a)) < 1e-12
        assert _rel(model.mass_matrix(tq).numpy(), ref.mass(q)) < 1e-12
        grav = pin.computeGeneralizedGravity(ref.model, ref.data, ref.qpin(q))[ref.vidx]
        assert _rel(model.gravity_torques(tq).numpy(), grav) < 1e-12


@pytest.mark.filterwarnings("ignore:URDF <")  # friction not modelled, talos' non-rigid inertia
@pytest.mark.parametrize("name", sorted(MODELS))
def test_plain_dynamics_match_pinocchio_for_str_bytes_and_paths(name: str) -> None:
    path = DATA / MODELS[name]
    text = path.read_text()
    model = from_urdf(text)
    q = torch.linspace(-1.0, 1.0, model.dof, dtype=F64)
    want = model.inverse_dynamics(q, q.flip(0), q * 0.5)
    for data in (text.encode(), str(path), path):
        other = from_urdf(data)
        assert other.joint_names == model.joint_names
        assert torch.equal(other.inverse_dynamics(q, q.flip(0), q * 0.5), want)
    assert model.joint_names == tuple(thpk.build_chain_from_urdf(text).get_joint_parameter_names())
    _check_against_pinocchio(text, model, seed=len(name))


@pytest.mark.filterwarnings("ignore:URDF <")
@pytest.mark.parametrize("name", ["kinova", "talos_left_arm"])
def test_torque_rate_matches_central_differences_of_pinocchio(name: str) -> None:
    text = (DATA / MODELS[name]).read_text()
    model = from_urdf(text)
    ref = PinModel(text, model.joint_names)
    rng = np.random.default_rng(7)
    c = rng.normal(scale=0.8, size=(4, model.dof))  # q(t) = sum_j c_j t^j

    def tau(t: float) -> np.ndarray:
        q = sum(c[j] * t**j for j in range(4))
        qd = sum(j * c[j] * t ** (j - 1) for j in range(1, 4))
        qdd = 2 * c[2] + 6 * c[3] * t
        return ref.rnea(q, qd, qdd)

    got = model.inverse_dynamics(HyperTensor.from_coeffs(torch.tensor(c)))
    h = 1e-3
    m2, m1, c0, p1, p2 = (tau(t) for t in (-2 * h, -h, 0.0, h, 2 * h))
    assert _rel(got.derivative(0).numpy(), c0) < 1e-12
    # the stencil's own error is ~h^4 |tau'''''| and rounding ~1e-16 |tau| / h
    assert _rel(got.derivative(1).numpy(), (-p2 + 8 * p1 - 8 * m1 + m2) / (12 * h)) < 1e-8


def test_a_movable_mimic_joint_is_refused_by_name_and_panda_reads_without_it() -> None:
    text = (DATA / "panda/panda.urdf").read_text()
    _one_line_error(ValueError, "'panda_finger_joint2' is a mimic joint", from_urdf, text)
    # without <mimic> both readers take the finger for a joint of its own
    bare = re.sub(r"<mimic[^>]*/>", "", text)
    model = from_urdf(bare)
    assert "panda_finger_joint2" in model.joint_names
    _check_against_pinocchio(bare, model, seed=3)


# ------------------------------------------------------------------ one test per parser fix
def test_a_robot_without_links_is_refused_as_such() -> None:
    """Fails before the fix: example-robot-data's ur3.urdf (an empty <robot>) was refused as
    'exactly one root link, found none (a cycle)'; the kinematics loader names the problem."""
    _one_line_error(ValueError, "<robot> has no <link>", from_urdf, DATA / "ur3_empty/ur3.urdf")
    joints_only = (
        '<robot name="r"><joint name="j" type="fixed"><parent link="a"/><child link="b"/>'
        "</joint></robot>"
    )
    _one_line_error(ValueError, "robot 'r' has no <link>", from_urdf, joints_only)


@pytest.mark.filterwarnings("ignore:URDF <")
def test_fixed_joints_with_mimic_are_read_as_fixed() -> None:
    """Fails before the fix: talos' gripper has fixed joints carrying <mimic>, and the whole
    file was refused as 'a mimic joint' (urdfdom, Pinocchio and the kinematics loader read them
    as fixed). Compared with Pinocchio in the parametrised test above; here the bare case."""
    text = (DATA / MODELS["talos_left_arm"]).read_text()
    assert re.search(r'type="fixed">(?:(?!</joint>).)*<mimic', text, re.S)
    model = from_urdf(text)
    assert "gripper_left_inner_double_joint" not in model.joint_names
    assert model.dof == 7


def test_undeclared_namespace_prefixes_are_read() -> None:
    """Fails before the fix: 'URDF is not well-formed XML: unbound prefix' for the
    ``<sensor:camera>`` that fetch.urdf (robot-assets) has in <gazebo>, which urdfdom and the
    kinematics loader read."""
    text = (DATA / MODELS["kinova"]).read_text()
    extra = (
        '<gazebo reference="base_link" xacro:flag="1"><sensor:camera name="c">'
        "<sensor:imageSize>640 480</sensor:imageSize></sensor:camera></gazebo></robot>"
    )
    odd = text.replace("</robot>", extra)
    model, plain = from_urdf(odd), from_urdf(text)
    assert model.joint_names == plain.joint_names
    q = torch.linspace(-1.0, 1.0, model.dof, dtype=F64)
    assert torch.equal(model.inverse_dynamics(q, q, q), plain.inverse_dynamics(q, q, q))
    assert torch.equal(from_urdf(odd.encode()).mass_matrix(q), plain.mass_matrix(q))


def test_a_non_zero_link_origin_is_refused_as_by_the_kinematics_loader() -> None:
    """Fails before the fix: dynamics ignored it (as urdfdom does) while pytorch-kinematics
    applies it and the kinematics loader refuses the file: one URDF, two robots."""
    text = (DATA / MODELS["kinova"]).read_text()
    moved = re.sub(r'(<link name="j2s6s200_link_2">)', r'\1<origin xyz="0 0 0.1"/>', text)
    assert moved != text
    for build in (from_urdf, thpk.build_chain_from_urdf):
        _one_line_error(ValueError, "link 'j2s6s200_link_2' has a non-zero <origin>", build, moved)
    same = re.sub(r'(<link name="j2s6s200_link_2">)', r'\1<origin xyz="0 0 0" rpy="0 0 0"/>', text)
    assert from_urdf(same).joint_names == from_urdf(text).joint_names


@pytest.mark.parametrize(
    "data, match",
    [
        ("", "neither XML text"),
        ("  \n", "neither XML text"),
        ("no_such_robot.urdf", "neither XML text.*nor an existing file"),
        (b'<?xml version="1.0" encoding="foo-9"?><robot/>', "unknown encoding 'foo-9'"),
    ],
    ids=["empty", "whitespace", "missing_file", "unknown_encoding"],
)
def test_unreadable_input_is_a_one_line_value_error(data: object, match: str) -> None:
    """Fails before the fix: IsADirectoryError (''), FileNotFoundError, LookupError."""
    _one_line_error(ValueError, match, from_urdf, data)


# ------------------------------------------------------ what the kinematics loader refuses too
_INERTIAL = (
    '<inertial><origin xyz="0.1 0 0"/><mass value="1.5"/>'
    '<inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.04"/></inertial>'
)
_SMALL = (
    '<robot name="r"><link name="a"/><link name="b">' + _INERTIAL + "</link>"
    '<link name="c">' + _INERTIAL + "</link>"
    '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
    '<origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 0 1"/>'
    '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
    '<joint name="k" type="fixed"><parent link="b"/><child link="c"/>'
    '<origin xyz="0.3 0 0"/></joint></robot>'
)


@pytest.mark.parametrize(
    "old, new, match",
    [
        ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 nan"/>', "joint 'j'.*axis"),
        ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 1 0"/>', "joint 'j'.*axis"),
        ('<origin xyz="0 0 0.2"', '<origin xyz="0 inf 0.2"', "joint 'j'.*origin"),
        ('rpy="0 0 0"', 'rpy="0 0"', "joint 'j'.*origin"),
        ('<child link="c"/>', '<child link="d"/>', "joint 'k'.*'d'"),
        ('<robot name="r">', '<sdf name="r">', "<sdf>"),
    ],
    ids=["axis_nan", "axis_four", "origin_inf", "rpy_two", "undefined_link", "not_robot"],
)
def test_refuses_in_one_line_what_the_kinematics_loader_refuses(
    old: str, new: str, match: str
) -> None:
    bad = _SMALL.replace(old, new, 1)
    if new.startswith("<sdf"):
        bad = bad.replace("</robot>", "</sdf>")
    assert bad != _SMALL
    for build in (from_urdf, thpk.build_chain_from_urdf):
        _one_line_error(ValueError, match, build, bad)


@pytest.mark.parametrize(
    "old, new",
    [
        ('<link name="a"/>', '<link name="a"><origin xyz="0 0 0" rpy="0 0 0"/></link>'),
        ('<origin xyz="0.3 0 0"/>', '<origin xyz="0.3 0 0"/><axis xyz="0 0"/>'),
        (
            '<link name="c">',
            '<link name="c"><visual><geometry><origin xyz="nan"/><box size="1 1 1"/>'
            "</geometry></visual>",
        ),
    ],
    ids=["identity_link_origin", "fixed_joint_bogus_axis", "origin_in_geometry"],
)
def test_reads_what_the_kinematics_loader_reads(old: str, new: str) -> None:
    text = _SMALL.replace(old, new, 1)
    assert text != _SMALL
    model = from_urdf(text)
    assert model.joint_names == tuple(thpk.build_chain_from_urdf(text).get_joint_parameter_names())
    _check_against_pinocchio(_SMALL, model, seed=5)  # the same robot as without the change


def test_a_moving_joint_without_axis_turns_about_x_as_pinocchio_reads_it() -> None:
    # URDF's default axis (urdfdom, pinocchio, the kinematics loader); refused before
    text = _SMALL.replace('<axis xyz="0 0 1"/>', "", 1)
    model = from_urdf(text)
    _check_against_pinocchio(text, model, seed=6)
    explicit = from_urdf(_SMALL.replace('<axis xyz="0 0 1"/>', '<axis xyz="1 0 0"/>', 1))
    q = torch.tensor([0.7], dtype=F64)
    assert torch.equal(model.gravity_torques(q), explicit.gravity_torques(q))
    # an <axis> element without xyz stays refused by both loaders, in one line
    bad = _SMALL.replace('<axis xyz="0 0 1"/>', '<axis xzy="0 0 1"/>', 1)
    for build in (from_urdf, thpk.build_chain_from_urdf):
        _one_line_error(ValueError, "joint 'j' has an <axis> without xyz", build, bad)
