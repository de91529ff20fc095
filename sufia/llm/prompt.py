"""System prompt templates, and the choice between a template and an instruction for ``--prompt``.

The surgeon's default instruction belongs to its task (``Task.instruction``); prompts/ holds only
templates.

A template is a Jinja2 text (StrictUndefined: a variable the caller did not give is an error, not
an empty string) that starts with a front-matter block::

    ---
    name: sufia-system
    version: 1
    ---
    You are SuFIA ...

``version`` is required. The template's sha256 is taken over the whole file text as loaded, front
matter included, and recorded with every trial.

``--prompt FILE`` accepts two kinds of file, told apart by their first line: a file whose first
line is ``---`` is a template (and must have a valid front matter with a version); any other file
is a plain-text instruction that replaces the task's default instruction, used with the built-in
template. :func:`resolve_prompt` does this for the CLI.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import jinja2
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from sufia.errors import UsageError
from sufia.records import PromptInfo

BUILTIN_TEMPLATE = "system.md"
FRONT_MATTER_FENCE = "---"


@dataclass(frozen=True)
class PromptTemplate:
    name: str  # front-matter name, else the file name
    version: str
    text: str  # the whole file as loaded (what the hash covers)
    sha256: str
    body: str  # the Jinja2 source after the front matter
    path: str | None = None  # None for the built-in template


class RobotEnvironment(BaseModel):
    """One arm as the prompt describes it."""

    model_config = ConfigDict(extra="forbid")

    index: int = Field(description="Robot number used in the API (0 = PSM1, 1 = PSM2).")
    arm: str = Field(description="dVRK arm name, e.g. 'PSM1'.")
    position: tuple[float, float, float] = Field(description="Gripper tip position in the world frame, metres.")
    yaw: float = Field(0.0, description="Gripper yaw about the vertical axis, radians.")
    jaw: str = Field("open", description="'open' or 'closed'.")


class FrameAxes(BaseModel):
    model_config = ConfigDict(extra="forbid")

    x: str = "to the right of the camera image"
    y: str = "up the camera image"
    z: str = "up, away from the table"


class Units(BaseModel):
    model_config = ConfigDict(extra="forbid")

    length: str = "metres"
    angle: str = "radians"


class PromptEnvironment(BaseModel):
    """The limited environment information of the prompt (part 2). Only ``robots`` is required;
    extra keys are passed through to custom templates."""

    model_config = ConfigDict(extra="allow")

    robots: list[RobotEnvironment]
    frame: FrameAxes = Field(default_factory=FrameAxes)
    units: Units = Field(default_factory=Units)
    table_height: float = Field(0.0, description="z of the table surface, metres.")
    objects: list[str] = Field(default_factory=list, description="Object names detect_object knows.")
    notes: str = Field("", description="Extra task-specific environment notes, verbatim.")


@dataclass(frozen=True)
class ResolvedPrompt:
    """What ``--prompt`` (or its absence) means for one task."""

    template: PromptTemplate
    instruction: str
    instruction_source: str  # where the instruction came from: "task <name>" or the instruction file's path


def load_template(path: Path | None = None) -> PromptTemplate:
    """The built-in template (``path is None``) or a template file; bad files raise UsageError."""
    if path is None:
        text = resources.files("sufia.prompts").joinpath(BUILTIN_TEMPLATE).read_text(encoding="utf-8")
        return _parse_template(text, source=BUILTIN_TEMPLATE, path=None)
    text = _read(path)
    if not is_template_text(text):
        raise UsageError(
            f"prompt file {path} is not a template: a template starts with a '---' front matter "
            "that declares 'version:'; a file without it is used as a plain-text instruction"
        )
    return _parse_template(text, source=str(path), path=str(path))


def template_from_text(text: str, name: str) -> PromptTemplate:
    """A template from its text, e.g. the copy attached to a trial file (replay)."""
    return _parse_template(text, source=name, path=None)


def is_template_text(text: str) -> bool:
    """The rule that tells a template from an instruction: the first line is ``---``."""
    first_line = text.lstrip("\ufeff").split("\n", 1)[0].strip()
    return first_line == FRONT_MATTER_FENCE


def resolve_prompt(path: Path | None, default_instruction: str, default_source: str) -> ResolvedPrompt:
    """Template and instruction given the ``--prompt`` option; without an instruction file the
    instruction is ``default_instruction`` (the task's), from ``default_source``."""
    if path is None:
        return ResolvedPrompt(load_template(), default_instruction, default_source)
    text = _read(path)
    if is_template_text(text):
        return ResolvedPrompt(load_template(path), default_instruction, default_source)
    instruction = text.strip()
    if not instruction:
        raise UsageError(f"prompt file {path} is empty")
    return ResolvedPrompt(load_template(), instruction, str(path))


def render_system_prompt(template: PromptTemplate, environment: dict[str, Any] | PromptEnvironment) -> str:
    """The system prompt exactly as it is sent; deterministic for the same inputs."""
    try:
        values = (
            environment if isinstance(environment, PromptEnvironment) else PromptEnvironment.model_validate(environment)
        )
    except ValidationError as error:
        raise UsageError(f"prompt environment is invalid: {error}") from None
    try:
        return _compiled(template.body).render(**values.model_dump())
    except jinja2.UndefinedError as error:
        raise UsageError(f"prompt template {template.name} uses an undefined variable: {error.message}") from None
    except jinja2.TemplateError as error:
        raise UsageError(f"prompt template {template.name} cannot be rendered: {error}") from None


def prompt_info(resolved: ResolvedPrompt, rendered_system: str) -> PromptInfo:
    """The record of which prompt a trial used (goes into the trial header)."""
    template = resolved.template
    return PromptInfo(
        template_name=template.path or template.name,
        template_version=template.version,
        template_sha256=template.sha256,
        instruction=resolved.instruction,
        rendered_system=rendered_system,
    )


_jinja = jinja2.Environment(
    undefined=jinja2.StrictUndefined,
    autoescape=False,
    keep_trailing_newline=True,
    trim_blocks=False,
)


@lru_cache(maxsize=32)
def _compiled(body: str) -> jinja2.Template:
    """The compiled template of ``body`` (compiling costs ~20 ms, and a batch renders the same body each trial)."""
    return _jinja.from_string(body)


def _read(path: Path) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UsageError(f"prompt file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as error:
        raise UsageError(f"prompt file {path} cannot be read: {error}") from None


def _parse_template(text: str, source: str, path: str | None) -> PromptTemplate:
    lines = text.lstrip("\ufeff").split("\n")
    try:
        end = next(i for i in range(1, len(lines)) if lines[i].strip() == FRONT_MATTER_FENCE)
    except StopIteration:
        raise UsageError(f"prompt template {source}: the front matter opened by '---' is never closed") from None
    fields = {}
    for number, line in enumerate(lines[1:end], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        key, separator, value = line.partition(":")
        if not separator:
            raise UsageError(f"prompt template {source} line {number}: expected 'key: value', got {line!r}")
        fields[key.strip()] = value.strip()
    if not fields.get("version"):
        raise UsageError(f"prompt template {source}: the front matter must declare 'version:'")
    body = "\n".join(lines[end + 1 :])
    try:
        _compiled(body)  # a syntax error shows here; the compiled template is kept for rendering
    except jinja2.TemplateSyntaxError as error:
        raise UsageError(f"prompt template {source} line {error.lineno + end + 1}: {error.message}") from None
    return PromptTemplate(
        name=fields.get("name") or Path(source).name,
        version=fields["version"],
        text=text,
        sha256=hashlib.sha256(text.encode("utf-8")).hexdigest(),
        body=body,
        path=path,
    )
