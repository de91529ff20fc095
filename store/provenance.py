"""Who, where and with what software a trial was recorded (for TrialHeader.versions / host / operator)."""

from __future__ import annotations

import getpass
import importlib
import platform
from datetime import UTC, datetime
from functools import cache
from importlib import metadata


def software_versions(*extra_distributions: str) -> dict[str, str]:
    """Versions of python, sufia, mujoco and the recording libraries (those installed)."""
    return dict(_installed_versions(extra_distributions))


@cache  # read once per process: each metadata.version parses a METADATA file (~5 ms a trial in all)
def _installed_versions(extra_distributions: tuple[str, ...]) -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in ("sufia", "mujoco", "numpy", "mcap", "rosbags", "pydantic", "sqlalchemy", *extra_distributions):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


# The vector extensions that choose numerical kernels at run time (OpenBLAS's and numpy's: a small
# matrix product on an AVX-512 machine is not the same code as on an AVX2 one, and its last bit can
# differ), so a trial replays bit for bit only on a machine where these are the same.
_KERNEL_FEATURES = ("AVX512F", "AVX2", "FMA3", "AVX", "ASIMD", "SVE")


@cache
def floating_point_platform() -> str:
    """The CPU architecture and its kernel-choosing vector extensions, e.g. "x86_64 AVX2 FMA3 AVX"."""
    features = _cpu_features()
    return " ".join([platform.machine() or "unknown", *(name for name in _KERNEL_FEATURES if features.get(name))])


def _cpu_features() -> dict[str, bool]:
    """numpy's run-time CPU feature flags (its kernels are chosen by them)."""
    for module in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):  # numpy 2, numpy 1
        try:
            return dict(importlib.import_module(module).__cpu_features__)
        except (ImportError, AttributeError):
            continue
    return {}


def current_host() -> str:
    return platform.node()


def current_operator(given: str | None = None) -> str:
    """The operator named by the caller, else the OS user."""
    if given:
        return given
    try:
        return getpass.getuser()
    except (KeyError, OSError):
        return "unknown"


def utc_now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds").replace("+00:00", "Z")
