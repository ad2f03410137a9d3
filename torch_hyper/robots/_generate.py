"""Generated robot descriptions: URDF trees with random geometry, for tests and benchmarks of
the kernels and loaders (the same seed gives the same text)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["branched_tree_urdf", "random_tree_urdf", "serial_chain_urdf"]


def _fmt(v: np.ndarray) -> str:
    return " ".join(f"{x:.17g}" for x in v)


def branched_tree_urdf(seed: int = 0, arms: int = 4, depth: int = 6) -> str:
    """A tree of ``1 + arms * (depth + 1)`` links (29 for the defaults) with random geometry.

    A base with ``arms`` branches; each branch a chain of ``depth`` moving joints (revolute,
    continuous and prismatic in turn) ending in a fixed tool frame, and a second branch point
    half-way along the first arm. For the benchmark and the kernel tests.
    """
    rng = np.random.default_rng(seed)
    kinds = ["revolute", "continuous", "prismatic"]
    edges: list[tuple[str, str, str]] = []
    for a in range(arms):
        parent = "base" if a != arms - 1 else f"a0_l{depth // 2}"
        for k in range(depth):
            child = f"a{a}_l{k + 1}"
            edges.append((child, parent, kinds[(a + k) % 3]))
            parent = child
        edges.append((f"a{a}_tool", parent, "fixed"))
    return _urdf(
        f"branched_{seed}", ["base"] + [c for c, _, _ in edges], _random_joints(edges, rng)
    )


def _random_joints(edges: list[tuple[str, str, str]], rng: np.random.Generator) -> list[tuple]:
    """(child, parent, type) edges -> :func:`_urdf` joints with random origins and axes."""
    joints = []
    for i, (child, parent, kind) in enumerate(edges):
        xyz, rpy = rng.uniform(-0.3, 0.3, 3), rng.uniform(-math.pi, math.pi, 3)
        axis = rng.normal(size=3) if kind != "fixed" else None
        joints.append((f"j{i}_{child}", kind, parent, child, xyz, rpy, axis))
    return joints


def serial_chain_urdf(joints: int, seed: int = 0) -> str:
    """A serial chain of ``joints`` moving joints with random geometry, then a fixed tool frame.

    The joints are revolute, continuous and prismatic in turn, as in each arm of
    :func:`branched_tree_urdf`: the benchmark's serial chain of as many joints as a tree.
    """
    if joints < 1:
        raise ValueError(f"a serial chain needs at least one joint, got {joints}")
    rng = np.random.default_rng(seed)
    kinds = ["revolute", "continuous", "prismatic"]
    edges = [(f"l{k + 1}", f"l{k}" if k else "base", kinds[k % 3]) for k in range(joints)]
    edges.append(("tool", f"l{joints}", "fixed"))
    links = ["base"] + [c for c, _, _ in edges]
    return _urdf(f"serial_{joints}_{seed}", links, _random_joints(edges, rng))


#: (child, parent, joint type) of :func:`random_tree_urdf`: a branch at link_1, fixed joints
#: inside and at a tip
_TREE = [
    ("link_1", "base", "revolute"),
    ("link_2", "link_1", "continuous"),
    ("link_3", "link_2", "fixed"),
    ("link_4", "link_3", "prismatic"),
    ("tool_a", "link_4", "fixed"),
    ("link_5", "link_1", "revolute"),
    ("link_6", "link_5", "prismatic"),
    ("link_7", "link_6", "revolute"),
    ("tool_b", "link_7", "fixed"),
]


def random_tree_urdf(seed: int = 0) -> str:
    """A URDF tree with random origins (xyz, rpy), random non-unit axes, all joint kinds.

    Revolute, continuous, prismatic and fixed joints, a branch at ``link_1``; every number is
    written with 17 significant digits, so the parsed float64 values are the generator's.
    """
    rng = np.random.default_rng(seed)
    joints = []
    for i, (child, parent, kind) in enumerate(_TREE):
        xyz = rng.uniform(-0.5, 0.5, 3)
        rpy = rng.uniform(-math.pi, math.pi, 3)
        axis = rng.normal(size=3) * rng.uniform(0.3, 2.0)
        joints.append(
            (f"j{i}_{kind}", kind, parent, child, xyz, rpy, None if kind == "fixed" else axis)
        )
    return _urdf("random_tree", ["base"] + [c for c, _, _ in _TREE], joints)


def _urdf(name: str, links: list[str], joints: list[tuple]) -> str:
    """URDF text: (joint name, type, parent, child, xyz, rpy, axis or None) per joint."""
    out = [f'<robot name="{name}">'] + [f'  <link name="{n}"/>' for n in links]
    for jname, kind, parent, child, xyz, rpy, axis in joints:
        out.append(f'  <joint name="{jname}" type="{kind}">')
        out.append(f'    <parent link="{parent}"/><child link="{child}"/>')
        out.append(f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>')
        if axis is not None:
            out.append(f'    <axis xyz="{_fmt(axis)}"/>')
        if kind in ("revolute", "prismatic"):
            out.append('    <limit lower="-2" upper="2" effort="10" velocity="3"/>')
        out.append("  </joint>")
    out.append("</robot>")
    return "\n".join(out)
