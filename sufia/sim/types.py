"""Plain data of the simulator and the tasks (camera frames and other records are in sufia.records).

Conventions: metres, radians, seconds; world frame z up with the table surface at z = 0;
quaternions are (w, x, y, z) as in MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Pose:
    position: np.ndarray  # (3,) metres, world frame
    quaternion: np.ndarray  # (4,) w, x, y, z

    def as_dict(self) -> dict:
        return {"position": [float(v) for v in self.position], "quaternion": [float(v) for v in self.quaternion]}


@dataclass(frozen=True)
class CheckResult:
    """What a task's success checker found; ``metrics`` are the measured values behind it."""

    success: bool
    reason: str
    metrics: dict[str, float] = field(default_factory=dict)
