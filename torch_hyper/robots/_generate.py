"""Generated robot descriptions: a branched URDF tree with random geometry, for tests and
benchmarks of the frame-tree kernel (the same seed gives the same text)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["branched_tree_urdf"]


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
    links = ["base"] + [c for c, _, _ in edges]
    out = [f'<robot name="branched_{seed}">'] + [f'  <link name="{n}"/>' for n in links]
    for i, (child, parent, kind) in enumerate(edges):
        xyz, rpy = rng.uniform(-0.3, 0.3, 3), rng.uniform(-math.pi, math.pi, 3)
        out.append(f'  <joint name="j{i}_{child}" type="{kind}">')
        out.append(f'    <parent link="{parent}"/><child link="{child}"/>')
        out.append(f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>')
        if kind != "fixed":
            out.append(f'    <axis xyz="{_fmt(rng.normal(size=3))}"/>')
        if kind in ("revolute", "prismatic"):
            out.append('    <limit lower="-2" upper="2" effort="10" velocity="3"/>')
        out.append("  </joint>")
    out.append("</robot>")
    return "\n".join(out)
