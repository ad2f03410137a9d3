"""Real MuJoCo Menagerie models through ``build_chain_from_mjcf``, against ``mj_kinematics``.

The models in ``tests/data/menagerie/<model>/`` are the Menagerie's XML files, unchanged, without
their mesh and texture files (see each directory's README for the source commit). The loader
compiles them without those files (with a warning); the reference is MuJoCo's own compile of
the same XML with every mesh and texture file it names replaced by a small dummy file written
next to a copy of it, so the reference never goes through the loader's asset handling.

Order 0: every body and site frame against ``data.xpos``/``xmat`` and
``site_xpos``/``site_xmat`` at random joint values within the joint ranges. Orders 1-2: against
fourth-order central differences of MuJoCo's poses along a quadratic joint trajectory.
Floating bases (a free joint) are loaded with ``body=<base>``, and compared with MuJoCo's poses
expressed in the base frame. Before the loader compiled without asset files, every model here
failed to load ("Error opening file"), and a free-joint base could not be a root body.
"""

from __future__ import annotations

import math
import shutil
import struct
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

import torch_hyper.pk as thpk
from tests._refs import central_difference_errors
from tests.test_pk_loader import _one_line_error
from torch_hyper import HyperTensor

mujoco = pytest.importorskip("mujoco")

DATA = Path(__file__).parent / "data" / "menagerie"

#: id -> (file, loader keywords)
MODELS = {
    "panda": ("franka_emika_panda/panda.xml", {}),  # arm + hand, a joint equality
    "go2": ("unitree_go2/go2.xml", {"body": "base"}),  # quadruped, unnamed freejoint
    "h1": ("unitree_h1/h1.xml", {"body": "pelvis"}),  # humanoid, floating base
    "2f85": ("robotiq_2f85/2f85.xml", {}),  # closed loops (connect), joint pos, springref
    "shadow_hand": ("shadow_hand/right_hand.xml", {}),  # 24 joints, tendons
    "tidybot": ("stanford_tidybot/tidybot.xml", {}),  # mobile manipulator, 3 joints on one body
    # three joints on one body, springref, tendons; a site named like its body (sites=False)
    "fruitfly": ("flybody/fruitfly.xml", {"body": "thorax", "sites": False}),
}


# --------------------------------------------------------------------------------------------
# The reference: MuJoCo's compile of the real XML with dummy asset files
# --------------------------------------------------------------------------------------------


def _stl(a: float) -> bytes:
    v = [(0, 0, 0), (a, 0, 0), (0, a, 0), (0, 0, a)]
    out = b"\0" * 80 + struct.pack("<I", 4)
    for f in [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]:
        out += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *v[i]) for i in f)
        out += b"\0\0"
    return out


def _obj(a: float) -> bytes:
    return (
        f"v 0 0 0\nv {a} 0 0\nv 0 {a} 0\nv 0 0 {a}\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n".encode()
    )


def _png() -> bytes:
    def chunk(t: bytes, d: bytes) -> bytes:
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))

    ihdr = struct.pack(">IIBBBBB", 2, 2, 8, 2, 0, 0, 0)
    raw = zlib.compress((b"\0" + b"\x80" * 6) * 2)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", raw) + chunk(b"IEND", b"")


def _reference(path: Path, tmp: Path):  # noqa: ANN202
    """MuJoCo's model of ``path`` with dummy mesh/texture files (a small tetrahedron)."""
    dst = tmp / path.parent.name
    shutil.copytree(path.parent, dst)
    spec = mujoco.MjSpec.from_file(str(path))
    err: Exception | None = None
    for a in (0.01, 0.1, 1.0):  # tiny meshes at low density give MuJoCo degenerate inertias
        for me in spec.meshes:
            p = dst / spec.meshdir / me.file
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(_obj(a) if me.file.lower().endswith(".obj") else _stl(a))
        for t in spec.textures:
            for f in [t.file, *t.cubefiles]:
                if f:
                    (dst / spec.texturedir / f).parent.mkdir(parents=True, exist_ok=True)
                    (dst / spec.texturedir / f).write_bytes(_png())
        try:
            return mujoco.MjModel.from_xml_path(str(dst / path.name))
        except ValueError as e:
            err = e
    raise AssertionError(f"reference compile failed: {err}")


def _load(name: str):  # noqa: ANN202
    file, kw = MODELS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return thpk.build_chain_from_mjcf(DATA / file, **kw)


class _Mujoco:
    """MuJoCo's poses of the frames of a chain rooted at ``body`` (the world if None)."""

    def __init__(self, m, body: str | None, sites: bool) -> None:  # noqa: ANN001
        self.m, self.d = m, mujoco.MjData(m)
        self.root = 0 if body is None else int(m.body(body).id)

        def below(b: int) -> bool:
            while b not in (0, self.root):
                b = int(m.body_parentid[b])
            return b == self.root

        hinge_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        self.joints = [
            j
            for j in range(m.njnt)
            if int(m.jnt_type[j]) in hinge_slide and below(int(m.jnt_bodyid[j]))
        ]
        self.bodies = [b for b in range(1, m.nbody) if b != self.root and below(b)]
        self.sites = [s for s in range(m.nsite) if sites and below(int(m.site_bodyid[s]))]

    def random_q(self, rng: np.random.Generator) -> np.ndarray:
        m, out = self.m, []
        for j in self.joints:
            if m.jnt_limited[j]:
                lo, hi = m.jnt_range[j]
            elif int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE):
                lo, hi = -math.pi, math.pi
            else:
                lo, hi = -0.5, 0.5
            out.append(rng.uniform(lo, hi))
        return np.array(out)

    def poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        m, d = self.m, self.d
        d.qpos[:] = m.qpos0
        d.qpos[[int(m.jnt_qposadr[j]) for j in self.joints]] = q
        mujoco.mj_kinematics(m, d)
        rot0, pos0 = d.xmat[self.root].reshape(3, 3), d.xpos[self.root]

        def rel(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
            t = np.eye(4)
            t[:3, :3], t[:3, 3] = rot0.T @ rot.reshape(3, 3), rot0.T @ (pos - pos0)
            return t

        out = {m.body(b).name or f"body{b}": rel(d.xmat[b], d.xpos[b]) for b in self.bodies}
        for s in self.sites:
            out[m.site(s).name or f"site{s}"] = rel(d.site_xmat[s], d.site_xpos[s])
        return out


def _setup(name: str, tmp_path: Path):  # noqa: ANN202
    file, kw = MODELS[name]
    chain = _load(name)
    ref = _Mujoco(_reference(DATA / file, tmp_path), kw.get("body"), kw.get("sites", True))
    names = chain.get_joint_parameter_names()
    assert len(names) == len(ref.joints)
    for j, n in zip(ref.joints, names):  # the chain's q is MuJoCo's qpos, in order
        assert ref.m.joint(j).name in ("", n)
    assert ref.m.nbody > 1 and len(ref.joints) > 0
    return chain, ref


@pytest.mark.parametrize("name", list(MODELS))
def test_menagerie_frames_match_mj_kinematics(name: str, tmp_path: Path) -> None:
    chain, ref = _setup(name, tmp_path)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(3):
        q = ref.random_q(rng)
        want = ref.poses(q)
        got = thpk.forward_kinematics(
            chain, HyperTensor.from_coeffs(torch.tensor(np.stack([q, q])))
        )
        for frame, pose in want.items():
            worst = max(worst, float(np.abs(got[frame].primal.numpy() - pose).max()))
    assert worst < 1e-13, worst


@pytest.mark.parametrize("name", list(MODELS))
def test_menagerie_derivatives_match_mujoco_differences(name: str, tmp_path: Path) -> None:
    chain, ref = _setup(name, tmp_path)
    rng = np.random.default_rng(1)
    q0, v, a = ref.random_q(rng), rng.normal(size=len(ref.joints)), rng.normal(size=len(ref.joints))
    got = thpk.forward_kinematics(
        chain, HyperTensor.from_coeffs(torch.tensor(np.stack([q0, v, a / 2])))
    )
    e1, e2 = central_difference_errors(got, lambda t: ref.poses(q0 + v * t + a * t * t / 2))
    # the differences' own error (h^4 truncation, rounding / h^2) is ~1e-10 and ~1e-9
    assert e1 < 1e-8 and e2 < 5e-8, (e1, e2)


# --------------------------------------------------------------------------------------------
# What the loader says about a real file
# --------------------------------------------------------------------------------------------


def test_missing_mesh_files_warn_once_in_one_line() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        chain = thpk.build_chain_from_mjcf(DATA / "shadow_hand" / "right_hand.xml")
    msgs = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    assert len(msgs) == 1 and "\n" not in msgs[0], msgs
    assert "Error opening file 'assets/forearm_0.obj'" in msgs[0]
    assert "compiled without mesh" in msgs[0]
    assert chain.n_joints == 24


def test_equality_constraints_are_named_in_a_warning() -> None:
    with pytest.warns(UserWarning, match=r"joint of 'finger_joint1' and 'finger_joint2'"):
        thpk.build_chain_from_mjcf(DATA / "franka_emika_panda" / "panda.xml")
    with pytest.warns(UserWarning, match=r"connect of 'right_follower' and 'right_coupler'"):
        thpk.build_chain_from_mjcf(DATA / "robotiq_2f85" / "2f85.xml")


def test_real_refusals_name_the_element_in_one_line() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        # an unnamed <freejoint/> is named by its place (not by a name the file does not
        # have); the message says what to pass
        _one_line_error(
            ValueError,
            r"^the unnamed joint 0 of body 'base' is a free joint .*pass body='base'",
            thpk.build_chain_from_mjcf,
            DATA / "unitree_go2" / "go2.xml",
        )
        # Cassie's achilles rods are ball joints closing loops: refused below the floating base
        _one_line_error(
            ValueError,
            "joint 'left-achilles-rod' of body 'left-achilles-rod' is a ball joint",
            thpk.build_chain_from_mjcf,
            DATA / "agility_cassie" / "cassie.xml",
            body="cassie-pelvis",
        )
        # MuJoCo keeps site and body names apart, a pk chain does not
        _one_line_error(
            ValueError,
            "frame name 'head' is used by body .* and by site .*, or pass sites=False",
            thpk.build_chain_from_mjcf,
            DATA / "flybody" / "fruitfly.xml",
            body="thorax",
        )
        # a root body with hinge joints stays refused
        _one_line_error(
            ValueError,
            "root body 'FL_hip' has hinge, slide or ball joints",
            thpk.build_chain_from_mjcf,
            DATA / "unitree_go2" / "go2.xml",
            body="FL_hip",
        )


def test_floating_base_root_is_the_identity() -> None:
    chain = _load("go2")
    q = torch.zeros(1, chain.n_joints, dtype=torch.float64)
    base = chain.forward_kinematics(q)["base"].get_matrix()[0]
    assert torch.equal(base, torch.eye(4, dtype=torch.float64))
