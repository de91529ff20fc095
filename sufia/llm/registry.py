"""Model registry: short names (``--model``) -> provider, endpoint, model id, key variable.

The built-in registry is ``sufia/llm/models.toml``. A user file extends and overrides it: the file
named by ``$SUFIA_MODELS`` (which must exist), else ``~/.config/sufia/models.toml`` when present.
User entries are merged field by field over the built-in entry of the same name (the
``parameters`` table too), so a user file can change one thing, e.g. point ``mixtral`` at another
host, without restating the rest.
"""

from __future__ import annotations

import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from sufia.errors import UnknownName, UsageError
from sufia.llm.base import DEFAULT_PARAMETERS, LLMBackend, RetryPolicy
from sufia.llm.providers import load_provider, provider_names
from sufia.records import ModelInfo

MODELS_ENV = "SUFIA_MODELS"
USER_MODELS_FILE = Path("~/.config/sufia/models.toml")
BUILTIN_SOURCE = "built-in models.toml"


class ModelSpec(BaseModel):
    """One registry entry."""

    model_config = ConfigDict(extra="forbid")

    name: str
    provider: str
    model_id: str
    base_url: str | None = None
    api_key_env: str | None = Field(None, description="Environment variable holding the API key; None = no key.")
    description: str = ""
    timeout_s: float | None = None
    max_attempts: int | None = None
    parameters: dict[str, Any] = Field(default_factory=dict)
    source: str = Field(BUILTIN_SOURCE, description="File the entry (or its last override) came from.")

    def request_parameters(self, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        """temperature, seed, max_tokens (always) plus the entry's and the caller's parameters."""
        return {**DEFAULT_PARAMETERS, **self.parameters, **(overrides or {})}

    def model_info(self, fingerprint: str | None = None) -> ModelInfo:
        return ModelInfo(
            name=self.name,
            provider=self.provider,
            model_id=self.model_id,
            base_url=self.base_url,
            fingerprint=fingerprint,
            scripted=self.provider == "scripted",
        )


class MissingAPIKey(UsageError):
    """The model needs a key and its environment variable is not set."""


def user_models_file() -> Path | None:
    """The user registry in effect, or None."""
    env = os.environ.get(MODELS_ENV)
    if env:
        path = Path(env).expanduser()
        if not path.is_file():
            raise UsageError(f"${MODELS_ENV} names {path}, which is not a file")
        return path
    default = USER_MODELS_FILE.expanduser()
    return default if default.is_file() else None


def load_registry(user_file: Path | None = None) -> dict[str, ModelSpec]:
    """Built-in entries merged with ``user_file`` (default: :func:`user_models_file`)."""
    builtin_text = resources.files("sufia.llm").joinpath("models.toml").read_text(encoding="utf-8")
    entries = _entries(tomllib.loads(builtin_text), BUILTIN_SOURCE)
    user_file = user_file if user_file is not None else user_models_file()
    if user_file is not None:
        for name, fields in _entries(_read_toml(user_file), str(user_file)).items():
            merged = {**entries.get(name, {}), **fields}
            merged["parameters"] = {**entries.get(name, {}).get("parameters", {}), **fields.get("parameters", {})}
            entries[name] = merged
    return {name: _spec(name, fields) for name, fields in entries.items()}


def model_names(user_file: Path | None = None) -> list[str]:
    return sorted(load_registry(user_file))


def get_model_spec(name: str, user_file: Path | None = None) -> ModelSpec:
    registry = load_registry(user_file)
    if name not in registry:
        raise UnknownName("model", name, sorted(registry))
    return registry[name]


def make_backend(
    name: str,
    *,
    parameters: dict[str, Any] | None = None,
    base_url: str | None = None,
    model_id: str | None = None,
    retry: RetryPolicy | None = None,
    user_file: Path | None = None,
    task: str | None = None,
    **options: Any,
) -> LLMBackend:
    """The backend for registry entry ``name``; the keyword arguments override the entry.

    The provider's class is called as ``Class(spec, **options)``. Remote providers (openai,
    anthropic) get the API key from the entry's ``api_key_env`` and a retry policy (``retry``,
    else one built from the entry's timeout_s/max_attempts). A scripted planner, which plays one
    task (``plays_one_task``), gets ``task``, the trial's task name; other providers never see it.
    """
    spec = get_model_spec(name, user_file)
    updates: dict[str, Any] = {"parameters": spec.request_parameters(parameters)}
    if base_url is not None:
        updates["base_url"] = base_url
    if model_id is not None:
        updates["model_id"] = model_id
    spec = spec.model_copy(update=updates)
    factory = load_provider(spec.provider)
    if factory.remote:
        options.setdefault("api_key", _api_key(spec))
        options.setdefault("retry", retry or _retry_policy(spec))
    if factory.plays_one_task:
        if task is None:
            raise UsageError(f"model {spec.name!r} is a scripted planner for one task: name the task")
        options["task"] = task
    return factory(spec, **options)


def _api_key(spec: ModelSpec) -> str | None:
    if not spec.api_key_env:
        return None
    key = os.environ.get(spec.api_key_env, "")
    if not key.strip():
        raise MissingAPIKey(
            f"model {spec.name!r} needs an API key: set the environment variable {spec.api_key_env} "
            f"(entry from {spec.source})"
        )
    return key


def _retry_policy(spec: ModelSpec) -> RetryPolicy:
    policy = RetryPolicy()
    changes = {}
    if spec.timeout_s is not None:
        changes["timeout_s"] = spec.timeout_s
    if spec.max_attempts is not None:
        changes["max_attempts"] = spec.max_attempts
    return RetryPolicy(**{**policy.__dict__, **changes})


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UsageError(f"model registry {path} does not exist") from None
    except tomllib.TOMLDecodeError as error:
        raise UsageError(f"model registry {path} is not valid TOML: {error}") from None


def _entries(document: dict[str, Any], source: str) -> dict[str, dict[str, Any]]:
    models = document.get("models", {})
    if not isinstance(models, dict):
        raise UsageError(f"model registry {source}: 'models' must be a table of [models.NAME] entries")
    entries = {}
    for name, fields in models.items():
        if not isinstance(fields, dict):
            raise UsageError(f"model registry {source}: models.{name} must be a table")
        entries[name] = {**fields, "source": source}
    return entries


def _spec(name: str, fields: dict[str, Any]) -> ModelSpec:
    source = fields.get("source", BUILTIN_SOURCE)
    try:
        spec = ModelSpec(name=name, **fields)
    except ValidationError as error:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in error.errors())
        raise UsageError(f"model registry {source}: entry {name!r} is invalid: {problems}") from None
    providers = provider_names()
    if spec.provider not in providers:
        raise UnknownName(f"provider (model {name!r} in {source})", spec.provider, providers)
    return spec
