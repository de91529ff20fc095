"""LLM providers: plugins in the ``sufia.providers`` entry-point group, one backend class each.

sufia declares its own in pyproject.toml (openai, anthropic, scripted, recorded); another package
adds one the same way. A provider's class is imported only when a model of that provider is
chosen, so ``import sufia.llm`` imports neither an SDK nor the planner, and a missing optional
package (anthropic) only matters to whoever picks that provider: the error names what to install.
"""

from __future__ import annotations

from typing import Any

from sufia.llm.base import LLMBackend
from sufia.plugins import PluginRegistry, PluginUnavailable


def _backend_class(name: str, value: Any) -> type[LLMBackend]:
    if not (isinstance(value, type) and issubclass(value, LLMBackend)):
        raise PluginUnavailable(f"provider {name!r} loads {value!r}, which is not an LLMBackend subclass")
    return value


PROVIDERS: PluginRegistry[type[LLMBackend]] = PluginRegistry("provider", "sufia.providers", _backend_class)


def provider_names() -> list[str]:
    return PROVIDERS.names()


def load_provider(name: str) -> type[LLMBackend]:
    """The provider's backend class, called as ``Class(spec, **options)``."""
    return PROVIDERS.load(name)
