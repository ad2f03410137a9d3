"""The robots shipped with torch_hyper: one :class:`Robot` entry each, keyed by name.

Adding a robot = its URDF in ``robots/assets/`` plus one entry in :data:`ROBOTS`; the
``--robot`` option of ``torch-hyper profile`` offers every entry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from ..chain import ScrewChain
from ..pk._bridge import screw_chain_from_pk
from ..pk._loader import build_serial_chain_from_urdf
from ._urdf import check_urdf_tree

__all__ = ["ASSETS", "ROBOTS", "Limits", "Robot", "get_robot"]

ASSETS = Path(__file__).resolve().parent / "assets"


@dataclass(frozen=True)
class Limits:
    """Symmetric joint limits per joint, in URDF joint order (SI units).

    Attributes:
        position: (n,) position limits |q| <= position [rad or m].
        velocity: (n,) speed limits [rad/s or m/s].
        torque: (n,) torque / force limits [N m or N].
    """

    position: tuple[float, ...]
    velocity: tuple[float, ...]
    torque: tuple[float, ...]


@dataclass(frozen=True)
class Robot:
    """A shipped robot: URDF, the end link of its serial chain, joint limits.

    Attributes:
        urdf: path of the URDF.
        end_link: link the serial chain ends at (the tool flange).
        limits: joint limits (datasheet).
        description: one line for help texts.
    """

    urdf: Path
    end_link: str
    limits: Limits
    description: str = ""

    def load(self, dtype: torch.dtype = torch.float64) -> tuple[Any, ScrewChain]:
        """The pk serial chain (root to :attr:`end_link`, exact in ``dtype``) and its ScrewChain.

        Raises:
            ValueError: the URDF is not a tree (:func:`check_urdf_tree`).
        """
        text = self.urdf.read_text()
        check_urdf_tree(text)
        chain = build_serial_chain_from_urdf(text, self.end_link, dtype=dtype)
        return chain, screw_chain_from_pk(chain)


def _deg(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(math.radians(v) for v in values)


#: name -> robot; ``torch-hyper profile --robot NAME``
ROBOTS: dict[str, Robot] = {
    "iiwa7": Robot(
        urdf=ASSETS / "iiwa7.urdf",
        end_link="iiwa_link_ee",
        # KUKA LBR iiwa 7 R800 datasheet, axes A1..A7
        limits=Limits(
            position=_deg((170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0)),
            velocity=_deg((98.0, 98.0, 100.0, 130.0, 140.0, 180.0, 180.0)),
            torque=(176.0, 176.0, 110.0, 110.0, 110.0, 40.0, 40.0),
        ),
        description="KUKA LBR iiwa 7 R800 (datasheet geometry)",
    ),
}


def get_robot(name: str) -> Robot:
    """The registry entry ``name``.

    Raises:
        ValueError: an unknown name (the message lists the known ones).
    """
    try:
        return ROBOTS[name]
    except KeyError:
        raise ValueError(f"unknown robot {name!r}; known: {', '.join(sorted(ROBOTS))}") from None
