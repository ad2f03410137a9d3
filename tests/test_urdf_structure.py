"""URDF files as urdfdom reads them: the default axis, the tree structure, chains without joints,
and text in any Unicode encoding.

References: pinocchio (urdfdom's reading of the same text) and closed-form poses; every refusal
is one line naming the element.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import pytorch_kinematics as pk
import torch

import torch_hyper.pk as thpk
from tests.test_pk_loader import _one_line_error
from torch_hyper import HyperTensor

_LIMIT = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'


def _joint(name: str, parent: str, child: str, axis: str | None, kind: str = "revolute") -> str:
    ax = "" if axis is None else f'<axis xyz="{axis}"/>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="0 0 1" rpy="0.3 -0.2 0.1"/>{ax}{_LIMIT}</joint>'
    )


def _robot(*parts: str, links: str = "abc") -> str:
    return (
        '<robot name="r">'
        + "".join(f'<link name="{n}"/>' for n in links)
        + "".join(parts)
        + "</robot>"
    )


def _pinocchio_frames(urdf: str, q: dict[str, float]) -> dict[str, np.ndarray]:
    """World transform of every link by pinocchio (urdfdom's reading), joint values by name."""
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromXML(urdf)
    data = model.createData()
    cfg = np.zeros(model.nq)
    for j in range(1, model.njoints):
        v, at = q[model.names[j]], model.joints[j].idx_q
        if model.joints[j].nq == 2:  # continuous: (cos, sin)
            cfg[at : at + 2] = (math.cos(v), math.sin(v))
        else:
            cfg[at] = v
    pin.forwardKinematics(model, data, cfg)
    pin.updateFramePlacements(model, data)
    return {
        f.name: data.oMf[i].homogeneous for i, f in enumerate(model.frames) if f.type == pin.BODY
    }


@pytest.mark.parametrize("kind", ["revolute", "continuous", "prismatic"])
def test_a_moving_joint_without_axis_turns_about_x_as_urdf_says(kind: str) -> None:
    """The URDF specification's default axis is (1, 0, 0) (pk's own reader takes +z)."""
    urdf = _robot(_joint("j1", "a", "b", None, kind), _joint("j2", "b", "c", "0 1 0"))
    chain = thpk.build_chain_from_urdf(urdf)
    ref = _pinocchio_frames(urdf, {"j1": 0.7, "j2": -0.4})
    got = chain.forward_kinematics(torch.tensor([[0.7, -0.4]], dtype=torch.float64))
    for name in "bc":
        np.testing.assert_allclose(got[name].get_matrix()[0].numpy(), ref[name], atol=1e-14)
    # and by hand: the child of j1 sits at origin(j1) then turns (or slides) along x
    c, s = math.cos(0.7), math.sin(0.7)
    motion = np.eye(4)
    if kind == "prismatic":
        motion[0, 3] = 0.7
    else:
        motion[1:3, 1:3] = [[c, -s], [s, c]]
    origin = chain.find_frame("b").joint.offset.get_matrix()[0].numpy()
    np.testing.assert_allclose(got["b"].get_matrix()[0].numpy(), origin @ motion, atol=1e-15)


def test_hyper_derivatives_use_the_default_axis() -> None:
    urdf = _robot(_joint("j1", "a", "b", None), _joint("j2", "b", "c", None, "prismatic"))
    chain = thpk.build_chain_from_urdf(urdf)
    qc = torch.randn(4, 5, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    q = HyperTensor.from_coeffs(qc)
    tree = thpk.forward_kinematics(chain, q)
    lift = thpk.forward_kinematics(chain, q, method="lift")
    for name in "abc":
        torch.testing.assert_close(tree[name].coeffs, lift[name].coeffs, rtol=0, atol=1e-13)
    # order 1 against a central difference of pinocchio's poses along the direction qc[1]
    h = 1e-6
    q0, v = qc[0, 0].tolist(), qc[1, 0].tolist()

    def at(s: float) -> np.ndarray:
        return _pinocchio_frames(urdf, {"j1": q0[0] + s * v[0], "j2": q0[1] + s * v[1]})["c"]

    fd = (at(h) - at(-h)) / (2 * h)
    np.testing.assert_allclose(tree["c"].coeffs[1, 0].numpy(), fd, atol=1e-8)


@pytest.mark.parametrize(
    ("urdf", "match"),
    [
        (
            _robot(_joint("j1", "a", "b", "0 0 1"), _joint("j1", "b", "c", "0 1 0")),
            "joint 'j1' is defined twice",
        ),
        (_robot(_joint("j1", "a", "b", "0 0 1"), links="abb"), "link 'b' is defined twice"),
        (_robot(_joint("j1", "a", "b", None, "floating")), "joint 'j1' has type 'floating'"),
        (_robot(_joint("j1", "a", "b", "0 0 1", "planar")), "joint 'j1' has type 'planar'"),
        (
            _robot(_joint("j1", "a", "b", "0 0 1"), _joint("j2", "c", "d", "0 0 1"), links="abcd"),
            r"2 root links \['a', 'c'\]",
        ),
        (_robot(_joint("j1", "a", "b", "0 0 1"), links="abc"), r"2 root links \['a', 'c'\]"),
        (
            _robot(_joint("j1", "a", "b", "1 0 0"), _joint("j2", "b", "a", "1 0 0"), links="ab"),
            "cycle",
        ),
        (
            _robot(
                _joint("j0", "a", "b", "1 0 0"),
                _joint("j1", "c", "d", "1 0 0"),
                _joint("j2", "d", "c", "1 0 0"),
                links="abcd",
            ),
            r"links \['c', 'd'\] are not connected to a root link",
        ),
        (
            '<robot name="r"><link name="a"><origin xyz="1 0 0"/></link><link name="b"/>'
            + _joint("j", "a", "b", "0 0 1")
            + "</robot>",
            "link 'a' has a non-zero <origin>",
        ),
    ],
    ids=[
        "dup-joint",
        "dup-link",
        "floating",
        "planar",
        "two-trees",
        "orphan",
        "cycle",
        "cycle-apart",
        "link-origin",
    ],
)
def test_what_is_not_one_urdf_tree_is_refused_by_name(urdf: str, match: str) -> None:
    """urdfdom refuses all of these; pk's reader silently kept one tree, shared one q between
    two joints of one name, or failed inside (KeyError, recursion)."""
    _one_line_error(ValueError, match, thpk.build_chain_from_urdf, urdf)


@pytest.mark.parametrize("links", ["a", "ab"])
def test_a_chain_without_joints(links: str) -> None:
    """One link, or links held by fixed joints: every frame is constant (pinocchio loads these;
    pk's reader failed on the first, both FK routes on a chain of 0 joints)."""
    parts = [_joint("f", "a", "b", None, "fixed")] if links == "ab" else []
    urdf = _robot(*parts, links=links)
    chain = thpk.build_chain_from_urdf(urdf)
    assert chain.n_joints == 0
    ref = _pinocchio_frames(urdf, {})
    for batch in [(3,), (), (2, 2)]:
        q = HyperTensor.from_coeffs(torch.zeros((5, *batch, 0), dtype=torch.float64))
        for method in ("tree", "lift"):
            out = thpk.forward_kinematics(chain, q, method=method)
            assert sorted(out) == list(links)
            for name, t in out.items():
                assert t.shape == (*batch, 4, 4)
                want = torch.as_tensor(ref[name]).expand(*batch, 4, 4)
                torch.testing.assert_close(t.coeffs[0], want, rtol=0, atol=1e-15)
                assert not t.coeffs[1:].any()


_DECLARED = '<?xml version="1.0" encoding="{enc}"?>\n' + _robot(
    _joint("j1", "a", "b", "0 0 1"), _joint("j2", "b", "c", "0 1 0")
)


@pytest.mark.parametrize(
    "codec", ["utf-8-sig", "utf-16", "utf-16-le-bom", "utf-16-be-bom", "utf-32"]
)
def test_urdf_in_any_unicode_encoding_with_its_byte_order_mark(codec: str, tmp_path) -> None:  # noqa: ANN001
    text = _DECLARED.format(enc=codec.split("-bom")[0].replace("-sig", "").upper())
    if codec.endswith("-bom"):
        base = codec[: -len("-bom")]
        bom = b"\xff\xfe" if base.endswith("le") else b"\xfe\xff"
        raw = bom + text.encode(base)
    else:
        raw = text.encode(codec)
    path = tmp_path / "r.urdf"
    path.write_bytes(raw)
    for data in (raw, path, str(path)):
        chain = thpk.build_chain_from_urdf(data)
        assert chain.get_joint_parameter_names() == ["j1", "j2"]


def test_an_unknown_declared_encoding_is_named() -> None:
    raw = _DECLARED.format(enc="no-such-codec").encode("ascii")
    _one_line_error(ValueError, "unknown encoding 'no-such-codec'", thpk.build_chain_from_urdf, raw)


def test_elements_pk_refuses_but_kinematics_ignores() -> None:
    """pr2's old-style ``<transmission>`` and icub's ``<texture>`` without a file: pk's parser
    refuses both files; the kinematics are those of the file without them (pinocchio)."""
    extras = (
        '<material name="metal"><texture/></material>'
        '<transmission name="t"><actuator name="m"/><joint name="j1"/></transmission>'
        "<gazebo><plugin/></gazebo>"
    )
    urdf = _robot(_joint("j1", "a", "b", "0 0 1"), _joint("j2", "b", "c", "0 1 0"), extras)
    with pytest.raises(Exception, match="ParseError|Required"):
        pk.build_chain_from_urdf(urdf)
    chain = thpk.build_chain_from_urdf(urdf)
    ref = _pinocchio_frames(urdf, {"j1": 0.3, "j2": -1.1})
    got = chain.forward_kinematics(torch.tensor([[0.3, -1.1]], dtype=torch.float64))
    for name in "abc":
        np.testing.assert_allclose(got[name].get_matrix()[0].numpy(), ref[name], atol=1e-15)
    # a refused kinematic element is still refused, with pk's message
    bad = _robot(_joint("j1", "a", "b", "0 0 1"), extras).replace('type="revolute"', "")
    with pytest.raises(Exception, match="j1|type"):
        thpk.build_chain_from_urdf(bad)
