"""The scenario of one trial: the task's name, the seed and everything drawn from it.

It lives in the simulator because a workspace is built for a scenario; tasks sample it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Scenario:
    """Everything that varies between trials of one task; JSON-able so it is recorded."""

    task: str
    seed: int
    variant: str | None
    params: dict[str, Any]
    perturbations: tuple[dict[str, Any], ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "seed": self.seed,
            "variant": self.variant,
            "params": self.params,
            "perturbations": list(self.perturbations),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        return cls(
            task=data["task"],
            seed=int(data["seed"]),
            variant=data.get("variant"),
            params=dict(data["params"]),
            perturbations=tuple(data.get("perturbations", ())),
        )
