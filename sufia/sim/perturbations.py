"""Scenario perturbations: the surprises a trial can contain, parsed and validated up front.

Each is a dict in ``Scenario.perturbations``:

- ``{"kind": "move_object", "object": "needle", "trigger_distance": 0.02, "offset": [dx, dy]}``:
  once, when any tool tip first comes within ``trigger_distance`` metres of the object's origin,
  the object is teleported by ``offset`` metres (the paper's re-planning demonstration). A grasp
  holding it at that moment is released.
- ``{"kind": "hide_object", "object": "needle"}``: the object is absent from every rendered frame
  (rgb, depth, segmentation), as if occluded, but still exists physically.
- ``{"kind": "grasp_slip", "object": "needle", "after_s": 0.5}``: the first grasp of the object
  releases ``after_s`` seconds after it engaged.

Each firing emits ``Event(event="perturbation")``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from sufia.errors import UsageError

KINDS = ("move_object", "hide_object", "grasp_slip")


@dataclass
class MoveObject:
    obj: str
    trigger_distance: float
    offset: tuple[float, float]
    fired: bool = False


@dataclass
class GraspSlip:
    obj: str
    after_s: float
    fired: bool = False


@dataclass
class Perturbations:
    moves: list[MoveObject]
    hidden: frozenset[str]
    slips: list[GraspSlip]

    @classmethod
    def parse(cls, specs: Iterable[dict], object_names: Sequence[str]) -> Perturbations:
        moves, hidden, slips = [], set(), []
        for index, spec in enumerate(specs):
            where = f"perturbation #{index} {spec!r}"
            if not isinstance(spec, dict):
                raise UsageError(f"{where}: must be a dict with a 'kind'")
            kind = spec.get("kind")
            if kind not in KINDS:
                raise UsageError(f"{where}: unknown kind {kind!r}; valid: {', '.join(KINDS)}")
            obj = spec.get("object")
            if not isinstance(obj, str) or obj not in object_names:
                raise UsageError(f"{where}: unknown object {obj!r}; valid: {', '.join(object_names)}")
            allowed = {"kind", "object"} | {
                "move_object": {"trigger_distance", "offset"},
                "hide_object": set(),
                "grasp_slip": {"after_s"},
            }[kind]
            extra = set(spec) - allowed
            if extra:
                raise UsageError(f"{where}: unexpected field(s) {sorted(extra)}")
            try:
                if kind == "move_object":
                    offset = tuple(float(v) for v in spec.get("offset", ()))
                    if len(offset) != 2:
                        raise ValueError("offset must be [dx, dy] in metres")
                    distance = float(spec.get("trigger_distance", 0.02))
                    if distance <= 0:
                        raise ValueError("trigger_distance must be > 0")
                    moves.append(MoveObject(obj, distance, offset))
                elif kind == "hide_object":
                    hidden.add(obj)
                else:
                    after = float(spec.get("after_s", 0.5))
                    if after < 0:
                        raise ValueError("after_s must be >= 0")
                    slips.append(GraspSlip(obj, after))
            except (TypeError, ValueError) as exc:
                raise UsageError(f"{where}: {exc}") from None
        return cls(moves, frozenset(hidden), slips)

    @property
    def pending(self) -> bool:
        return any(not m.fired for m in self.moves) or any(not s.fired for s in self.slips)
