"""The four SuFIA surgical sub-tasks, one module each, registered by name."""
