"""Scene colours, in one place, so perception's colour segmentation can rely on them.

Every class of object gets a colour far from the others in hue or brightness (RGBA, 0..1):

| object               | colour                | why                                         |
|----------------------|-----------------------|---------------------------------------------|
| table                | dark grey-green       | dull, low saturation background             |
| tissue pad phantom   | red / pink            | the only red hue; tissue-like               |
| needle               | near-white / silver   | the brightest, least saturated object       |
| arms / instruments   | dark grey-black       | darkest object; never mistaken for a needle |
| vessel phantom       | yellow                |                                             |
| shunt (small tube)   | blue                  |                                             |
| large tube phantom   | light green           | brighter and more saturated than the table  |
"""

from __future__ import annotations

TABLE = (0.22, 0.30, 0.25, 1.0)
TISSUE_PAD = (0.86, 0.42, 0.48, 1.0)
NEEDLE = (0.92, 0.92, 0.94, 1.0)
INSTRUMENT = (0.10, 0.10, 0.11, 1.0)
# The instrument's joints and jaws are a touch lighter than the shaft so a person can see them;
# still dark grey-black for perception.
INSTRUMENT_JOINT = (0.20, 0.20, 0.22, 1.0)
VESSEL = (0.95, 0.85, 0.20, 1.0)
SHUNT = (0.15, 0.30, 0.90, 1.0)
LARGE_TUBE = (0.60, 0.92, 0.60, 1.0)

PALETTE: dict[str, tuple[float, float, float, float]] = {
    "table": TABLE,
    "tissue_pad": TISSUE_PAD,
    "needle": NEEDLE,
    "instrument": INSTRUMENT,
    "instrument_joint": INSTRUMENT_JOINT,
    "vessel": VESSEL,
    "shunt": SHUNT,
    "tube": LARGE_TUBE,
}


def rgba_values(name: str) -> list[float]:
    """A palette entry as the four numbers an ``MjSpec`` element takes (rounded as the MJCF text had them)."""
    return [float(f"{v:g}") for v in PALETTE[name]]
