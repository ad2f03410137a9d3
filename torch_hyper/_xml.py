"""Reading XML robot descriptions as text: encodings, declarations, undeclared prefixes.

Shared by the kinematics loaders (:mod:`torch_hyper.pk`) and the dynamics URDF parser
(:mod:`torch_hyper.dynamics`), so that both read the same files the same way. Plain text and
``xml.etree`` only: no torch, no pytorch-kinematics.
"""

from __future__ import annotations

import codecs
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

__all__ = ["element_tree", "read_xml"]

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
