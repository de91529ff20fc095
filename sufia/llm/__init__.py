"""LLM backends: reference planner, OpenAI-compatible, Anthropic; model registry."""
