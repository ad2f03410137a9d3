"""URDF checks that pytorch-kinematics' reader does not make."""

from __future__ import annotations

import xml.etree.ElementTree as ET

__all__ = ["check_urdf_tree"]


def check_urdf_tree(text: str) -> None:
    """Refuse a URDF whose links do not form a tree (a link that is the child of two joints).

    pk's reader keeps one of the parents silently, so the chain's geometry would then differ
    from the file's (by 0.7 m in the case that found this).

    Args:
        text: the URDF XML.

    Raises:
        ValueError: one line naming the link and its parent joints, or a malformed XML document.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"not a well-formed URDF (XML: {exc})") from None
    parents: dict[str, list[str]] = {}
    for joint in root.iter("joint"):
        child = joint.find("child")
        if child is None or child.get("link") is None:
            continue
        parents.setdefault(str(child.get("link")), []).append(str(joint.get("name")))
    for link, joints in parents.items():
        if len(joints) > 1:
            names = ", ".join(map(repr, joints))
            raise ValueError(
                f"link {link!r} is the child of {len(joints)} joints ({names}): a URDF must be "
                "a tree, every link with at most one parent joint"
            )
