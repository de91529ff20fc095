"""Where a `sufia trial run` process's start-up goes, as whole processes: prints JSON (one run on a
shared machine: quote medians and ratios, not absolute times).

    python bench/startup.py [--repeat 3] [--task needle_lift] [--cli-only] [--baseline DIR]

Each figure is the CPU (user+sys, the process and the children it waited for) and wall time of a
real process, the median of --repeat runs:
- ``floor``: a bare interpreter; python + numpy + mujoco; and those plus one EGL renderer frame
  (the GL context), which any trial process pays;
- ``cli``: `sufia --help` and `sufia trial ls --format json` over 10,000 trials (both answered before typer
  is imported, cli/fast_path.py), `sufia trial --help` (typer's) and `sufia report` over 12 trials; with
  ``--baseline DIR`` (another checkout's root, put first on PYTHONPATH) the same commands of that tree,
  interleaved run by run with this one's, as ``cli_baseline``;
- ``trial_run``: `sufia trial run --trials 1` and `--trials 2`; one trial's marginal CPU is their
  difference, and start-up is the first less that;
- ``code_sandbox_cpu_s``: the code sandbox's fork server (its own interpreter, numpy and warm-up);
- ``imports``: one `--trials 1` process under PYTHONPROFILEIMPORTTIME, the import time by top-level
  package (sufia by subpackage), largest first. The interpreter's import timer adds overhead, so
  these sum to more than they cost untimed; use them as proportions.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

PYTHON = sys.executable
SUFIA = [PYTHON, "-m", "sufia.cli"]
FIRST_FRAME = """
import mujoco
model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=".1"/></worldbody></mujoco>')
data = mujoco.MjData(model)
renderer = mujoco.Renderer(model, 240, 320)
renderer.update_scene(data)
renderer.render()
"""
SANDBOX_SERVER = """
import resource
from sufia.planner.sandbox_server import ForkServer
server = ForkServer()
server.ready()
server.close()
used = resource.getrusage(resource.RUSAGE_CHILDREN)
print(used.ru_utime + used.ru_stime)
"""


def measure(command: list[str], env: dict[str, str], cwd: str) -> tuple[float, float, str]:
    """(CPU s of the process and its waited-for children, wall s, stdout) of one run."""
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, cwd=cwd, text=True)
    stdout = process.stdout.read() if process.stdout else ""
    _pid, status, usage = os.wait4(process.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(command)} exited {os.waitstatus_to_exitcode(status)}")
    return usage.ru_utime + usage.ru_stime, wall, stdout


def median_of(repeat: int, command: list[str], env: dict[str, str], cwd: str) -> dict:
    runs = [measure(command, env, cwd) for _ in range(repeat)]
    return {"cpu_s": round(statistics.median(r[0] for r in runs), 3), "wall_s": round(statistics.median(r[1] for r in runs), 3)}


def cli_commands(tmp: str) -> dict[str, list[str]]:
    """The CLI commands timed, on stores made here: 10,000 synthetic index rows, and 12 recorded trials."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ls import fill

    from sufia.store.store import Store
    from sufia.store.synthetic import StreamConfig, record_trial

    listing, reported = Path(tmp) / "ls-10k", Path(tmp) / "report-12"
    fill(listing, 10_000, None)
    with Store.open(reported, create=True) as store:
        for i in range(12):
            record_trial(store, f"t{i:02d}", StreamConfig(duration_s=0.6, frame_rate_hz=2.0, resolution=64),
                         task=("needle_lift", "needle_handover")[i % 2], success=i % 3 != 0)
    return {"help": [*SUFIA, "--help"], "trial_help": [*SUFIA, "trial", "--help"],
            "trial_ls_json_10k": [*SUFIA, "trial", "ls", "--store", str(listing), "--format", "json"],
            "report_12": [*SUFIA, "report", "--store", str(reported)]}


def cli_times(commands: dict[str, list[str]], repeat: int, env: dict[str, str], cwd: str,
              baseline: str | None) -> dict:
    """Median CPU and wall of each command; with a baseline tree, its runs alternate with this tree's."""
    trees = {"cli": env}
    if baseline:
        trees["cli_baseline"] = {**env, "PYTHONPATH": os.pathsep.join(filter(None, [baseline, env.get("PYTHONPATH")]))}
    samples: dict[str, dict[str, list]] = {tree: {name: [] for name in commands} for tree in trees}
    for _ in range(repeat):
        for name, command in commands.items():
            for tree, tree_env in trees.items():
                samples[tree][name].append(measure(command, tree_env, cwd))
    return {tree: {name: {"cpu_s": round(statistics.median(r[0] for r in runs), 3),
                          "wall_s": round(statistics.median(r[1] for r in runs), 3)} for name, runs in by_name.items()}
            for tree, by_name in samples.items()}


def import_split(command: list[str], env: dict[str, str], cwd: str, top: int = 16) -> dict:
    done = subprocess.run(command, capture_output=True, text=True, env={**env, "PYTHONPROFILEIMPORTTIME": "1"}, cwd=cwd)
    by_package: Counter[str] = Counter()
    for line in done.stderr.splitlines():
        match = re.match(r"import time:\s+(\d+) \|\s+\d+ \|\s*(\S+)", line)
        if match:
            name = match[2]
            parts = name.split(".")
            by_package[".".join(parts[:2]) if parts[0] == "sufia" else parts[0]] += int(match[1])
    total = sum(by_package.values())
    return {"total_s": round(total / 1e6, 3),
            "largest_s": {name: round(us / 1e6, 3) for name, us in by_package.most_common(top)}}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--task", default="needle_lift")
    parser.add_argument("--cli-only", action="store_true", help="only the floor and the CLI commands, no trials")
    parser.add_argument("--baseline", help="another checkout's root: its CLI commands, interleaved with this tree's")
    args = parser.parse_args()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    report: dict = {"note": "one run on a shared machine: compare medians and ratios", "repeat": args.repeat,
                    "load_average_1min": {"start": round(os.getloadavg()[0], 2)}}
    with tempfile.TemporaryDirectory() as tmp:
        report["floor"] = {
            "python": median_of(args.repeat, [PYTHON, "-c", "pass"], env, tmp),
            "python_numpy_mujoco": median_of(args.repeat, [PYTHON, "-c", "import numpy, mujoco"], env, tmp),
            "python_numpy_mujoco_egl_frame": median_of(args.repeat, [PYTHON, "-c", FIRST_FRAME], env, tmp),
        }
        report.update(cli_times(cli_commands(tmp), args.repeat, env, tmp, args.baseline))
        if args.cli_only:
            report["load_average_1min"]["end"] = round(os.getloadavg()[0], 2)
            print(json.dumps(report, indent=2))
            return
        runs = {}
        for trials in (1, 2):
            command = [*SUFIA, "trial", "run", "--task", args.task, "--trials", str(trials), "--store",
                       str(Path(tmp) / f"store{trials}"), "--format", "json"]
            samples = [measure(command, env, tmp) for _ in range(args.repeat)]
            runs[trials] = {"cpu_s": round(statistics.median(s[0] for s in samples), 3),
                            "wall_s": round(statistics.median(s[1] for s in samples), 3),
                            "trial_wall_s": [t["wall_time_s"] for t in json.loads(samples[-1][2])["trials"]]}
        per_trial = runs[2]["cpu_s"] - runs[1]["cpu_s"]
        report["trial_run"] = {"task": args.task, "trials_1": runs[1], "trials_2": runs[2],
                               "one_trial_cpu_s": round(per_trial, 3),
                               "startup_cpu_s": round(runs[1]["cpu_s"] - per_trial, 3)}
        try:
            sandbox = [float(measure([PYTHON, "-c", SANDBOX_SERVER], env, tmp)[2]) for _ in range(args.repeat)]
            report["code_sandbox_cpu_s"] = round(statistics.median(sandbox), 3)
        except SystemExit as failed:  # no seccomp here, or a tree whose sandbox differs
            report["code_sandbox_cpu_s"] = None
            report["code_sandbox_error"] = str(failed)
        report["imports"] = import_split([*SUFIA, "trial", "run", "--task", args.task, "--store", str(Path(tmp) / "imports"),
                                          "--format", "json"], env, tmp)
    report["load_average_1min"]["end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
