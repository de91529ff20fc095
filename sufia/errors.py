"""One root error for the whole project; each error says what was wrong and names the value.

The CLI maps ``exit_code`` onto the process exit status: 2 for bad usage or bad input,
1 for a check that failed (divergence, verify mismatch).
"""


class SufiaError(Exception):
    """Root of every error sufia raises on purpose."""

    exit_code = 2


class UsageError(SufiaError):
    """Bad arguments or bad input from the user."""


class UnknownName(UsageError):
    """A name (task, variant, model, perception module...) that is not registered."""

    def __init__(self, kind: str, name: object, valid: list[str] | tuple[str, ...]):
        self.kind, self.name, self.valid = kind, name, tuple(valid)
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(self.valid)}")


class ReachError(SufiaError):
    """A Cartesian target the arm cannot reach (outside the workspace or past a joint limit)."""


class CheckFailed(SufiaError):
    """A check ran and found a problem (divergence, integrity mismatch)."""

    exit_code = 1
