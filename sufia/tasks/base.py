"""What every task provides, and the registry the CLI and the tests iterate over.

A task module subclasses :class:`Task` and decorates it with :func:`register_task`.
All randomness comes from the integer seed (``numpy.random.default_rng(seed)``), so a
scenario is a pure function of (task, seed, variant).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from sufia.errors import UnknownName

if TYPE_CHECKING:
    from sufia.sim.types import CheckResult
    from sufia.sim.workspace import Workspace


@dataclass(frozen=True)
class Scenario:
    """Everything that varies between trials of one task; JSON-able so it is recorded."""

    task: str
    seed: int
    variant: str | None
    params: dict[str, Any]
    perturbations: tuple[dict[str, Any], ...] = ()
    grasp: str = "weld"  # grasp mode (sufia.sim.grasp.GRASP_MODES); scenarios recorded without it are weld

    def as_dict(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "seed": self.seed,
            "variant": self.variant,
            "params": self.params,
            "perturbations": list(self.perturbations),
            "grasp": self.grasp,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Scenario":
        return cls(
            task=data["task"],
            seed=int(data["seed"]),
            variant=data.get("variant"),
            params=dict(data["params"]),
            perturbations=tuple(data.get("perturbations", ())),
            grasp=data.get("grasp", "weld"),
        )


class Task(ABC):
    name: ClassVar[str]
    arms: ClassVar[tuple[str, ...]]
    variants: ClassVar[tuple[str, ...]] = ()
    default_variant: ClassVar[str | None] = None
    success_criteria: ClassVar[str]  # the documented thresholds, in words, for reports and audits
    tags: ClassVar[frozenset[str]] = frozenset()

    @property
    def instruction(self) -> str:
        """The surgeon's default instruction (the paper's prompt), kept once, in prompts/tasks.toml."""
        from sufia.llm.prompt import default_instruction

        return default_instruction(self.name)

    def resolve_variant(self, variant: str | None) -> str | None:
        if variant is None:
            return self.default_variant
        if variant not in self.variants:
            raise UnknownName(f"variant for task {self.name}", variant, self.variants or ("(none)",))
        return variant

    @abstractmethod
    def sample_scenario(self, seed: int, variant: str | None = None, perturbations: tuple[dict, ...] = ()) -> Scenario:
        """Scenario for this seed; same seed, same scenario, in any process."""

    @abstractmethod
    def build(self, scenario: Scenario) -> "Workspace":
        """A ready workspace (MJCF compiled, initial state set) for the scenario."""

    @abstractmethod
    def check(self, workspace: "Workspace") -> "CheckResult":
        """Success checker, applied to the end state of a trial."""

    @abstractmethod
    def expert(self, workspace: "Workspace") -> None:
        """State-based scripted solution through the controller (proves solvability)."""


_REGISTRY: dict[str, type[Task]] = {}


def register_task(cls: type[Task]) -> type[Task]:
    if cls.name in _REGISTRY:
        raise ValueError(f"task {cls.name!r} registered twice")
    _REGISTRY[cls.name] = cls
    return cls


TASK_MODULES = ("needle_lift", "needle_handover", "vessel_dilation", "shunt_insertion")


def _load_task_modules() -> None:
    # Importing the modules runs their @register_task decorators. A task module that does not
    # exist yet is skipped; an import error inside an existing module is raised as it is.
    import importlib

    for name in TASK_MODULES:
        module = f"sufia.tasks.{name}"
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise


def task_names() -> list[str]:
    _load_task_modules()
    return sorted(_REGISTRY)


def get_task(name: str) -> Task:
    _load_task_modules()
    if name not in _REGISTRY:
        raise UnknownName("task", name, sorted(_REGISTRY))
    return _REGISTRY[name]()
