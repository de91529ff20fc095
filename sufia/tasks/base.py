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

    def as_dict(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "seed": self.seed,
            "variant": self.variant,
            "params": self.params,
            "perturbations": list(self.perturbations),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Scenario":
        return cls(
            task=data["task"],
            seed=int(data["seed"]),
            variant=data.get("variant"),
            params=dict(data["params"]),
            perturbations=tuple(data.get("perturbations", ())),
        )


@dataclass(frozen=True)
class Criterion:
    """One test of a task's checker, stated for the model (prompt) and for the reviewer (audit).

    ``metric`` is a key of the checker's metrics; the test passes when the value is at least
    ``at_least`` (a flag metric such as ``held`` is 1.0 or 0.0). ``for_prompt`` is the sentence the
    environment part of the prompt states, in metres, when the instruction does not say it
    (None: the instruction says it already)."""

    metric: str
    label: str
    at_least: float
    unit: str = ""
    scale: float = 1.0  # shown value = metric value * scale (e.g. 1000 for metres -> mm)
    for_prompt: str | None = None
    at_most: bool = False  # the test is value <= threshold (e.g. "no longer held": held <= 0)

    def passed(self, value: float) -> bool:
        return value <= self.at_least if self.at_most else value >= self.at_least

    def required(self) -> str:
        sign = "≤" if self.at_most else "≥"
        return f"{sign} {self.at_least * self.scale:g}{(' ' + self.unit) if self.unit else ''}"

    def measured(self, value: float) -> str:
        return f"{value * self.scale:.4g}{(' ' + self.unit) if self.unit else ''}"


def criteria_table(task: "Task", metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """Each criterion next to the value the checker measured (the audit's criteria section)."""
    rows = []
    for criterion in task.criteria:
        value = metrics.get(criterion.metric)
        measured = None if value is None else float(value)
        rows.append({"criterion": criterion.label, "metric": criterion.metric, "required": criterion.required(),
                     "measured": "–" if measured is None else criterion.measured(measured),
                     "met": None if measured is None else criterion.passed(measured)})
    return rows


class Task(ABC):
    name: ClassVar[str]
    arms: ClassVar[tuple[str, ...]]
    variants: ClassVar[tuple[str, ...]] = ()
    default_variant: ClassVar[str | None] = None
    success_criteria: ClassVar[str]  # the documented thresholds, in words, for reports and audits
    criteria: ClassVar[tuple[Criterion, ...]] = ()  # the same thresholds, one test each

    def prompt_criteria(self) -> str:
        """What the checker needs that the instruction does not say, for the prompt's environment part."""
        stated = [c.for_prompt for c in self.criteria if c.for_prompt]
        if not stated:
            return ""
        return "Success criteria (checked at the end of the trial): " + " ".join(stated)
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
