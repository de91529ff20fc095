"""Numbers set on a ``mujoco.MjSpec``, rounded as the scene's MJCF text always rounded them.

The scene was once written as MJCF text with every computed number printed to 7 significant
digits. Setting the same rounded values on the spec compiles the same model bit for bit, so trial
files recorded before the scene moved to MjSpec replay identically.
"""

from __future__ import annotations

from collections.abc import Iterable


def stable(values: Iterable[float]) -> list[float]:
    """``values`` rounded to 7 significant digits."""
    return [float(f"{float(v):.7g}") for v in values]


def stable_scalar(value: float, digits: int = 7) -> float:
    return float(f"{float(value):.{digits}g}")
