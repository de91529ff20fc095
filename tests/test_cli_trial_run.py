"""`sufia trial run` as a user runs it: a real process, JSON alone on stdout, progress on stderr."""

import json
import subprocess
import sys

KEYS = {"id", "task", "seed", "variant", "model", "success", "outcome", "failure_mode", "planning_steps",
        "llm_calls", "sim_time_s", "wall_time_s"}


def _sufia(*args, cwd):
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=600)


def test_trial_run_json_as_documented(tmp_path):
    done = _sufia("trial", "run", "--task", "needle_lift", "--model", "reference", "--trials", "3", "--seed", "1",
                  "--format", "json", "--workers", "2", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    document = json.loads(done.stdout)  # nothing but the document on stdout
    trials = document["trials"]
    assert [t["seed"] for t in trials] == [1, 2, 3] and all(set(t) == KEYS for t in trials)
    assert document["summary"]["n"] == 3 and document["summary"]["successes"] == sum(t["success"] for t in trials)
    # Recorded into the default store in the working directory, and listed there.
    listed = json.loads(_sufia("trial", "ls", "--format", "json", cwd=tmp_path).stdout)["trials"]
    assert sorted(t["id"] for t in listed) == sorted(t["id"] for t in trials)
    # The same worker pool replays a batch: every trial identical, each report once.
    replayed = _sufia("replay", "--where", "task=needle_lift", "--workers", "2", "--format", "json", cwd=tmp_path)
    assert replayed.returncode == 0, replayed.stderr
    reports = json.loads(replayed.stdout)["replays"]
    assert sorted(r["original_id"] for r in reports) == sorted(t["id"] for t in trials)
    assert all(r["identical"] for r in reports) and replayed.stderr.count("replayed ") == 3


def test_trial_run_rejects_bad_input_with_a_clear_message(tmp_path):
    for args, expected in [(("--task", "suturing"), "valid: needle_handover"), (("--variant", "N9"), "N1, N2, N3, N4, N5"),
                           (("--model", "gpt-5"), "unknown model 'gpt-5'"), (("--perturb", "{oops"), "--perturb must be a JSON object")]:
        done = _sufia("trial", "run", *args, cwd=tmp_path)
        assert done.returncode == 2 and expected in done.stderr and "Traceback" not in done.stderr, (args, done.stderr)
    assert not (tmp_path / "sufia-store" / "trials").exists() or not any((tmp_path / "sufia-store" / "trials").iterdir())
