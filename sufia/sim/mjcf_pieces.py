"""Small MJCF fragments that plug into a complete scene, and the merge that splices them in.

An object (vessel phantom, shunt, large tube) is described as an :class:`MjcfPiece`: the XML
children it adds to each top-level MJCF section.  :func:`merge_pieces` appends them to the
matching sections of a full scene string (creating a section where the scene has none), so the
result is still one self-contained MJCF string that can be hashed and attached to a trial file.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

# Order of top-level sections when one has to be created; MuJoCo accepts any order, but a
# stable one keeps the merged string (and so the scene hash) deterministic.
SECTIONS = ("default", "asset", "worldbody", "contact", "equality", "tendon", "actuator", "sensor")


@dataclass(frozen=True)
class MjcfPiece:
    """XML children (as strings) that an object adds to each top-level section of a scene."""

    sections: dict[str, str] = field(default_factory=dict)

    def __add__(self, other: "MjcfPiece") -> "MjcfPiece":
        merged = dict(self.sections)
        for name, xml in other.sections.items():
            merged[name] = merged.get(name, "") + xml
        return MjcfPiece(merged)


def merge_pieces(scene_xml: str, *pieces: MjcfPiece) -> str:
    """Return ``scene_xml`` with every piece's elements appended to the matching sections."""
    root = ET.fromstring(scene_xml)
    if root.tag != "mujoco":
        raise ValueError(f"scene root is <{root.tag}>, expected <mujoco>")
    for piece in pieces:
        for name, xml in piece.sections.items():
            if name not in SECTIONS:
                raise ValueError(f"unknown MJCF section {name!r}; valid: {', '.join(SECTIONS)}")
            if not xml.strip():
                continue
            section = root.find(name)
            if section is None:
                section = ET.SubElement(root, name)
            for child in ET.fromstring(f"<{name}>{xml}</{name}>"):
                section.append(child)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def fmt(*values: float) -> str:
    """Numbers as MJCF attribute text, rounded to 0.1 micrometre so the XML is stable."""
    return " ".join(f"{v:.7g}" for v in values)
