"""Imported by the worker pool's fork server only, last of WORKER_PRELOAD (sufia/cli/workers.py).

The fork server dies with the process that started it (Linux PR_SET_PDEATHSIG), and each worker
with the fork server (workers._start_worker), so a SIGKILLed driver takes its running trials with
it at once: a resumed sweep would otherwise run them again.

Then the one-time work of a process's first trial that forked workers can share
(sufia/worker_preload.warm_up), so a worker's first trial finds it done, and the code sandbox's
template server, whose warm clones the workers' trials use instead of each starting an interpreter
(sufia/planner/sandbox_server.py). Nothing here opens a file, a GL context or a thread; the
template is a process of its own, started with no environment. Last, the preloaded objects are
frozen (gc.freeze), as the gc documentation advises before forking workers.

That work runs on the driver's ``sys.path``, the one every worker gets: the plugin scan is kept
per path (sufia/plugins.py), and on the fork server's own path (``-c``'s ``''`` first, not the
driver's script directory) each worker's first trial scanned again. The driver sends its path to
the fork server, but before Python 3.12.8 / 3.13.1 the fork server ignores it (CPython gh-117378);
it is taken here from the fork server's ``main`` call, as later versions apply it themselves.
"""

from __future__ import annotations

import gc
import sys
from multiprocessing import forkserver
from types import FrameType

from sufia.planner.sandbox_confine import die_with_parent
from sufia.planner.sandbox_server import start_template
from sufia.worker_preload import warm_up


def _driver_sys_path() -> list[str] | None:
    """The ``sys_path`` argument of the multiprocessing.forkserver.main call importing this module."""
    frame: FrameType | None = sys._getframe(1)
    while frame is not None:
        if frame.f_code is forkserver.main.__code__:
            path = frame.f_locals.get("sys_path")
            return list(path) if isinstance(path, list) else None
        frame = frame.f_back
    return None


if sys.platform.startswith("linux"):
    die_with_parent()
_path = _driver_sys_path()
if _path is not None:
    sys.path[:] = _path
warm_up()
start_template()
# What the preload made is kept for good: moved out of the collector's generations, it is no longer
# walked by a worker's full collections (~155,000 objects, ~0.07 CPU-s each, and each one wrote the
# pages it shares with the fork server, copying them: a worker's first cell paid ~0.1 CPU-s for it).
gc.collect()
gc.freeze()
