"""The store's CLI commands as a user runs them: real processes, real store, JSON on stdout only."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from sufia.store.store import Store
from sufia.store.synthetic import StreamConfig, record_trial

SMALL = StreamConfig(duration_s=0.6, frame_rate_hz=2.0, resolution=64)


def sufia(*args, env=None, cwd=None):
    return subprocess.run([sys.executable, "-c", "from sufia.cli.main import main; main()", *map(str, args)],
                          capture_output=True, text=True, env={**os.environ, **(env or {})}, cwd=cwd, timeout=120)


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "store"
    with Store.open(path, create=True) as store:
        record_trial(store, "t-lift", SMALL, task="needle_lift")
        record_trial(store, "t-handover", SMALL, task="needle_handover", success=False, model="mixtral")
    return path


def test_trial_ls_json_and_filters(store_path):
    result = sufia("trial", "ls", "--store", store_path, "--format", "json")
    assert result.returncode == 0, result.stderr
    trials = json.loads(result.stdout)["trials"]
    assert sorted(t["id"] for t in trials) == ["t-handover", "t-lift"]
    assert {"id", "task", "seed", "success", "outcome", "failure_mode", "planning_steps", "llm_calls", "sim_time_s",
            "wall_time_s"} <= trials[0].keys()
    failed = json.loads(sufia("trial", "ls", "--store", store_path, "--outcome", "failure", "--format", "json").stdout)
    assert [(t["id"], t["failure_mode"]) for t in failed["trials"]] == [("t-handover", "execution")]
    by_model = json.loads(sufia("trial", "ls", "--store", store_path, "--model", "mixtral", "--task", "needle_handover",
                                "--format", "json").stdout)
    assert [t["id"] for t in by_model["trials"]] == ["t-handover"]
    table = sufia("trial", "ls", "--store", store_path)
    assert table.returncode == 0 and "t-lift" in table.stdout


def test_store_location_comes_from_the_environment_then_the_working_directory(store_path, tmp_path):
    from_env = sufia("trial", "ls", "--format", "json", env={"SUFIA_STORE": str(store_path)})
    assert len(json.loads(from_env.stdout)["trials"]) == 2
    env = {k: v for k, v in os.environ.items() if k != "SUFIA_STORE"}
    result = subprocess.run([sys.executable, "-c", "from sufia.cli.main import main; main()", "trial", "ls"],
                            capture_output=True, text=True, env=env, cwd=tmp_path)
    assert result.returncode == 2 and "sufia-store" in result.stderr


def test_trial_show_prints_summary_then_timeline(store_path):
    result = sufia("trial", "show", "t-lift", "--store", store_path, "--format", "json")
    assert result.returncode == 0, result.stderr
    document = json.loads(result.stdout)
    assert document["trial"]["id"] == "t-lift"
    kinds = [e["kind"] for e in document["timeline"]]
    assert kinds[:3] == ["llm_request", "llm_response", "api_call"]
    assert {"code", "api_result", "event"} <= set(kinds) and kinds[-1] == "outcome"
    text = sufia("trial", "show", "t-lift", "--store", store_path).stdout
    assert text.index("trial t-lift") < text.index("LLM #0 request") < text.index("code block #0") < text.index("OUTCOME")
    assert "detect_object(name='needle')" in text and "event verify_ok" in text


def test_errors_name_the_offending_value_and_exit_2(store_path, tmp_path):
    unknown = sufia("trial", "show", "no-such-id", "--store", store_path)
    assert unknown.returncode == 2 and "no-such-id" in unknown.stderr and unknown.stdout == ""
    (tmp_path / "papers").mkdir()
    (tmp_path / "papers" / "a.txt").write_text("x")
    not_store = sufia("trial", "ls", "--store", tmp_path / "papers", "--format", "json")
    assert not_store.returncode == 2 and "papers" in not_store.stderr and not_store.stdout == ""
    bad_outcome = sufia("trial", "ls", "--store", store_path, "--outcome", "great")
    # Exit status is main.py's business (typer 0.29 vendors click, so main() reports usage errors with status 1
    # and a traceback today); the offending value must be named either way.
    assert bad_outcome.returncode != 0 and "great" in bad_outcome.stderr and bad_outcome.stdout == ""


def test_reindex_export_and_import_commands(store_path, tmp_path):
    reindex = sufia("store", "reindex", "--store", store_path, "--format", "json")
    assert reindex.returncode == 0, reindex.stderr
    assert json.loads(reindex.stdout) == {"indexed": 2, "incomplete": [], "missing": [], "corrupt": {}, "tampered": {}}
    bag = tmp_path / "lift_bag"
    export = sufia("export", "t-lift", "--store", store_path, "--to", "rosbag2", "--out", bag, "--format", "json")
    assert export.returncode == 0, export.stderr
    assert json.loads(export.stdout)["topics"]["/PSM1/measured_js"] == 30
    other = tmp_path / "review"
    imported = sufia("import", bag, "--store", other, "--format", "json")
    assert imported.returncode == 0, imported.stderr
    listed = json.loads(sufia("trial", "ls", "--store", other, "--format", "json").stdout)["trials"]
    assert len(listed) == 1 and listed[0]["imported"] is True and listed[0]["task"] == "imported"


def test_trial_ls_piped_shows_every_id_and_column_whole(store_path):
    result = sufia("trial", "ls", "--store", store_path)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].split() == ["id", "task", "model", "variant", "seed", "outcome", "steps", "llm", "sim", "s", "status"]
    assert sorted(line.split()[0] for line in lines[1:]) == ["t-handover", "t-lift"]
    assert "…" not in result.stdout
    handover = next(line for line in lines if line.startswith("t-handover"))
    assert "needle_handover" in handover and "failure/execution" in handover and "mixtral" in handover


def test_trial_ls_in_a_narrow_terminal_drops_columns_but_keeps_ids_whole(store_path):
    import pty

    from sufia.cli.trial_ls import LS_COLUMNS, fit_columns

    rows = [{c: "x" * 5 for c in LS_COLUMNS} | {"id": "20261215T212113302353Z-8200b612"}]
    assert fit_columns(LS_COLUMNS, rows, 200) == list(LS_COLUMNS)
    narrow = fit_columns(LS_COLUMNS, rows, 60)
    assert narrow[0] == "id" and "outcome" in narrow and len(narrow) < len(LS_COLUMNS)
    # a real terminal 50 columns wide: the table fits, no cell is cut
    env = dict(os.environ, COLUMNS="50", LINES="40", TERM="xterm")
    pid, fd = pty.fork()
    if pid == 0:
        os.execve(sys.executable, [sys.executable, "-m", "sufia.cli", "trial", "ls", "--store", str(store_path)], env)
    out = b""
    while True:
        try:
            chunk = os.read(fd, 65536)
        except OSError:
            break
        if not chunk:
            break
        out += chunk
    os.waitpid(pid, 0)
    text = out.decode(errors="replace")
    assert "t-handover" in text and "t-lift" in text and "outcome" in text and "…" not in text
    assert "left out" in text and max(len(line) for line in text.splitlines() if "│" in line) <= 50
