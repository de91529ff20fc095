"""Kernel confinement of a code worker, applied in the worker before any generated code runs.

In this order: an empty environment and a working directory it cannot use; every descriptor
closed but its socket to the evaluator; not dumpable (no ptrace, no /proc/PID/mem from a
neighbour); rlimits (address space, CPU seconds, no file growth, no new descriptors, no new
processes, no core files); then a seccomp filter that allows what computing and the socket need
and nothing else: opening files, sockets, exec, fork and clone, ptrace and the like fail with
EPERM or kill the worker. The filter is an allow-list, so a system call nobody thought of fails.

:func:`seccomp_status` says whether the filter can be had here; without it the worker still gets
everything else, and the caller decides whether that is enough (see sufia.planner.sandbox_process).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import resource
import signal
import sys
from dataclasses import dataclass

PR_SET_PDEATHSIG = 1
PR_SET_DUMPABLE = 4
PROT_EXEC = 0x4

# Allowed as they are: memory, time, signals, the socket, exit.
_ALLOWED_SYSCALLS = (
    "read", "write", "readv", "writev", "recvfrom", "sendto", "recvmsg", "sendmsg", "poll", "ppoll",
    "select", "pselect6", "close", "fstat", "lseek", "fcntl", "brk", "munmap", "mremap", "madvise",
    "futex", "set_robust_list", "rt_sigaction", "rt_sigprocmask", "rt_sigreturn", "sigaltstack",
    "getpid", "gettid", "getuid", "geteuid", "getgid", "getegid", "getrusage", "sysinfo",
    "clock_gettime", "clock_getres", "gettimeofday", "time", "nanosleep", "clock_nanosleep",
    "sched_yield", "getrandom", "restart_syscall", "exit", "exit_group",
)
# Escapes and introspection of other processes: the worker is killed on the spot.
_KILLING_SYSCALLS = (
    "execve", "execveat", "ptrace", "process_vm_readv", "process_vm_writev", "personality",
    "seccomp", "bpf", "userfaultfd", "perf_event_open", "kexec_load", "init_module", "finit_module",
)


@dataclass(frozen=True)
class Limits:
    """The rlimits of one worker."""

    memory_bytes: int = 1 << 30  # address space on top of what the pre-imported worker maps
    cpu_seconds: int = 120  # over the worker's life; the evaluator's per-block deadline comes first


def seccomp_status() -> tuple[bool, str]:
    """(available, why not): libseccomp through pyseccomp, and a kernel with seccomp filters."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as status:
            if not any(line.startswith("Seccomp_filters:") or line.startswith("Seccomp:") for line in status):
                return False, "the kernel has no seccomp support"
    except OSError:
        return False, "the kernel has no seccomp support (no /proc/self/status)"
    try:
        import pyseccomp  # noqa: F401
    except (ImportError, RuntimeError, OSError) as error:
        return False, f"libseccomp or pyseccomp is missing ({error})"
    return True, ""


def confine(keep_fd: int, empty_dir: str, limits: Limits, use_seccomp: bool) -> str | None:
    """Confine the calling process; returns None when seccomp is on, else why it is not."""
    os.environ.clear()
    os.chdir(empty_dir)
    die_with_parent()
    _libc_prctl(PR_SET_DUMPABLE, 0)
    for stream in (sys.stdin, sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            stream.flush()
    os.closerange(0, keep_fd)
    os.closerange(keep_fd + 1, _max_fd())
    sys.stdin = sys.stdout = sys.stderr = _Discard()  # warnings and such go nowhere, not to a closed fd
    _set_rlimits(keep_fd, limits)
    if not use_seccomp:
        return "seccomp was not asked for"
    try:
        _install_seccomp()
    except Exception as error:  # noqa: BLE001 - any failure means: not confined by seccomp
        return f"the seccomp filter could not be installed ({type(error).__name__}: {error})"
    return None


def _set_rlimits(keep_fd: int, limits: Limits) -> None:
    vm_bytes = _address_space_bytes()
    resource.setrlimit(resource.RLIMIT_AS, (vm_bytes + limits.memory_bytes,) * 2)
    resource.setrlimit(resource.RLIMIT_CPU, (limits.cpu_seconds, limits.cpu_seconds + 1))
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    resource.setrlimit(resource.RLIMIT_NOFILE, (keep_fd + 1, keep_fd + 1))
    resource.setrlimit(resource.RLIMIT_NPROC, (0, 0))


_prepared = None  # the filter, built once in the fork server; each forked worker only loads it


def prepare_seccomp() -> None:
    """Build the filter now (a few milliseconds), so that a worker forked later only loads it."""
    global _prepared
    _prepared = _build_seccomp()


def _build_seccomp():
    import pyseccomp as seccomp

    sandbox = seccomp.SyscallFilter(seccomp.ERRNO(errno.EPERM))
    for name in _ALLOWED_SYSCALLS:
        _add(sandbox, seccomp.ALLOW, name)
    # Memory may be mapped and protected, never made executable (no code from data).
    for name in ("mmap", "mprotect"):
        _add(sandbox, seccomp.ALLOW, name, seccomp.Arg(2, seccomp.MASKED_EQ, PROT_EXEC, 0))
    # getrlimit only: prlimit64 on itself without a new limit.
    _add(sandbox, seccomp.ALLOW, "prlimit64", seccomp.Arg(0, seccomp.EQ, 0), seccomp.Arg(2, seccomp.EQ, 0))
    for name in _KILLING_SYSCALLS:
        _add(sandbox, seccomp.KILL_PROCESS, name)
    return sandbox


def _install_seccomp() -> None:
    (_prepared or _build_seccomp()).load()


def _add(sandbox, action: int, name: str, *args) -> None:
    # A call this kernel or architecture does not have: nothing to allow or kill.
    with contextlib.suppress(OSError, ValueError, RuntimeError):
        sandbox.add_rule(action, name, *args)


def _address_space_bytes() -> int:
    try:
        with open("/proc/self/statm", "rb") as statm:
            return int(statm.read().split()[0]) * resource.getpagesize()
    except (OSError, IndexError, ValueError):
        return 0


def _max_fd() -> int:
    soft, _hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    return soft if soft != resource.RLIM_INFINITY and soft < 1 << 20 else 1 << 16


_libc = ctypes.CDLL(None, use_errno=True)


def _libc_prctl(option: int, value: int) -> None:
    _libc.prctl(option, value, 0, 0, 0)


def die_with_parent() -> None:
    """Have the kernel SIGKILL this process when its parent dies (Linux PR_SET_PDEATHSIG)."""
    _libc_prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


class _Discard:
    """A text stream that drops what is written to it."""

    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        return None

    def read(self, *_args) -> str:
        return ""

    readline = read

    def isatty(self) -> bool:
        return False
