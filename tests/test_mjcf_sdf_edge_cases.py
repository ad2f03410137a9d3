"""Edge cases of the MJCF and SDFormat loaders, each checked against the format's own semantics.

MJCF against MuJoCo's ``mj_kinematics``; SDFormat against poses computed by hand from the
specification. Each test here failed before the fix it names.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

import torch_hyper.pk as thpk
from tests.test_pk_loader import _P, _motion, _one_line_error

# --------------------------------------------------------------------------------------------
# MJCF: generated joint names, includes next to a file loaded with assets
# --------------------------------------------------------------------------------------------


def _mujoco_worst(chain, mjcf: str, seed: int = 0, path: Path | None = None) -> float:  # noqa: ANN001
    """Largest difference of every body frame to mj_kinematics at random qpos.

    The chain's q is MuJoCo's qpos in order (hinge and slide joints only), so this also checks
    that the chain orders its joints as MuJoCo orders qpos.
    """
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(path)) if path else mujoco.MjModel.from_xml_string(mjcf)
    d = mujoco.MjData(m)
    assert chain.n_joints == m.nq == m.njnt
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(4):
        qpos = rng.uniform(-1.5, 1.5, m.nq)
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        got = chain.forward_kinematics(torch.tensor(qpos, dtype=torch.float64))
        for i in range(1, m.nbody):
            g = got[m.body(i).name or f"body{i}"].get_matrix()[0].numpy()
            worst = max(worst, float(np.abs(g[:3, :3] - d.xmat[i].reshape(3, 3)).max()))
            worst = max(worst, float(np.abs(g[:3, 3] - d.xpos[i]).max()))
    return worst


CLASH = """<mujoco><worldbody><body name="b"><joint axis="0 0 1"/><geom size=".1"/>
  <body name="c" pos="1 0 0"><joint name="b_joint0" axis="0 1 0"/><geom size=".1"/>
  </body></body></worldbody></mujoco>"""

# a generated name that collides with a named joint, with a generated fallback name, and with a
# fixed-frame helper name; two unnamed joints on one body (virtual frames)
CLASH_MANY = """<mujoco><worldbody>
  <body name="b" pos="0.1 0.2 0.3"><joint axis="0 0 1" pos="0 0.1 0"/><joint type="slide"
      axis="1 0 0"/><geom size=".1"/>
    <body name="c" pos="1 0 0" euler="0.3 0.2 0.1"><joint name="b_joint0" axis="0 1 0"/>
      <geom size=".1"/>
      <body name="d" pos="0 0.5 0"><joint name="b_joint0_1" axis="1 0 0"/><geom size=".1"/>
        <body name="e" pos="0 0 0.5"><joint name="e_fixed_joint" pos="0 0.1 0"
            axis="1 1 0"/>
          <geom size=".1"/><body name="f" pos="0.2 0 0"><geom size=".1"/></body>
        </body></body></body></body></worldbody></mujoco>"""


@pytest.mark.parametrize("mjcf", [CLASH, CLASH_MANY], ids=["clash", "clash_many"])
def test_mjcf_generated_joint_names_never_clash(mjcf: str) -> None:
    chain = thpk.build_chain_from_mjcf(mjcf)
    names = chain.get_joint_parameter_names()
    assert len(names) == len(set(names))
    assert sorted(chain.joint_indices[chain.joint_indices >= 0].tolist()) == list(
        range(chain.n_joints)
    )
    assert "b_joint0" in names  # a named joint keeps its name
    # no fixed joint shares a name with a moving one (pk's find_joint returns the first match)
    # (pk's get_joints(exclude_fixed=False) returns moving joints only: walk the frames)
    stack, fixed = [chain._root], set()
    while stack:
        fr = stack.pop()
        stack.extend(fr.children)
        if fr.joint.joint_type == "fixed":
            fixed.add(fr.joint.name)
    assert not fixed & set(names)
    assert _mujoco_worst(chain, mjcf) < 5e-15


def test_mjcf_generated_joint_names_are_deterministic_and_documented() -> None:
    names = thpk.build_chain_from_mjcf(CLASH_MANY).get_joint_parameter_names()
    # the rule in build_chain_from_mjcf's docstring: "<body>_joint<k>", then "_1", "_2", ...
    assert names == ["b_joint0_2", "b_joint1", "b_joint0", "b_joint0_1", "e_fixed_joint"]


def test_mjcf_path_with_assets_resolves_includes_next_to_the_file(tmp_path: Path) -> None:
    part = """<mujoco><body name="p" pos="0 1 0" euler="0.2 0 0"><joint name="pj" axis="1 0 0"/>
      <geom type="mesh" mesh="m"/></body></mujoco>"""
    main = """<mujoco><asset><mesh name="m" file="m.obj"/></asset>
      <worldbody><include file="part.xml"/></worldbody></mujoco>"""
    (tmp_path / "part.xml").write_text(part)
    (tmp_path / "main.xml").write_text(main)
    obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    (tmp_path / "m.obj").write_bytes(obj)  # a real file, so MuJoCo can read the reference
    for data in (str(tmp_path / "main.xml"), tmp_path / "main.xml"):
        # the mesh comes from assets, the include from the file's directory
        chain = thpk.build_chain_from_mjcf(data, assets={"m.obj": obj})
        assert chain.get_joint_parameter_names() == ["pj"]
        assert _mujoco_worst(chain, "", path=tmp_path / "main.xml") < 5e-15


# --------------------------------------------------------------------------------------------
# SDFormat: 1.4 joint axes, refused and kept elements
# --------------------------------------------------------------------------------------------

SDF14 = """<sdf version="{v}"><model name="m">
  <link name="base"><pose>0.1 0.2 0.3 0 0 0.4</pose></link>
  <link name="l1"><pose>0 0 1 0 1.5707963267948966 0</pose></link>
  <joint name="j1" type="revolute"><parent>base</parent><child>l1</child>
    <pose>0.5 0 0 0 0 0</pose><axis><xyz>0 0 1</xyz>{upm}</axis></joint>
</model></sdf>"""


def _sdf14_by_hand(q: float, axis_in_model: bool) -> dict[str, np.ndarray]:
    # SDFormat 1.4: link poses in the model frame, the joint pose in the child link frame; the
    # axis in the parent model frame (1.4 has no other choice), else in the joint frame
    base0 = _P([0.1, 0.2, 0.3], [0, 0, 0.4])
    l10 = _P([0, 0, 1], [0, math.pi / 2, 0])
    j0 = l10 @ _P([0.5, 0, 0], [0, 0, 0])
    axis = j0[:3, :3].T @ np.array([0.0, 0.0, 1.0]) if axis_in_model else [0.0, 0.0, 1.0]
    l1 = j0 @ _motion(axis, q) @ np.linalg.inv(j0) @ l10
    return {"base": base0, "l1": l1}


@pytest.mark.parametrize(
    ("version", "upm", "axis_in_model"),
    [
        ("1.4", "", True),  # 1.4 semantics (sdformat's 1.4 -> 1.5 converter adds the flag)
        ("1.3", "", True),
        ("1.5", "", False),  # from 1.5 on the default is the joint frame
        ("1.5", "<use_parent_model_frame>true</use_parent_model_frame>", True),
        ("1.4", "<use_parent_model_frame>false</use_parent_model_frame>", False),
    ],
)
def test_sdf_axis_before_1_5_is_in_the_parent_model_frame(
    version: str, upm: str, axis_in_model: bool
) -> None:
    chain = thpk.build_chain_from_sdf(SDF14.format(v=version, upm=upm))
    for q in (0.3, -1.1):
        got = chain.forward_kinematics(torch.tensor([q], dtype=torch.float64))
        for name, ref in _sdf14_by_hand(q, axis_in_model).items():
            assert np.abs(got[name].get_matrix()[0].numpy() - ref).max() < 5e-15, name


def test_sdf_axis_1_4_turns_about_the_model_z_axis() -> None:
    # the same claim without the helper: the child's rotation relative to q = 0 is Rz(q) about
    # the joint origin, whatever the child's own orientation (here Ry(90 deg))
    chain = thpk.build_chain_from_sdf(SDF14.format(v="1.4", upm=""))
    fk = chain.forward_kinematics(torch.tensor([[0.0], [0.3]], dtype=torch.float64))
    m0, m1 = fk["l1"].get_matrix().numpy()
    c, s = math.cos(0.3), math.sin(0.3)
    assert np.abs(m1[:3, :3] @ m0[:3, :3].T - [[c, -s, 0], [s, c, 0], [0, 0, 1]]).max() < 5e-15


def _sdf(body: str, version: str = "1.7") -> str:
    return f'<sdf version="{version}"><model name="m"><link name="a"/>{body}</model></sdf>'


def test_sdf_include_is_refused_with_its_uri() -> None:
    inc = "<include><uri>model://gripper</uri><name>g</name><pose>0 0 1 0 0 0</pose></include>"
    _one_line_error(ValueError, "<include> 'model://gripper'", thpk.build_chain_from_sdf, _sdf(inc))
    _one_line_error(ValueError, "<include>", thpk.build_chain_from_sdf, _sdf("<include/>"))
    world = f'<sdf version="1.7"><world name="w">{inc}<model name="m"><link name="a"/></model>'
    _one_line_error(
        ValueError,
        "<include> 'model://gripper'",
        thpk.build_chain_from_sdf,
        world + "</world></sdf>",
    )


def test_sdf_refusals_kept() -> None:
    ball = '<link name="b"/><joint name="j" type="ball"><parent>a</parent><child>b</child></joint>'
    _one_line_error(
        ValueError, "joint 'j' is of type 'ball'", thpk.build_chain_from_sdf, _sdf(ball)
    )
    nested = '<model name="n"><link name="b"/></model>'
    _one_line_error(ValueError, "nested models", thpk.build_chain_from_sdf, _sdf(nested))


# the model frame is attached to the canonical link "arm", which moves: so does "mf"
SDF_FRAMES = """<sdf version="1.8"><model name="m" canonical_link="arm">
  <link name="base"><pose>0.1 0 0 0 0 0.2</pose></link>
  <link name="arm"><pose>0 0 0.5 0.3 0 0</pose></link>
  <joint name="j" type="revolute"><parent>base</parent><child>arm</child>
    <pose>0 0.2 0 0 0 0</pose><axis><xyz>1 0 0</xyz></axis></joint>
  <frame name="tool" attached_to="arm"><pose>0 0 0.3 0 0.4 0</pose></frame>
  <frame name="tcp" attached_to="tool"><pose relative_to="base">1 0 0 0 0 0</pose></frame>
  <frame name="jf" attached_to="j"/>
  <frame name="mf"><pose>0.2 0.1 0 0 0 0</pose></frame>
  <frame name="bf" attached_to="base"><pose relative_to="tool">0 0 0 0 0 0.5</pose></frame>
</model></sdf>"""


def test_sdf_frames_are_chain_frames_on_their_attached_link() -> None:
    # SDFormat 1.7+: a <frame> moves with the link it is attached to (a joint: its child; the
    # model frame: the canonical link); its pose (relative_to, else attached_to) fixes the offset
    chain = thpk.build_chain_from_sdf(SDF_FRAMES)
    base0, arm0 = _P([0.1, 0, 0], [0, 0, 0.2]), _P([0, 0, 0.5], [0.3, 0, 0])
    j0 = arm0 @ _P([0, 0.2, 0], [0, 0, 0])
    tool0 = arm0 @ _P([0, 0, 0.3], [0, 0.4, 0])
    x0 = {
        "base": base0,
        "arm": arm0,
        "tool": tool0,
        "tcp": base0 @ _P([1, 0, 0], [0, 0, 0]),
        "jf": j0,
        "mf": _P([0.2, 0.1, 0], [0, 0, 0]),
        "bf": tool0 @ _P([0, 0, 0], [0, 0, 0.5]),
    }
    on = {"tool": "arm", "tcp": "arm", "jf": "arm", "mf": "arm", "bf": "base"}
    for q in (0.0, 0.7):
        move = j0 @ _motion([1, 0, 0], q) @ np.linalg.inv(j0)  # arm's motion in the model frame
        got = chain.forward_kinematics(torch.tensor([q], dtype=torch.float64))
        for name, ref in x0.items():
            want = move @ ref if on.get(name, name) == "arm" else ref
            assert np.abs(got[name].get_matrix()[0].numpy() - want).max() < 5e-15, name


def test_sdf_refuses_what_it_would_misplace() -> None:
    # 1.5/1.6 //pose/@frame has no defined semantics: refused rather than ignored
    legacy = '<link name="b"><pose frame="a">1 0 0 0 0 0</pose></link>'
    legacy += '<joint name="j" type="fixed"><parent>a</parent><child>b</child></joint>'
    _one_line_error(
        ValueError, "<pose frame='a'> of link 'b'", thpk.build_chain_from_sdf, _sdf(legacy, "1.6")
    )
    # a virtual "<child>/<joint>" frame and a link of that name would share one pk frame
    clash = (
        '<link name="b"/><link name="b/j"/><joint name="j" type="revolute"><parent>a</parent>'
        "<child>b</child><pose>0 0 1 0 0 0</pose><axis><xyz>0 0 1</xyz></axis></joint>"
        '<joint name="k" type="fixed"><parent>a</parent><child>b/j</child></joint>'
    )
    _one_line_error(
        ValueError, "frame name 'b/j' is used twice", thpk.build_chain_from_sdf, _sdf(clash)
    )
    cyc = (
        '<frame name="f" attached_to="g"><pose relative_to="a"/></frame>'
        '<frame name="g" attached_to="f"><pose relative_to="a"/></frame>'
    )
    _one_line_error(ValueError, "attached_to form a cycle", thpk.build_chain_from_sdf, _sdf(cyc))


def test_mujoco_compile_errors_and_unknown_root_bodies_are_one_line() -> None:
    """MuJoCo's compiler errors span lines ('XML Error: ...\\nElement ..., line N'); an unknown
    root body was MuJoCo's KeyError."""
    ok = (
        '<mujoco><worldbody><body name="a"><joint type="hinge" axis="0 0 1"/>'
        '<geom size="0.1"/></body></worldbody></mujoco>'
    )
    _one_line_error(
        ValueError,
        r"MuJoCo cannot compile the MJCF: XML Error: invalid keyword: 'bogus'; Element 'geom'",
        thpk.build_chain_from_mjcf,
        ok.replace('size="0.1"', 'size="0.1" type="bogus"'),
    )
    for body in ("zz", 7):
        _one_line_error(
            ValueError,
            rf"body {body!r} is not in the model; bodies: \['world', 'a'\]",
            thpk.build_chain_from_mjcf,
            ok,
            body=body,
        )
