"""Shared pieces of the exact loaders: reading XML input, float64 geometry, dtype checks."""

from __future__ import annotations

import codecs
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import torch
from pytorch_kinematics.transforms import Transform3d

__all__ = [
    "check_dtype",
    "element_tree",
    "matrix_to_transform",
    "quat_pos_matrix",
    "read_xml",
    "rpy_xyz_matrix",
    "unit_axis",
]

_DECL = re.compile(r"^\s*<\?xml[^>]*\?>", re.S)
_ENC = re.compile(rb"""^\s*<\?xml[^>]*encoding\s*=\s*["']([A-Za-z0-9._-]+)["']""")


#: byte-order marks, longest first (UTF-32's LE mark starts with UTF-16's)
_BOMS = (
    (codecs.BOM_UTF32_LE, "utf-32"),
    (codecs.BOM_UTF32_BE, "utf-32"),
    (codecs.BOM_UTF8, "utf-8-sig"),
    (codecs.BOM_UTF16_LE, "utf-16"),
    (codecs.BOM_UTF16_BE, "utf-16"),
)


def _decode(raw: bytes) -> str:
    """XML bytes as text: by the byte-order mark, else the declared encoding, else UTF-8."""
    for bom, codec in _BOMS:
        if raw.startswith(bom):
            return raw.decode(codec)
    enc = _ENC.match(raw[:400])
    name = enc.group(1).decode("ascii") if enc else "utf-8"
    try:
        return raw.decode(name)
    except LookupError:
        raise ValueError(f"unknown encoding {name!r} in the XML declaration") from None


def read_xml(data: object, kind: str) -> tuple[str, Path | None]:
    """The XML text of ``data`` without its declaration, and the file it came from.

    Args:
        data: XML text (str), encoded XML (bytes, honouring the declared encoding), or a path
            (str not starting with ``<``, or ``os.PathLike``).
        kind: "URDF", "MJCF" or "SDF", for messages.

    Returns:
        ``(text, path)``: text with any ``<?xml ...?>`` declaration removed (lxml refuses a
        declaration with an encoding in a str), path None for in-memory data.

    Raises:
        TypeError: ``data`` is none of these.
        ValueError: a str that is neither XML nor an existing file.
    """
    path: Path | None = None
    if isinstance(data, os.PathLike):
        path = Path(data)
    elif isinstance(data, (bytes, bytearray)):
        text = _decode(bytes(data))
    elif isinstance(data, str):
        if data.lstrip("\ufeff \t\r\n").startswith("<"):
            text = data.lstrip("\ufeff")
        else:
            path = Path(data)
            if not path.is_file():
                raise ValueError(
                    f"{kind} data is neither XML text (it does not start with '<') nor an "
                    f"existing file: {data[:80]!r}"
                )
    else:
        raise TypeError(
            f"{kind} data must be XML text (str), bytes or a path, got {type(data).__name__}"
        )
    if path is not None:
        text = _decode(path.read_bytes())
    return _DECL.sub("", text, count=1), path


#: what may precede the root element: whitespace, comments, processing instructions, DOCTYPE
_PROLOG = re.compile(r"\s*(?:<!--.*?-->|<\?.*?\?>|<!DOCTYPE[^>]*>)?", re.S)
_START_TAG = re.compile(r"<([^\s/>!?]+)[^>]*>", re.S)
_USED_PREFIX = re.compile(
    r"</?([A-Za-z_][\w.-]*):[A-Za-z_]|\s([A-Za-z_][\w.-]*):[A-Za-z_][\w.-]*\s*="
)
_DECLARED = re.compile(r"\sxmlns:([A-Za-z_][\w.-]*)\s*=")


def _declare_prefixes(text: str) -> str:
    """``text`` with each namespace prefix it uses but never declares on its root element
    declared there (as ``urn:undeclared:<prefix>``).

    urdfdom (TinyXML) reads names with a colon as plain names, so real URDFs use
    ``<sensor:camera>`` inside ``<gazebo>`` without declaring ``sensor`` (fetch.urdf): not
    namespace-well-formed for lxml and ElementTree. Declaring the prefix changes no element
    that a kinematics reader looks at.
    """
    pos = 0
    while True:
        m = _PROLOG.match(text, pos)
        if m is None or m.end() == pos:
            break
        pos = m.end()
    tag = _START_TAG.match(text, pos)
    if tag is None:
        return text
    declared = set(_DECLARED.findall(tag.group(0))) | {"xml", "xmlns"}
    used = {a or b for a, b in _USED_PREFIX.findall(text)} - declared
    if not used:
        return text
    name_end = pos + 1 + len(tag.group(1))
    decl = "".join(f' xmlns:{p}="urn:undeclared:{p}"' for p in sorted(used))
    return text[:name_end] + decl + text[name_end:]


def element_tree(text: str, kind: str) -> tuple[ET.Element, str]:
    """The parsed root element of XML ``text`` and the text that parsed.

    Undeclared namespace prefixes (which urdfdom's TinyXML accepts) are declared on the root
    element first (see :func:`_declare_prefixes`); the text returned is then that text.

    Raises:
        ValueError: the text is not well-formed XML, in one line with the position.
    """
    try:
        return ET.fromstring(text), text
    except ET.ParseError as err:
        first = err
    declared = _declare_prefixes(text)
    if declared != text:
        try:
            return ET.fromstring(declared), declared
        except ET.ParseError as err:
            first = err
    raise ValueError(f"{kind} is not well-formed XML: {first}") from None


def check_dtype(dtype: torch.dtype) -> None:
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise TypeError(f"dtype must be a floating-point torch.dtype, got {dtype!r}")


def matrix_to_transform(rows: Sequence[Sequence[float]], dtype: torch.dtype) -> Transform3d:
    """A (1, 4, 4) Transform3d from a 4x4 nested list of Python (float64) numbers."""
    return Transform3d(matrix=torch.tensor([rows], dtype=dtype))


def rpy_xyz_matrix(rpy: Sequence[float], xyz: Sequence[float]) -> list[list[float]]:
    """Homogeneous matrix of a URDF/SDF pose in float64: R = Rz(yaw) Ry(pitch) Rx(roll).

    ``rpy`` are fixed-axis roll, pitch, yaw (URDF; SDFormat's ``euler_rpy`` is the same).
    """
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr, float(xyz[0])],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr, float(xyz[1])],
        [-sp, cp * sr, cp * cr, float(xyz[2])],
        [0.0, 0.0, 0.0, 1.0],
    ]


def quat_pos_matrix(quat: Sequence[float], pos: Sequence[float]) -> list[list[float]]:
    """Homogeneous matrix of a (w, x, y, z) quaternion and a position, in float64.

    Divides by |q|^2 so that a quaternion that is unit only to rounding still gives a rotation
    that is orthonormal to rounding.
    """
    w, x, y, z = (float(v) for v in quat)
    n = w * w + x * x + y * y + z * z
    if n == 0.0:
        raise ValueError("zero quaternion in the model")
    s = 2.0 / n
    return [
        [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y), float(pos[0])],
        [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x), float(pos[1])],
        [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y), float(pos[2])],
        [0.0, 0.0, 0.0, 1.0],
    ]


def unit_axis(
    axis: Sequence[float] | None, dtype: torch.dtype, what: str = "joint"
) -> torch.Tensor:
    """Joint axis normalised in float64, then rounded once to dtype (pk normalises in float32).

    Args:
        axis: the axis; None for pk's default +z.
        dtype: dtype of the result.
        what: the element, for the error message (e.g. ``"joint 'j1'"``).

    Raises:
        ValueError: a zero or non-finite axis on a moving joint.
    """
    a = [0.0, 0.0, 1.0] if axis is None else [float(v) for v in axis]
    n = math.sqrt(sum(v * v for v in a))
    if n == 0.0 or not math.isfinite(n):
        raise ValueError(f"{what} is a moving joint with a zero-length axis {a}")
    return torch.tensor([v / n for v in a], dtype=dtype)
