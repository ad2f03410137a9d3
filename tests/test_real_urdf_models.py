"""Real URDF files through ``build_chain_from_urdf``, against Pinocchio's kinematics.

The files in ``tests/data/<robot>/`` are unchanged copies of public files (see each directory's
SOURCE.txt and LICENSE.txt), without their meshes: the kinematics reader needs none. The
reference is Pinocchio's own URDF reader (urdfdom) on the same text, built without a root
joint and with ``mimic=False`` (each mimic joint a joint of its own, as the loader reads it).

Order 0: every frame (each link) against ``data.oMf`` at random joint values within the
limits, for the file given as str, bytes and path. Orders 1-2: against fourth-order central
differences of Pinocchio's poses along a quadratic joint path. Pinocchio's configuration is
mapped by joint name (a continuous joint is a (cos, sin) pair there).

The last tests are one per loader fix found on real files (example-robot-data, the
urdf_files_dataset collection): each failed before its fix.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

import torch_hyper.pk as thpk
from tests._refs import central_difference_errors
from tests.test_pk_loader import _one_line_error
from torch_hyper import HyperTensor

pin = pytest.importorskip("pinocchio")

DATA = Path(__file__).parent / "data"

#: id -> file; what each one brings
MODELS = {
    "kinova": "kinova/kinova.urdf",  # continuous joints, fixed joints with <axis xyz="0 0 0"/>
    "panda": "panda/panda.urdf",  # prismatic fingers, a <mimic> joint
    # a 7-joint arm, a gripper of fixed joints that carry <mimic>, <axis xyz="0 0 0"/>
    "talos_left_arm": "talos_left_arm/talos_left_arm.urdf",
    "motoman_sia10d": "motoman_sia10d/sia10d.urdf",  # a link <origin> that is the identity
}


class _Pinocchio:
    """Pinocchio's poses of a URDF's links, with q in the chain's joint order."""

    def __init__(self, text: str, joint_names: list[str]) -> None:
        self.m = pin.buildModelFromXML(text, mimic=False)
        self.d = self.m.createData()
        self.slots = []
        for name in joint_names:
            jid = self.m.getJointId(name)
            assert jid < self.m.njoints, name
            j = self.m.joints[jid]
            self.slots.append((j.idx_q, j.nq))
        assert self.m.njoints - 1 == len(joint_names)  # no joint of Pinocchio's left out

    def random_q(self, rng: np.random.Generator) -> np.ndarray:
        out = []
        for iq, nq in self.slots:
            lo, hi = self.m.lowerPositionLimit[iq], self.m.upperPositionLimit[iq]
            if nq == 1 and np.isfinite(lo) and np.isfinite(hi) and hi > lo:
                out.append(rng.uniform(lo, hi))
            else:
                out.append(rng.uniform(-math.pi, math.pi))
        return np.array(out)

    def poses(self, q: np.ndarray, frames) -> dict[str, np.ndarray]:  # noqa: ANN001
        x = pin.neutral(self.m)
        for (iq, nq), v in zip(self.slots, q):
            if nq == 1:
                x[iq] = v
            else:  # continuous: (cos, sin)
                x[iq], x[iq + 1] = math.cos(v), math.sin(v)
        pin.forwardKinematics(self.m, self.d, x)
        pin.updateFramePlacements(self.m, self.d)
        out = {}
        for f in frames:
            fid = self.m.getFrameId(f, pin.BODY)
            assert fid < self.m.nframes, f
            out[f] = self.d.oMf[fid].homogeneous.copy()
        return out


def _load(name: str, form: str = "path"):  # noqa: ANN202
    path = DATA / MODELS[name]
    data = {"path": path, "str": path.read_text(), "bytes": path.read_bytes()}[form]
    return thpk.build_chain_from_urdf(data)


def _fk(chain, coeffs: np.ndarray):  # noqa: ANN001, ANN202
    return thpk.forward_kinematics(chain, HyperTensor.from_coeffs(torch.tensor(coeffs)))


@pytest.mark.parametrize("name", list(MODELS))
def test_urdf_frames_match_pinocchio(name: str) -> None:
    chains = {form: _load(name, form) for form in ("path", "str", "bytes")}
    names = chains["path"].get_joint_parameter_names()
    ref = _Pinocchio((DATA / MODELS[name]).read_text(), names)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(3):
        q = ref.random_q(rng)
        coeffs = np.stack([q, np.zeros_like(q)])
        got = {form: _fk(c, coeffs) for form, c in chains.items()}
        want = ref.poses(q, got["path"])
        assert len(want) > 3
        for frame, pose in want.items():
            worst = max(worst, float(np.abs(got["path"][frame].primal.numpy() - pose).max()))
            for form in ("str", "bytes"):
                assert torch.equal(got[form][frame].primal, got["path"][frame].primal)
    assert worst < 1e-13, worst


@pytest.mark.parametrize("name", list(MODELS))
def test_urdf_derivatives_match_pinocchio_differences(name: str) -> None:
    chain = _load(name)
    ref = _Pinocchio((DATA / MODELS[name]).read_text(), chain.get_joint_parameter_names())
    rng = np.random.default_rng(1)
    n = len(ref.slots)
    q0, v, a = ref.random_q(rng), rng.normal(size=n), rng.normal(size=n)
    got = _fk(chain, np.stack([q0, v, a / 2]))
    e1, e2 = central_difference_errors(got, lambda t: ref.poses(q0 + v * t + a * t * t / 2, got))
    # the differences' own error (h^4 truncation, rounding / h^2) is ~1e-11 and ~1e-9
    assert e1 < 1e-8 and e2 < 5e-8, (e1, e2)


def test_mimic_joints_are_joints_of_their_own() -> None:
    # documented: <mimic> is not applied; a mimic joint has its own entry in q (Pinocchio's
    # mimic=False); panda_finger_joint2 mimics panda_finger_joint1
    chain = _load("panda")
    names = chain.get_joint_parameter_names()
    text = (DATA / MODELS["panda"]).read_text()
    assert '<mimic joint="panda_finger_joint1"/>' in text
    assert names[-2:] == ["panda_finger_joint1", "panda_finger_joint2"]
    assert pin.buildModelFromXML(text, mimic=True).nq == len(names) - 1
    q = np.zeros(len(names))
    q[-1] = 0.03  # the mimic joint alone
    got = _fk(chain, np.stack([q, q]))
    rest = _fk(chain, np.stack([0 * q, q]))
    for frame, pose in _Pinocchio(text, names).poses(q, got).items():
        assert np.abs(got[frame].primal.numpy() - pose).max() < 1e-15, frame
    assert not torch.equal(got["panda_rightfinger"].primal, rest["panda_rightfinger"].primal)
    assert torch.equal(got["panda_leftfinger"].primal, rest["panda_leftfinger"].primal)


# --------------------------------------------------------------------------------------------
# One test per loader fix (each failed before it)
# --------------------------------------------------------------------------------------------

_TWO_LINKS = (
    '<robot name="r"><link name="a"/><link name="b"/>'
    '<joint name="j" type="{type}"><parent link="a"/><child link="b"/>{body}</joint>{extra}'
    "</robot>"
)
_LIMIT = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'


def _one_joint(type: str, body: str, extra: str = "") -> str:  # noqa: A002
    return _TWO_LINKS.format(type=type, body=body, extra=extra)


def _agrees_with_pinocchio(text: str) -> None:
    chain = thpk.build_chain_from_urdf(text)
    names = chain.get_joint_parameter_names()
    ref = _Pinocchio(text, names)
    q = np.linspace(0.3, 0.9, len(names))
    got = _fk(chain, np.stack([q, q]))
    for frame, pose in ref.poses(q, got).items():
        assert np.abs(got[frame].primal.numpy() - pose).max() < 1e-14, frame


def test_identity_link_origin_is_read_and_other_link_origins_refused() -> None:
    # motoman sia10d's <link name="world"><origin rpy="0 0 0" xyz="0 0 0"/></link>: refused
    # before ("has an <origin>"), though ignoring it (urdfdom) and applying it (pk) agree
    assert thpk.build_chain_from_urdf(DATA / MODELS["motoman_sia10d"]).n_joints == 7
    _agrees_with_pinocchio(
        _TWO_LINKS.format(type="revolute", body=_LIMIT, extra="").replace(
            '<link name="a"/>', '<link name="a"><origin xyz="0 0 0"/></link>'
        )
    )
    _one_line_error(
        ValueError,
        "^link 'b' has a non-zero <origin>",
        thpk.build_chain_from_urdf,
        _one_joint("fixed", "").replace(
            '<link name="b"/>', '<link name="b"><origin rpy="0 0 1"/></link>'
        ),
    )


def test_fixed_joint_axis_without_xyz_is_ignored() -> None:
    # amrPioneer3DX.urdf's fixed base_top_joint has <axis xzy="0 0 1"/>: urdfdom reads no axis
    # of a fixed joint; pk's parser failed with "'NoneType' object has no attribute 'split'"
    text = _one_joint("fixed", '<origin xyz="0 0 0.2"/><axis xzy="0 0 1"/>')
    chain = thpk.build_chain_from_urdf(text)
    got = chain.forward_kinematics(torch.zeros(1, 0, dtype=torch.float64))["b"].get_matrix()[0]
    assert got[2, 3] == 0.2
    # on a moving joint the axis is unknown: refused by name
    _one_line_error(
        ValueError,
        "^joint 'j' has an <axis> without xyz",
        thpk.build_chain_from_urdf,
        _one_joint("revolute", '<axis xzy="0 0 1"/>' + _LIMIT),
    )


def test_origin_inside_geometry_is_not_kinematics() -> None:
    # pioneer-lx-devil.urdf has an <origin> inside a visual <geometry>: pk's parser asserted
    # "One element only for geometric"; urdfdom ignores it
    vis = '<visual><geometry><box size="1 1 1"/><origin xyz="0 0 1"/></geometry></visual>'
    _agrees_with_pinocchio(
        _one_joint("revolute", '<axis xyz="0 1 0"/>' + _LIMIT).replace(
            '<link name="b"/>', f'<link name="b">{vis}</link>'
        )
    )


def test_undeclared_namespace_prefix_is_read() -> None:
    # fetch.urdf (robot-assets) writes <sensor:camera> inside <gazebo> without declaring
    # "sensor": TinyXML (urdfdom) reads it, lxml refused ("Namespace prefix sensor ...")
    extra = '<gazebo reference="b"><sensor:camera name="c"><x:y a:b="1"/></sensor:camera></gazebo>'
    _agrees_with_pinocchio(_one_joint("revolute", '<axis xyz="0 0 1"/>' + _LIMIT, extra))


def test_robot_without_links_is_refused_in_one_line() -> None:
    # example-robot-data's ur_description/urdf/ur3.urdf is a <robot> with only a comment:
    # IndexError before
    _one_line_error(
        ValueError,
        r"^<robot> has no <link>",
        thpk.build_chain_from_urdf,
        DATA / "ur3_empty" / "ur3.urdf",
    )
    _one_line_error(
        ValueError,
        r"root element is <sdf>, not <robot>.*build_chain_from_sdf",
        thpk.build_chain_from_urdf,
        '<sdf version="1.6"><model name="m"><link name="a"/></model></sdf>',
    )
    _one_line_error(
        ValueError,
        "^URDF is not well-formed XML: mismatched tag",
        thpk.build_chain_from_urdf,
        "<robot><link></robot>",
    )


@pytest.mark.parametrize(
    ("body", "match"),
    [
        # AssertionError "Invalid vector length", naming nothing, before
        ('<axis xyz="0 0 1 0"/>', r"^joint 'j' has <axis xyz='0 0 1 0'>, not three finite"),
        # a two-line ParseError before
        ('<origin xyz="1 2"/>', r"^joint 'j' has <origin xyz='1 2'>, not three finite"),
        # loaded before, every pose below it NaN (urdfdom refuses it)
        ('<origin rpy="nan 0 0"/>', r"^joint 'j' has <origin rpy='nan 0 0'>, not three finite"),
    ],
)
def test_joint_numbers_are_checked_in_one_line(body: str, match: str) -> None:
    _one_line_error(
        ValueError, match, thpk.build_chain_from_urdf, _one_joint("revolute", body + _LIMIT)
    )


def test_pk_parse_errors_are_one_line() -> None:
    # drake's robotiq_tendons.urdf has a <limit> without effort: urdfdom and pk refuse it; pk's
    # ParseError said so in two lines
    _one_line_error(
        ValueError,
        r"joint\[@name='j'\]/limit: Required attribute not set in XML: effort",
        thpk.build_chain_from_urdf,
        _one_joint("revolute", '<limit lower="-1" upper="1" velocity="1"/>'),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing is refused in a warning
        thpk.build_chain_from_urdf(DATA / MODELS["panda"])
