"""The CLI starts without its heavy dependencies: a command imports the simulator, perception,
plotting or LLM clients only when it runs, so `sufia --help` and `sufia trial ls` answer at once.
Checked as behaviour (which modules a real process has loaded), not as a timing."""

from __future__ import annotations

import json
import subprocess
import sys

# Run the real entry point, then report the loaded modules on stderr's last line.
WRAPPER = """
import json, sys
from sufia.cli.main import main
sys.argv = ["sufia", *json.loads(sys.argv[1])]
try:
    main()
except SystemExit as exc:
    code = exc.code
else:
    code = 0
print(json.dumps({"code": code, "modules": sorted(sys.modules)}), file=sys.stderr)
"""

SIMULATION_AND_ANALYSIS = ("mujoco", "numpy", "scipy", "skimage", "cv2", "matplotlib", "openai", "anthropic", "jinja2",
                           "sufia.sim", "sufia.perception", "sufia.planner", "sufia.records")


def loaded_modules(*args: str, cwd) -> tuple[int, str, set[str]]:
    done = subprocess.run([sys.executable, "-c", WRAPPER, json.dumps(list(args))], capture_output=True, text=True,
                          cwd=cwd, timeout=60)
    report = json.loads(done.stderr.strip().splitlines()[-1])
    return report["code"], done.stdout, set(report["modules"])


def heavy(modules: set[str], names=SIMULATION_AND_ANALYSIS) -> list[str]:
    return sorted(m for m in modules if any(m == n or m.startswith(n + ".") for n in names))


def test_help_imports_neither_the_simulator_nor_the_store(tmp_path):
    code, stdout, modules = loaded_modules("--help", cwd=tmp_path)
    assert code == 0 and "trial" in stdout and "replay" in stdout
    assert heavy(modules, SIMULATION_AND_ANALYSIS + ("sqlalchemy", "pydantic", "rich.markdown")) == []


def test_trial_ls_reads_the_index_without_the_simulator(tmp_path):
    from sufia.store.store import Store

    Store.open(tmp_path / "store", create=True).close()
    code, stdout, modules = loaded_modules("trial", "ls", "--store", str(tmp_path / "store"), "--format", "json",
                                           cwd=tmp_path)
    assert code == 0 and json.loads(stdout) == {"trials": []}
    assert "sufia.store.listing" in modules  # it did read the store's index
    # A store's own SQLite index is read with sqlite3 alone (store/listing.py): no SQLAlchemy.
    assert heavy(modules, SIMULATION_AND_ANALYSIS + ("sqlalchemy", "sufia.store.index")) == []
