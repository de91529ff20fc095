"""Small MJCF fragments that plug into a complete scene, and the merge that splices them in.

An object (vessel phantom, shunt, large tube) is described as an :class:`MjcfPiece`: the XML
children it adds to each top-level MJCF section.  The sim's scene builder takes
``piece.sections`` directly (``sufia.sim.scene.build_scene``); :func:`merge_pieces` appends
pieces to the matching sections of any other complete MJCF string (creating a section where it
has none), e.g. a bare test scene that puts one object in front of a mocap probe.  Either way the
result is one self-contained MJCF string that can be hashed and attached to a trial file.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco

from sufia.sim.scene import SECTIONS  # the top-level sections a piece may add to


@dataclass(frozen=True)
class MjcfPiece:
    """XML children (as strings) that an object adds to each top-level section of a scene."""

    sections: dict[str, str] = field(default_factory=dict)

    def __add__(self, other: "MjcfPiece") -> "MjcfPiece":
        merged = dict(self.sections)
        for name, xml in other.sections.items():
            merged[name] = merged.get(name, "") + xml
        return MjcfPiece(merged)


def piece_from_spec(spec: mujoco.MjSpec) -> MjcfPiece:
    """The piece an MJCF asset adds to a scene: its section children, as ``spec`` writes them.

    An asset file is loaded with ``mujoco.MjSpec.from_file``, its parameters (a body's pose drawn
    from the seed, a size) are set on the spec's elements, and this turns the result into scene
    sections. Elements outside the sections (``<compiler>``, the model name) are the scene's own.
    """
    root = ET.fromstring(spec.to_xml())
    sections = {}
    for section in root:
        if section.tag in SECTIONS and len(section):
            sections[section.tag] = "".join(ET.tostring(child, encoding="unicode") for child in section)
    return MjcfPiece(sections)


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
