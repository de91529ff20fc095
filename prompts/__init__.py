"""Prompt templates (data, versioned, hashed into every trial)."""
