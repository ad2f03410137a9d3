"""Real SDFormat files through ``build_chain_from_sdf``, against an independent reading of the
specification.

The files in ``tests/data/sdf_<name>/`` are unchanged copies of public files (osrf/gazebo_models,
gazebosim/gz-sim, gazebosim/sdformat; see each directory's SOURCE.txt and LICENSE.txt). The
reference, :class:`_Spec`, is written here from http://sdformat.org/tutorials?tut=pose_frame_semantics
and the spec's element descriptions, sharing no code with the loader: poses by scipy
(``euler_rpy`` = extrinsic x-y-z), every link, joint and frame resolved through its
``relative_to`` (defaults: a link the model frame, a joint its child frame, a frame its
``attached_to`` frame, itself by default the model frame), the joint axis in the joint frame
unless ``expressed_in`` (or, before 1.7, ``use_parent_model_frame``; before 1.5 always) names the
model frame, and at joint values q each link moved as ``X_C(q) = X_P(q) X_P0^-1 X_J0 M(q) X_J0^-1
X_C0``. Order 0: every chain frame at random q to 1e-12. Orders 1-2: the library's hyper FK
against fourth-order central differences of the reference along a quadratic path.

The second half has one test per loader fix found on these files (each failed before it), and
the URDF loader's report of what pk's parser skips.
"""

from __future__ import annotations

import logging
import re
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

import torch_hyper.pk as thpk
from tests._refs import central_difference_errors
from tests.test_pk_loader import _one_line_error
from torch_hyper import HyperTensor

DATA = Path(__file__).parent / "data"

#: id -> (file, model to build or None); what each one brings
MODELS = {
    # 1.5: joints named like their child links (libsdformat renames them <name>_joint)
    "ur10": ("sdf_ur10/ur10.sdf", None),
    # 1.5: a licence comment before the XML declaration; a 24-joint hand
    "mpl_right_forearm": ("sdf_mpl_right_forearm/model.sdf", None),
    # 1.6: a pendulum jointed to the world, the model posed with a rotation
    "world_joint": ("sdf_world_joint/world_joint.sdf", None),
    # 1.6: a world of two models; a custom attribute with an undeclared prefix (gz:)
    "skid_steer_mecanum": ("sdf_skid_steer_mecanum/skid_steer_mecanum.sdf", "vehicle_blue"),
    # 1.4: joint poses in the child link frame, axes in the model frame
    "double_pendulum_1_4": ("sdf_double_pendulum_1_4/double_pendulum.sdf", None),
    # 1.9: an axis expressed_in a rotated <frame>
    "axis_in_rotated_frame": ("sdf_sdformat_joints/joint_axis_in_rotated_frame.sdf", None),
    # 1.8: a joint's child and parent given as <frame>s
    "joint_child_frame": ("sdf_sdformat_joints/joint_child_frame.sdf", None),
    "joint_parent_frame": ("sdf_sdformat_joints/joint_parent_frame.sdf", None),
}


# --------------------------------------------------------------------------------------------
# The reference: SDFormat's pose frame semantics, read from the specification
# --------------------------------------------------------------------------------------------


def _pose(el: ET.Element | None) -> np.ndarray:
    m = np.eye(4)
    if el is None or not (el.text or "").split():
        return m
    v = np.array(el.text.split(), dtype=float)
    if el.get("rotation_format", "euler_rpy") == "quat_xyzw":
        m[:3, :3] = Rotation.from_quat(v[3:7]).as_matrix()
    else:  # fixed-axis roll, pitch, yaw
        m[:3, :3] = Rotation.from_euler(
            "xyz", v[3:6], degrees=el.get("degrees") == "true"
        ).as_matrix()
    m[:3, 3] = v[:3]
    return m


class _Spec:
    """Model-frame poses of every link, joint and frame of one model of an SDFormat file."""

    def __init__(self, text: str, model: str | None = None) -> None:
        # what TinyXML2 reads and ElementTree does not: a late declaration, "--" in comments,
        # undeclared prefixes
        text = re.sub(r"<\?xml[^>]*\?>|<!--.*?-->", "", text, flags=re.S)
        text = re.sub(r"(</?|\s)([A-Za-z_][\w.-]*):(?=[A-Za-z_])", r"\1\2_", text)
        root = ET.fromstring(text)
        self.version = tuple(int(x) for x in root.get("version").split("."))
        tops = root.findall("model") + [
            x for w in root.findall("world") for x in w.findall("model")
        ]
        m = next(x for x in tops if model is None or x.get("name") == model)
        self.kind: dict[str, str] = {}
        self.els: dict[str, ET.Element] = {}
        raw: dict[str, tuple[np.ndarray, str]] = {}
        for el in m:
            if el.tag not in ("link", "joint", "frame"):
                continue
            name = el.get("name")
            if name in self.kind:  # before 1.7 only: libsdformat's renaming (Model.cc)
                base, i, name = name, 0, f"{name}_{el.tag}"
                while name in self.kind:
                    name, i = f"{base}_{el.tag}{i}", i + 1
            self.kind[name], self.els[name] = el.tag, el
            pose = el.find("pose")
            rel = pose.get("relative_to") if pose is not None else None
            if el.tag == "link":
                default = "__model__"
            elif el.tag == "joint":
                default = el.findtext("child").strip()
            else:
                default = el.get("attached_to") or "__model__"
            raw[name] = (_pose(pose), rel or default)
        self.joints = [n for n, k in self.kind.items() if k == "joint"]
        links = [n for n, k in self.kind.items() if k == "link"]
        self.canonical = m.get("canonical_link") or links[0]
        self.x0 = {"__model__": np.eye(4)}

        def resolve(n: str) -> np.ndarray:
            if n not in self.x0:
                p, rel = raw[n]
                self.x0[n] = resolve(rel) @ p
            return self.x0[n]

        for n in raw:
            resolve(n)
        # the model's <pose> is that of its placement_frame in the world
        x_wm = _pose(m.find("pose"))
        if m.get("placement_frame"):
            x_wm = x_wm @ np.linalg.inv(self.x0[m.get("placement_frame")])
        self.x0["world"] = np.linalg.inv(x_wm)
        self.with_world = any(self._end(j, "parent") == "world" for j in self.joints)

    def _end(self, joint: str, end: str) -> str:
        return self.els[joint].findtext(end).strip()

    def link_of(self, name: str) -> str:
        """The link the frame ``name`` is attached to."""
        if name == "__model__":
            return self.canonical
        if name == "world" or self.kind[name] == "link":
            return name
        if self.kind[name] == "joint":
            return self.link_of(self._end(name, "child"))
        return self.link_of(self.els[name].get("attached_to") or "__model__")

    def _axis(self, j: str) -> np.ndarray:
        """The joint's unit axis in the joint frame."""
        xyz = self.els[j].find("axis/xyz")
        a = np.array(xyz.text.split(), dtype=float)
        frame = xyz.get("expressed_in")
        if frame is None and self.version < (1, 7):
            flag = self.els[j].findtext("axis/use_parent_model_frame")
            in_model = self.version < (1, 5) if flag is None else flag.strip() in ("true", "1")
            frame = "__model__" if in_model else None
        r = self.x0[frame or j][:3, :3]
        return self.x0[j][:3, :3].T @ r @ (a / np.linalg.norm(a))

    def poses(self, q: dict[str, float]) -> dict[str, np.ndarray]:
        """{link, joint or frame name: model-frame pose} at joint values ``q``."""
        parent_joint = {self.link_of(self._end(j, "child")): j for j in self.joints}
        out: dict[str, np.ndarray] = {}

        def link(name: str) -> np.ndarray:
            if name not in out:
                if name not in parent_joint:
                    out[name] = self.x0[name]
                else:
                    j = parent_joint[name]
                    p = self.link_of(self._end(j, "parent"))
                    motion = np.eye(4)
                    kind = self.els[j].get("type")
                    if kind == "prismatic":
                        motion[:3, 3] = q[j] * self._axis(j)
                    elif kind != "fixed":
                        motion[:3, :3] = Rotation.from_rotvec(q[j] * self._axis(j)).as_matrix()
                    xj, inv = self.x0[j], np.linalg.inv
                    out[name] = link(p) @ inv(self.x0[p]) @ xj @ motion @ inv(xj) @ self.x0[name]
            return out[name]

        names = list(self.kind) + (["world"] if self.with_world else [])
        res = {}
        for n in names:
            lk = self.link_of(n)
            res[n] = link(lk) @ np.linalg.inv(self.x0[lk]) @ self.x0[n]
        return res

    def chain_poses(self, chain, q: np.ndarray) -> dict[str, np.ndarray]:  # noqa: ANN001
        """:meth:`poses` keyed by the chain's frames (``"<child>/<joint>"``: the joint frame)."""
        want = self.poses(dict(zip(chain.get_joint_parameter_names(), q)))
        out = {}
        for f in chain.get_frame_names(exclude_fixed=False):
            if f in want:
                out[f] = want[f]
            else:
                child, joint = f.rsplit("/", 1)
                assert child in want and self.kind[joint] == "joint", f
                out[f] = want[joint]
        return out


def _path(name: str) -> Path:
    return DATA / MODELS[name][0]


def _load(name: str, form: str = "path"):  # noqa: ANN202
    path = _path(name)
    data = {"path": path, "str": path.read_text(), "bytes": path.read_bytes()}[form]
    model = MODELS[name][1]
    return thpk.build_chain_from_sdf(data, **({"model": model} if model else {}))


def _spec(name: str) -> _Spec:
    return _Spec(_path(name).read_text(), MODELS[name][1])


def _fk(chain, coeffs: np.ndarray):  # noqa: ANN001, ANN202
    return thpk.forward_kinematics(chain, HyperTensor.from_coeffs(torch.tensor(coeffs)))


def test_reference_reads_the_tutorials_example() -> None:
    # the reference itself, against poses by hand: a 1.8 link relative_to a joint, a joint
    # relative_to a frame, an axis expressed_in the model frame
    text = """<sdf version="1.8"><model name="m">
      <link name="a"><pose>1 0 0 0 0 1.5707963267948966</pose></link>
      <frame name="f" attached_to="a"><pose>0 1 0 0 0 0</pose></frame>
      <joint name="j" type="revolute"><pose relative_to="f">0 0 1 0 0 0</pose>
        <parent>a</parent><child>b</child>
        <axis><xyz expressed_in="__model__">1 0 0</xyz></axis></joint>
      <link name="b"><pose relative_to="j">0 0 0.5 0 0 0</pose></link>
    </model></sdf>"""
    spec = _Spec(text)
    # a is turned by 90 degrees about z: 1 along a's y is 1 along the model's -x
    assert np.allclose(spec.x0["f"][:3, 3], [0.0, 0.0, 0.0])
    assert np.allclose(spec.x0["j"][:3, 3], [0.0, 0.0, 1.0])
    assert np.allclose(spec.x0["b"][:3, 3], [0.0, 0.0, 1.5])
    # 90 degrees about the model's x axis: b (0.5 above the joint) swings to -y
    got = spec.poses({"j": np.pi / 2})["b"]
    assert np.allclose(got[:3, 3], [0.0, -0.5, 1.0])


@pytest.mark.parametrize("name", list(MODELS))
def test_sdf_frames_match_the_specification(name: str) -> None:
    chains = {form: _load(name, form) for form in ("path", "str", "bytes")}
    chain = chains["path"]
    spec = _spec(name)
    rng = np.random.default_rng(0)
    n = len(chain.get_joint_parameter_names())
    for _ in range(3):
        q = rng.uniform(-1.5, 1.5, n)
        got = {form: _fk(c, np.stack([q, np.zeros(n)])) for form, c in chains.items()}
        want = spec.chain_poses(chain, q)
        assert len(want) == len(got["path"]) >= 2
        for frame, pose in want.items():
            err = float(np.abs(got["path"][frame].primal.numpy() - pose).max())
            assert err < 1e-12, (frame, err)
            for form in ("str", "bytes"):
                assert torch.equal(got[form][frame].primal, got["path"][frame].primal)


@pytest.mark.parametrize(
    "name", [n for n in MODELS if n not in ("joint_child_frame", "joint_parent_frame")]
)
def test_sdf_derivatives_match_central_differences(name: str) -> None:
    chain = _load(name)
    spec = _spec(name)
    n = len(chain.get_joint_parameter_names())
    assert n >= 1
    rng = np.random.default_rng(1)
    q0, v, a = rng.uniform(-1, 1, n), rng.normal(size=n), rng.normal(size=n)
    got = _fk(chain, np.stack([q0, v, a / 2]))
    e1, e2 = central_difference_errors(
        got, lambda t: spec.chain_poses(chain, q0 + v * t + a * t * t / 2)
    )
    assert e1 < 1e-8 and e2 < 5e-8, (e1, e2)


# --------------------------------------------------------------------------------------------
# One test per loader fix (each failed before it)
# --------------------------------------------------------------------------------------------


def test_declaration_after_a_comment_is_read() -> None:
    # gazebo_models' mpl_right_forearm: a licence comment, then <?xml ...?> (TinyXML2 reads it);
    # ElementTree's ParseError escaped before
    text = _path("mpl_right_forearm").read_text()
    assert text.lstrip().startswith("<!--") and "<?xml" in text
    assert len(_load("mpl_right_forearm").get_joint_parameter_names()) == 24


def test_a_world_of_several_models_builds_the_named_one() -> None:
    # skid_steer_mecanum: <fdir1 gz:expressed_in=> (prefix never declared; a ParseError before) in
    # a world of ground_plane and vehicle_blue; without model= the refusal names both
    path = _path("skid_steer_mecanum")
    assert '<fdir1 gz:expressed_in="chassis">' in path.read_text()
    assert _load("skid_steer_mecanum").get_joint_parameter_names() == [
        "front_left_wheel_joint",
        "front_right_wheel_joint",
        "rear_left_wheel_joint",
        "rear_right_wheel_joint",
    ]
    _one_line_error(
        ValueError,
        r"found 2 \('ground_plane', 'vehicle_blue'\); pass model=<name>",
        thpk.build_chain_from_sdf,
        path,
    )
    _one_line_error(
        ValueError, "model='nope'.*'vehicle_blue'", thpk.build_chain_from_sdf, path, model="nope"
    )


def test_joints_named_like_links_before_1_7_are_renamed_as_libsdformat_does() -> None:
    # gazebo_models' ur10 (1.5): joint 'wrist_1' joins link 'wrist_1'; refused before as a name
    # "used twice"; libsdformat (Model.cc) renames such a joint to 'wrist_1_joint'
    assert _load("ur10").get_joint_parameter_names() == [
        "shoulder_pan",
        "shoulder_lift",
        "elbow",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ]
    link = '<link name="{n}"/>'
    joint = '<joint name="{n}" type="fixed"><parent>a</parent><child>b</child></joint>'
    body = link.format(n="a") + link.format(n="b") + joint.format(n="b")

    def sdf(version: str, inner: str) -> str:
        return f'<sdf version="{version}"><model name="m">{inner}</model></sdf>'

    assert thpk.build_chain_from_sdf(sdf("1.6", body)).get_frame_names(exclude_fixed=False) == [
        "a",
        "b",
    ]
    _one_line_error(
        ValueError, "name 'b' is used twice", thpk.build_chain_from_sdf, sdf("1.7", body)
    )
    # a link after a joint of its name: libsdformat renames the link, joints naming it mean the
    # joint: refused
    late = link.format(n="a") + joint.format(n="b") + link.format(n="b")
    _one_line_error(
        ValueError, "link 'b' .* comes after a joint", thpk.build_chain_from_sdf, sdf("1.6", late)
    )


def test_the_world_frame_is_placed_by_the_model_pose() -> None:
    # gz-sim's world_joint: model pose "0 0 0.5 1.57 0 0", a revolute joint to the world; the
    # chain's 'world' frame sat at the model frame's origin before (off by the whole pose)
    chain = _load("world_joint")
    assert "world" in chain.get_frame_names(exclude_fixed=False)
    got = chain.forward_kinematics(torch.tensor([[0.3]], dtype=torch.float64))
    x_wm = np.eye(4)
    x_wm[:3, :3] = Rotation.from_euler("xyz", [1.57, 0, 0]).as_matrix()
    x_wm[:3, 3] = [0, 0, 0.5]
    assert np.abs(got["world"].get_matrix()[0].numpy() - np.linalg.inv(x_wm)).max() < 1e-15


def test_joint_parent_and_child_may_be_frames_from_1_8() -> None:
    # sdformat's joint_child_frame / joint_parent_frame (1.8): refused before ("names link
    # 'child_frame', which is not in the model"); the joint's pose is relative to its child frame
    for name in ("joint_child_frame", "joint_parent_frame"):
        chain = _load(name)
        assert chain.get_frame_names(exclude_fixed=False)[:2] == ["parent_link", "child_link"]
    # a joint whose parent and child resolve to one link, and a joint cycle, are refused
    bad = (DATA / "sdf_sdformat_joints/joint_child_frame.sdf").read_text()
    bad = bad.replace("<parent>parent_link</parent>", "<parent>child_link</parent>")
    _one_line_error(
        ValueError, "connects link 'child_link' to itself", thpk.build_chain_from_sdf, bad
    )


def test_what_libsdformat_refuses_is_refused() -> None:
    # sdformat's joint_child_world (1.6): loaded before, with a chain frame 'world' at identity
    _one_line_error(
        ValueError,
        "joint 'joint' has child 'world'",
        thpk.build_chain_from_sdf,
        DATA / "sdf_sdformat_joints/joint_child_world.sdf",
    )

    def sdf(body: str, version: str = "1.8") -> str:
        return f'<sdf version="{version}"><model name="m"><link name="a"/>{body}</model></sdf>'

    for body, msg in [
        # read as the model frame before: wrong whenever the model has a pose
        ('<frame name="f"><pose relative_to="world"/></frame>', "relative to 'world'"),
        ('<frame name="f" attached_to="world"/>', "relative to 'world'"),
        ('<link name="__b__"/>', "link '__b__' in model 'm': the name is reserved"),
        ('<link name="world"/>', "link 'world' in model 'm': the name is reserved"),
        (
            '<link name="b"/><joint name="j" type="revolute"><parent>a</parent><child>b</child>'
            "<axis><xyz>0 0 1</xyz><use_parent_model_frame>1</use_parent_model_frame></axis>"
            "</joint>",
            "joint 'j' has <use_parent_model_frame>, which SDFormat 1.7",
        ),
        ('<link name="b"><pose>0 0 nan 0 0 0</pose></link>', "<pose> of link 'b': cannot read"),
        ('<link name="b"><pose>0 0 0 0 0</pose></link>', "as 6 finite numbers"),
    ]:
        _one_line_error(ValueError, re.escape(msg), thpk.build_chain_from_sdf, sdf(body))
    axis = (
        '<link name="b"/><joint name="j" type="revolute"><parent>a</parent><child>b</child>'
        "<axis><xyz>0 0 z</xyz></axis></joint>"
    )
    _one_line_error(
        ValueError, "<axis><xyz> of joint 'j': cannot read", thpk.build_chain_from_sdf, sdf(axis)
    )
    # versions: read as before from 1.3 (1.4's semantics) to 1.12; others refused by name
    assert thpk.build_chain_from_sdf(sdf("", "1.3")).get_frame_names(exclude_fixed=False) == ["a"]
    for v in ("1.13", "2.0", "x"):
        _one_line_error(ValueError, f"<sdf version='{v}'>", thpk.build_chain_from_sdf, sdf("", v))
    _one_line_error(
        ValueError,
        "SDFormat before 1.3",
        thpk.build_chain_from_sdf,
        '<gazebo version="1.0"><model name="m"/></gazebo>',
    )
    # not well-formed: one line (ElementTree's ParseError escaped before); "--" in a comment
    # (gz-sim's example worlds) is read, as TinyXML2 reads it
    _one_line_error(ValueError, "not well-formed", thpk.build_chain_from_sdf, sdf("<link name=b/>"))
    dashes = sdf("<!-- gz topic --msgtype x -->")
    assert thpk.build_chain_from_sdf(dashes).get_frame_names(exclude_fixed=False) == ["a"]


# --------------------------------------------------------------------------------------------
# URDF: what pk's parser skips is reported once per call
# --------------------------------------------------------------------------------------------

_URDF_UNKNOWN = """<robot name="r">
  <link name="a"><sensor_x/></link><link name="b"><foo/></link>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1" bogus="2"/></joint>
  <plugin_y/>
</robot>"""


def test_urdf_unknown_tags_give_one_warning(capfd: pytest.CaptureFixture[str]) -> None:
    # pk's parser wrote one stderr line per unknown element, once per parse (thousands for
    # files with many sensor tags) and no warning
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        chain = thpk.build_chain_from_urdf(_URDF_UNKNOWN)
    out, err = capfd.readouterr()
    assert "Unknown" not in out + err
    assert chain.get_joint_parameter_names() == ["j"]
    assert len(caught) == 1, [str(w.message) for w in caught]
    msg = str(caught[0].message)
    assert "\n" not in msg and caught[0].filename == __file__
    assert "skipped 4 elements or attributes" in msg, msg
    assert "4 distinct: 'sensor_x', 'foo', 'bogus', 'plugin_y'" in msg, msg


def test_urdf_unknown_attributes_alone_are_logged_once(caplog: pytest.LogCaptureFixture) -> None:
    # panda's <dynamics D= K= mu_coulomb= mu_viscous=>: 28 lines before; one logged line now
    # (and no warning: tests/test_real_urdf_models.py loads panda with warnings as errors)
    with caplog.at_level(logging.WARNING), warnings.catch_warnings():
        warnings.simplefilter("error")
        thpk.build_chain_from_urdf(DATA / "panda/panda.urdf")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1, lines
    assert "skipped 28 elements or attributes" in lines[0] and "'mu_coulomb'" in lines[0]
