"""What every task provides, and the registry the CLI and the tests iterate over.

A task is one module with a :class:`Task` subclass (and its MJCF), declared as an entry point in
the ``sufia.tasks`` group (sufia's own in pyproject.toml); a third-party package declares its
tasks the same way. The class owns the task's instruction, success criteria, checker, expert and
reference plan. All randomness comes from the integer seed (``numpy.random.default_rng(seed)``),
so a scenario is a pure function of (task, seed, variant).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from sufia.errors import UnknownName
from sufia.plugins import PluginRegistry, subclass_check
from sufia.sim.scenario import Scenario

if TYPE_CHECKING:
    from sufia.sim.types import CheckResult
    from sufia.sim.workspace import Workspace
    from sufia.tasks.plan_text import Conversation

__all__ = ["TASKS", "Criterion", "Scenario", "Task", "criteria_table", "get_task", "task_names"]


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


def criteria_table(task: Task, metrics: dict[str, Any]) -> list[dict[str, Any]]:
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
    instruction: ClassVar[str]  # the surgeon's default instruction (for the paper's tasks, its prompt verbatim)
    success_criteria: ClassVar[str]  # the documented thresholds, in words, for reports and audits
    criteria: ClassVar[tuple[Criterion, ...]] = ()  # the same thresholds, one test each
    tags: ClassVar[frozenset[str]] = frozenset()  # for listing and filtering: task_names(tag=...)

    def prompt_criteria(self) -> str:
        """What the checker needs that the instruction does not say, for the prompt's environment part."""
        stated = [c.for_prompt for c in self.criteria if c.for_prompt]
        if not stated:
            return ""
        return "Success criteria (checked at the end of the trial): " + " ".join(stated)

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
    def build(self, scenario: Scenario) -> Workspace:
        """A ready workspace (MJCF compiled, initial state set) for the scenario."""

    @abstractmethod
    def check(self, workspace: Workspace) -> CheckResult:
        """Success checker, applied to the end state of a trial."""

    @abstractmethod
    def expert(self, workspace: Workspace) -> None:
        """State-based scripted solution through the controller (proves solvability)."""

    @abstractmethod
    def reference_plan(self, conversation: Conversation) -> str:
        """The ``reference`` planner's next answer: a pure function of the conversation text
        (see :mod:`sufia.tasks.plan_text`); it never reads simulator state."""


TASKS: PluginRegistry[type[Task]] = PluginRegistry("task", "sufia.tasks", subclass_check("task", Task))


def task_names(tag: str | None = None) -> list[str]:
    """Every registered task; with ``tag``, those whose ``tags`` hold it (which loads them)."""
    names = TASKS.names()
    if tag is None:
        return names
    return [name for name in names if tag in TASKS.load(name).tags]


def get_task(name: str) -> Task:
    return TASKS.load(name)()
