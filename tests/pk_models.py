"""Robot descriptions and independent references for the pytorch-kinematics tests.

Nothing here uses torch_hyper: the models are generated text, the references are numpy/scipy
transforms, MuJoCo's own kinematics, closed-form Taylor coefficients of the trajectories, and
nested ``torch.func.jvp`` through pk's real-valued FK.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from torch import Tensor

from torch_hyper.robots._generate import branched_tree_urdf as branched_tree_urdf
from torch_hyper.robots._generate import random_tree_urdf as random_tree_urdf

# --------------------------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------------------------


MJCF_MODEL = """
<mujoco model="bridge_test">
  <compiler angle="radian"/>
  <worldbody>
    <body name="b1" pos="0.1 -0.2 0.3" euler="0.3 -0.7 1.1">
      <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
      <joint name="h1" type="hinge" axis="0.3 -1.2 0.5"/>
      <site name="s1" pos="0.05 0.1 -0.2" quat="0.9 0.1 -0.3 0.2"/>
      <body name="b2" pos="0.4 0.1 -0.1" quat="0.7 0.2 -0.5 0.4">
        <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
        <joint name="sl2" type="slide" axis="1 2 -0.5"/>
        <body name="b3" pos="-0.2 0.3 0.25" axisangle="1 1 0 0.8">
          <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
          <joint name="h3" type="hinge" axis="0 0.4 1" range="-1 1" limited="true"/>
          <site name="tip" pos="0.1 0 0.3" euler="0.2 0.1 -0.4"/>
        </body>
      </body>
      <body name="b4" pos="0 0.3 0.2" xyaxes="0 1 0 -1 0 0.3">
        <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
        <joint name="h4" type="hinge" axis="1 0 0.2"/>
        <body name="b5" pos="0.2 0.2 0">
          <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


_SDF_INERTIAL = (
    "<inertial><mass>1</mass><inertia><ixx>1</ixx><ixy>0</ixy><ixz>0</ixz><iyy>1</iyy>"
    "<iyz>0</iyz><izz>1</izz></inertia></inertial>"
)

SDF_MODEL = f"""<?xml version="1.0"?>
<sdf version="1.6"><model name="sdf_tree">
  <link name="base"><pose>0 0 0 0 0 0</pose>{_SDF_INERTIAL}</link>
  <link name="l1"><pose>0.1 0.2 0.3 0.3 -0.2 0.5</pose>{_SDF_INERTIAL}</link>
  <link name="l2"><pose>0.4 0.1 0.5 -0.4 0.6 0.1</pose>{_SDF_INERTIAL}</link>
  <link name="l3"><pose>0.2 0.6 0.2 0.2 0.1 -0.3</pose>{_SDF_INERTIAL}</link>
  <link name="l4"><pose>0.3 0.7 0.1 0.5 0.2 -0.1</pose>{_SDF_INERTIAL}</link>
  <joint name="j1" type="revolute"><parent>base</parent><child>l1</child>
    <axis><xyz>0 0.6 0.8</xyz></axis></joint>
  <joint name="j2" type="prismatic"><parent>l1</parent><child>l2</child>
    <axis><xyz>1 0 0</xyz></axis></joint>
  <joint name="j3" type="revolute"><parent>l1</parent><child>l3</child>
    <axis><xyz>0 1 0</xyz></axis></joint>
  <joint name="j4" type="revolute"><parent>l3</parent><child>l4</child>
    <axis><xyz>0.48 0.6 0.64</xyz></axis></joint>
</model></sdf>"""


# --------------------------------------------------------------------------------------------
# Independent geometry references
# --------------------------------------------------------------------------------------------


def _origin_np(xyz: list[float], rpy: list[float]) -> np.ndarray:
    t = np.eye(4)
    # URDF rpy: fixed axes x, y, z, i.e. R = Rz(yaw) Ry(pitch) Rx(roll) = scipy's extrinsic "xyz"
    t[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    t[:3, 3] = xyz
    return t


def urdf_reference_fk(urdf: str, q: dict[str, float]) -> dict[str, np.ndarray]:
    """World transform of every link by numpy/scipy, from the XML text (not pk's parser).

    Args:
        urdf: URDF text.
        q: joint name -> value (missing moving joints count as 0).

    Returns:
        link name -> (4, 4) float64 world transform.
    """
    root = ET.fromstring(urdf)
    joints = root.findall("joint")
    children = {j.find("child").get("link") for j in joints}
    base = next(
        link.get("name") for link in root.findall("link") if link.get("name") not in children
    )
    out = {base: np.eye(4)}
    pending = list(joints)
    while pending:
        for j in list(pending):
            parent = j.find("parent").get("link")
            if parent not in out:
                continue
            pending.remove(j)
            o = j.find("origin")
            xyz = [float(v) for v in o.get("xyz", "0 0 0").split()] if o is not None else [0.0] * 3
            rpy = [float(v) for v in o.get("rpy", "0 0 0").split()] if o is not None else [0.0] * 3
            t = out[parent] @ _origin_np(xyz, rpy)
            kind = j.get("type")
            if kind != "fixed":
                a = j.find("axis")
                axis = np.array([float(v) for v in a.get("xyz").split()])
                axis = axis / np.linalg.norm(axis)
                m = np.eye(4)
                val = q.get(j.get("name"), 0.0)
                if kind == "prismatic":
                    m[:3, 3] = axis * val
                else:
                    m[:3, :3] = Rotation.from_rotvec(axis * val).as_matrix()
                t = t @ m
            out[j.find("child").get("link")] = t
    return out


def mujoco_reference_fk(mjcf: str, qpos: np.ndarray) -> dict[str, np.ndarray]:
    """World transform of every body and site by MuJoCo's own ``mj_kinematics`` (float64)."""
    import mujoco

    m = mujoco.MjModel.from_xml_string(mjcf)
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    out = {}
    for i in range(m.nbody):
        t = np.eye(4)
        t[:3, :3] = d.xmat[i].reshape(3, 3)
        t[:3, 3] = d.xpos[i]
        out[m.body(i).name] = t
    for i in range(m.nsite):
        t = np.eye(4)
        t[:3, :3] = d.site_xmat[i].reshape(3, 3)
        t[:3, 3] = d.site_xpos[i]
        out[m.site(i).name] = t
    return out


# --------------------------------------------------------------------------------------------
# Trajectories with closed-form Taylor coefficients
# --------------------------------------------------------------------------------------------


class Trajectory:
    """q(t) = sum_m theta_m t^m + amp * sin(omega t + phase), per joint.

    Args:
        theta: (D+1, n) polynomial coefficients (may require grad).
        amp, omega, phase: (n,) sinusoid parameters (amp may require grad).
    """

    def __init__(self, theta: Tensor, amp: Tensor, omega: Tensor, phase: Tensor) -> None:
        self.theta, self.amp, self.omega, self.phase = theta, amp, omega, phase

    @staticmethod
    def random(n: int, seed: int, degree: int = 5, requires_grad: bool = False) -> Trajectory:
        g = torch.Generator().manual_seed(seed)

        def r(*s: int, scale: float = 1.0) -> Tensor:
            return scale * (2 * torch.rand(*s, generator=g, dtype=torch.float64) - 1)

        theta = r(degree + 1, n, scale=0.8)
        amp = r(n, scale=0.5)
        if requires_grad:
            theta.requires_grad_(True)
            amp.requires_grad_(True)
        return Trajectory(theta, amp, 1.0 + r(n).abs(), r(n, scale=math.pi))

    def __call__(self, t: Tensor) -> Tensor:
        """(B,) times -> (B, n) joint values."""
        powers = t.unsqueeze(-1) ** torch.arange(self.theta.shape[0], dtype=t.dtype)
        return powers @ self.theta + self.amp * torch.sin(self.omega * t.unsqueeze(-1) + self.phase)

    def coeffs(self, t: Tensor, order: int) -> Tensor:
        """(K+1, B, n) normalised Taylor coefficients q^(j)(t) / j!, in closed form."""
        deg = self.theta.shape[0] - 1
        out = []
        for j in range(order + 1):
            c = torch.zeros(t.shape + (self.theta.shape[1],), dtype=t.dtype)
            for m in range(j, deg + 1):
                c = c + math.comb(m, j) * t.unsqueeze(-1) ** (m - j) * self.theta[m]
            # d^j/dt^j sin(w t + p) = w^j sin(w t + p + j pi/2)
            s = torch.sin(self.omega * t.unsqueeze(-1) + self.phase + j * math.pi / 2)
            out.append(c + self.amp * self.omega**j * s / math.factorial(j))
        return torch.stack(out)


def named_chain(name: str):  # -> pytorch_kinematics.Chain
    """A test robot by name: ``iiwa7``, ``random0``-``random9``, ``branched``, ``mjcf``,
    ``sdf`` or ``humanoid``, loaded by the exact loaders."""
    import torch_hyper.pk as thpk
    from torch_hyper.robots import iiwa7

    if name == "iiwa7":
        return iiwa7().chain
    if name.startswith("random"):
        return thpk.build_chain_from_urdf(random_tree_urdf(int(name[-1])))
    if name == "branched":
        return thpk.build_chain_from_urdf(branched_tree_urdf(0))
    if name == "mjcf":
        return thpk.build_chain_from_mjcf(MJCF_MODEL)
    if name == "sdf":
        return thpk.build_chain_from_sdf(SDF_MODEL)
    if name == "humanoid":
        return thpk.build_chain_from_mjcf("tests/data/humanoid/humanoid.xml")
    raise KeyError(name)
