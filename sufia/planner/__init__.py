"""The SuFIA planner loop: prompt, LLM, code extraction, sandboxed execution, re-planning."""
