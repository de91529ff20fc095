"""Errors of the trial store; each names the store directory, trial id or file concerned."""

from __future__ import annotations

from typing import Any

from sufia.errors import SufiaError, UsageError


class StoreError(UsageError):
    """A store directory that is missing, not a store, or of a newer format."""


class TrialNotFound(UsageError):
    """A trial id the store's index does not know."""

    def __init__(self, trial_id: str, store_path: object):
        self.trial_id = trial_id
        super().__init__(f"no trial {trial_id!r} in store {store_path}")


class TrialExists(UsageError):
    """A recorder was asked to create a trial whose id is already used."""


class CorruptTrialFile(UsageError):
    """A trial file that is truncated, corrupt or not a sufia trial file."""

    def __init__(self, path: object, reason: str):
        self.path, self.reason = path, reason
        super().__init__(f"corrupt trial file {path}: {reason}")


class RecorderError(UsageError):
    """A recorder used out of its life cycle (emit after finish, unknown record type...)."""


class StoreReadOnly(UsageError):
    """A command that must write was given a store it cannot write (a read-only mount or copy)."""

    def __init__(self, store_path: object, action: str):
        self.store_path, self.action = store_path, action
        super().__init__(f"store {store_path} is read-only: cannot {action}")

    def __reduce__(self):  # crosses from worker processes
        return (type(self), (self.store_path, self.action))


class StoreIOError(SufiaError):
    """The disk failed under a write (full, I/O error): what was written before stays readable."""

    exit_code = 1  # an infrastructure failure, not bad input
    report: Any = None  # Store.reindex() attaches what it indexed before the disk failed

    def __init__(self, path: object, error: BaseException, detail: str = ""):
        self.path, self.error, self.detail = path, error, detail
        reason = getattr(error, "strerror", None) or str(error)
        super().__init__(f"cannot write {path}: {reason}" + (f" ({detail})" if detail else ""))

    def __reduce__(self):  # crosses from worker processes (the OSError goes as its text)
        return (type(self), (self.path, OSError(getattr(self.error, "errno", None), str(getattr(self.error, "strerror", None) or self.error)), self.detail))
