"""LLM backends, model registry and prompts.

- base.py: LLMBackend, LLMReply, LLMError, RetryPolicy (failure semantics documented there)
- registry.py: models.toml + user file -> ModelSpec; make_backend(name, ...)
- providers.py: provider name -> backend class, imported only when chosen
- openai_backend.py / anthropic_backend.py: the remote providers
- prompt.py: system prompt templates (prompts/system.md) and task instructions (prompts/tasks.toml)

Importing this package imports no SDK and not the planner.
"""
