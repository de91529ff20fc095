"""Imported by the worker pool's fork server only, last of WORKER_PRELOAD (sufia/cli/workers.py).

The fork server dies with the process that started it (Linux PR_SET_PDEATHSIG), and each worker
with the fork server (workers._start_worker), so a SIGKILLed driver takes its running trials with
it at once: a resumed sweep would otherwise run them again.

Then the one-time work of a process's first trial that forked workers can share
(sufia/worker_preload.warm_up), so a worker's first trial finds it done. Nothing here opens a
file, a GL context or a thread.
"""

from __future__ import annotations

import sys

from sufia.planner.sandbox_confine import die_with_parent
from sufia.worker_preload import warm_up

if sys.platform.startswith("linux"):
    die_with_parent()
warm_up()
