"""LLM backends, model registry and prompts.

- base.py: LLMBackend, LLMReply, LLMError, RetryPolicy (failure semantics documented there)
- registry.py: models.toml + user file -> ModelSpec; make_backend(name, ...)
- openai_backend.py / anthropic_backend.py: the remote providers
- prompt.py: system prompt templates (prompts/system.md); a --prompt file as template or instruction
- providers.py: the ``sufia.providers`` plugin registry (entry points, see sufia/plugins.py)

Importing this package imports no SDK and not the planner.
"""
