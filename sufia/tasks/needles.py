"""Suture needles N1-N5 (the paper's Fig. 5): three sizes of semicircular needle and two irregular
shapes, as chains of capsules along a planar centreline.

A needle's body frame lies in the needle plane (z is its normal) with the origin at the centre of
the centreline's bounding box, so the body position is what a bounding-box detector reports. Each
needle lies flat on the tissue pad with a free joint; masses are a few grams or less.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from sufia.errors import UnknownName
from sufia.sim.palette import rgba_values
from sufia.sim.scene import OBJECT_CONAFFINITY, OBJECT_CONTYPE
from sufia.sim.spec_values import stable, stable_scalar

SEGMENTS_PER_RADIAN = 4.0  # capsule chain resolution along arcs


def _arc(radius: float, start: float, stop: float, centre=(0.0, 0.0)) -> np.ndarray:
    count = max(3, math.ceil(abs(stop - start) * SEGMENTS_PER_RADIAN) + 1)
    count += 1 - count % 2  # odd, so a symmetric arc has a point at its middle
    angles = np.linspace(start, stop, count)
    return np.column_stack([centre[0] + radius * np.cos(angles), centre[1] + radius * np.sin(angles)])


@dataclass(frozen=True)
class NeedleSpec:
    variant: str
    description: str
    centreline: tuple[tuple[float, float], ...]  # raw polyline, any origin
    wire_radius: float
    mass: float  # kg

    @cached_property
    def points(self) -> np.ndarray:
        """Centreline (N, 3) in the body frame: z = 0, origin at the bounding-box centre."""
        raw = np.asarray(self.centreline, dtype=float)
        centre = (raw.min(axis=0) + raw.max(axis=0)) / 2
        return np.column_stack([raw - centre, np.zeros(len(raw))])

    @cached_property
    def _cumulative(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.points, axis=0), axis=1))])

    @property
    def length(self) -> float:
        return float(self._cumulative[-1])

    def point_at(self, fraction: float) -> tuple[np.ndarray, np.ndarray]:
        """Point and unit tangent at ``fraction`` (0..1) of the arc length, body frame."""
        s = min(max(fraction, 0.0), 1.0) * self.length
        index = int(np.clip(np.searchsorted(self._cumulative, s) - 1, 0, len(self.points) - 2))
        a, b = self.points[index], self.points[index + 1]
        seg = self._cumulative[index + 1] - self._cumulative[index]
        t = (s - self._cumulative[index]) / seg
        tangent = (b - a) / np.linalg.norm(b - a)
        return a + t * (b - a), tangent

    def add_to(self, spec: mujoco.MjSpec, name: str, position, yaw: float) -> None:
        """Add the needle to ``spec`` as a free body ``name`` at ``position`` (body origin), turned by ``yaw`` about z."""
        body = spec.worldbody.add_body(name=name, pos=stable(position), quat=stable((math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))))
        body.add_freejoint(name=f"{name}_free")
        segments = len(self.points) - 1
        for i, (a, b) in enumerate(zip(self.points[:-1], self.points[1:])):
            body.add_geom(
                name=f"{name}_seg{i}",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=stable([*a, *b]),
                size=[stable_scalar(self.wire_radius, 6), 0.0, 0.0],
                mass=stable_scalar(self.mass / segments, 6),
                rgba=rgba_values("needle"),
                contype=OBJECT_CONTYPE,
                conaffinity=OBJECT_CONAFFINITY,
                friction=[0.8, 0.01, 0.001],
            )


def _semicircle(radius: float) -> tuple[tuple[float, float], ...]:
    return tuple(map(tuple, _arc(radius, -math.pi / 2, math.pi / 2)))


def _three_eighths_with_tail(radius: float, tail: float) -> tuple[tuple[float, float], ...]:
    sweep = 3 * math.pi / 4
    arc = _arc(radius, -sweep / 2, sweep / 2)
    # Straight tail continuing tangentially from the arc's first end (the swage end).
    angle = -sweep / 2
    tangent = np.array([math.sin(angle), -math.cos(angle)])
    tail_points = [arc[0] + tangent * tail * k for k in (1.0, 0.5)]
    return tuple(map(tuple, np.vstack([tail_points, arc])))


def _ski(straight: float, radius: float, sweep: float) -> tuple[tuple[float, float], ...]:
    # A straight shank along +x ending in a curved tip bending towards +y.
    shank = np.array([[0.0, 0.0], [straight / 2, 0.0], [straight, 0.0]])
    tip = _arc(radius, -math.pi / 2, -math.pi / 2 + sweep, centre=(straight, radius))[1:]
    return tuple(map(tuple, np.vstack([shank, tip])))


NEEDLES: dict[str, NeedleSpec] = {
    spec.variant: spec
    for spec in (
        NeedleSpec("N1", "semicircular needle, 15 mm radius (the paper's default)", _semicircle(0.015), 0.0008, 0.002),
        NeedleSpec("N2", "small semicircular needle, 10 mm radius", _semicircle(0.010), 0.0006, 0.001),
        NeedleSpec("N3", "large semicircular needle, 20 mm radius", _semicircle(0.020), 0.001, 0.003),
        NeedleSpec(
            "N4", "3/8-circle needle, 15 mm radius, with a 10 mm straight tail", _three_eighths_with_tail(0.015, 0.010), 0.0008, 0.002
        ),
        NeedleSpec("N5", "ski needle: 18 mm straight shank with a curved 8 mm-radius tip", _ski(0.018, 0.008, 1.9), 0.0008, 0.002),
    )
}
VARIANTS = tuple(NEEDLES)


def needle_spec(variant: str | None) -> NeedleSpec:
    if variant is None or variant not in NEEDLES:
        raise UnknownName("needle variant", variant, VARIANTS)
    return NEEDLES[variant]
