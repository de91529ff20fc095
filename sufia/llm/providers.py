"""Provider table: each provider is a dotted path to its backend class, imported only when chosen.

So ``import sufia.llm`` imports neither an SDK nor the planner, and a missing optional package
(anthropic) only matters to whoever picks that provider.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

from sufia.errors import UsageError


@dataclass(frozen=True)
class Provider:
    name: str
    target: str  # "package.module:Class"; called as Class(spec, **options)
    remote: bool  # talks to a server: gets an API key and a retry policy
    install_hint: str | None = None  # what to install when the import fails


PROVIDERS: dict[str, Provider] = {
    provider.name: provider
    for provider in (
        Provider("openai", "sufia.llm.openai_backend:OpenAIBackend", remote=True, install_hint="pip install openai"),
        Provider(
            "anthropic",
            "sufia.llm.anthropic_backend:AnthropicBackend",
            remote=True,
            install_hint="pip install 'sufia[anthropic]'",
        ),
        Provider("scripted", "sufia.planner.reference:ReferencePlanner", remote=False),
        Provider("recorded", "sufia.replay.recorded:RecordedModel", remote=False),
    )
}


def register_provider(name: str, target: str, *, remote: bool = False, install_hint: str | None = None) -> None:
    """Add (or replace) a provider, e.g. from a plugin or a test."""
    PROVIDERS[name] = Provider(name, target, remote, install_hint)


def load_provider(name: str) -> Callable:
    """Import the provider's backend class; a failed import names the package to install."""
    provider = PROVIDERS[name]
    module_name, _, attribute = provider.target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        hint = f"; {provider.install_hint}" if provider.install_hint else ""
        raise UsageError(f"provider {name!r} is not available: {error}{hint}") from None
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise UsageError(f"provider {name!r}: {module_name} has no {attribute}") from None
