"""Comparisons a user can trust, through real processes and real loopback servers: an endpoint that
fails is an infrastructure outcome (never a model failure), a streamed answer is recorded like a
plain one, every table row is one configuration, and the paper's error taxonomy is counted."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from chat_server import ChatServer, Reply, Respond
from trial_helpers import reference_answer

from sufia.records import LLMResponse
from sufia.store.store import Store


def sufia(*args: str, store: Path, models: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "SUFIA_STORE": str(store), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "OPENAI_API_KEY": "sk-loopback"}
    if models is not None:
        env["SUFIA_MODELS"] = str(models)
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], capture_output=True, text=True, env=env,
                          timeout=timeout)


def models_file(tmp_path: Path, base_url: str, name: str = "loopback", **parameters) -> Path:
    path = tmp_path / f"{name}.toml"
    extra = "".join(f"{key} = {json.dumps(value)}\n" for key, value in parameters.items())
    path.write_text(f'[models.{name}]\nprovider = "openai"\nmodel_id = "{name}"\nbase_url = "{base_url}"\n'
                    + (f"[models.{name}.parameters]\n{extra}" if extra else ""))
    return path


def closed_port_url() -> str:
    with ChatServer() as server:
        return server.base_url  # nothing listens there once the server has stopped


def responses(store: Path, trial_id: str) -> list[LLMResponse]:
    with Store.open(store) as opened:
        return [r for r in opened.read_trial(trial_id, sensors=False).records if isinstance(r, LLMResponse)]


# ---- an endpoint that cannot be used ----------------------------------------------------------

def test_a_closed_port_is_an_infrastructure_outcome_not_a_model_failure(tmp_path):
    store = tmp_path / "store"
    models = models_file(tmp_path, closed_port_url(), name="mixtral")  # as if Ollama were not running
    run = sufia("trial", "run", "--model", "mixtral", "--trials", "2", "--format", "json", store=store, models=models)
    assert run.returncode == 1, run.stderr
    document = json.loads(run.stdout)  # the JSON of the trials is still printed
    assert [t["outcome"] for t in document["trials"]] == ["error", "error"]
    assert all(t["failure_mode"] is None for t in document["trials"]), document
    # A refused connection is not retried: one recorded attempt a trial, its error kept (a wall-time bound
    # said the same thing, but failed on a loaded machine).
    for trial in document["trials"]:
        [answer] = responses(store, trial["id"])
        assert answer.attempts == 1 and "connection refused" in (answer.error or ""), answer
    assert all("connection refused" in t["reason"] for t in document["trials"])
    assert document["summary"]["n"] == 0 and document["summary"]["infrastructure_errors"] == 2
    assert "connection refused" in run.stderr and "Traceback" not in run.stderr

    listed = json.loads(sufia("trial", "ls", "--outcome", "error", "--format", "json", store=store).stdout)["trials"]
    assert sorted(t["id"] for t in listed) == sorted(t["id"] for t in document["trials"])

    # Reference trials of the same seeds, then the same scenarios "replayed" against the dead endpoint.
    reference = json.loads(sufia("trial", "run", "--trials", "2", "--format", "json", store=store).stdout)["trials"]
    replay = sufia("replay", reference[0]["id"], "--model", "mixtral", "--format", "json", store=store, models=models)
    assert replay.returncode == 1 and "ended by the infrastructure" in replay.stderr, replay.stderr
    [replayed] = json.loads(replay.stdout)["replays"]
    assert replayed["replay_outcome"] == "error"

    table = json.loads(sufia("report", "--format", "json", store=store).stdout)["tables"][0]
    [mixtral] = [row for row in table["rows"] if row["model"] == "mixtral"]
    assert (mixtral["n"], mixtral["planning_failures"], mixtral["success_rate"]) == (0, 0, None)
    assert mixtral["excluded"] == 3 and mixtral["excluded_causes"] == {"connection refused": 3}
    pairs = json.loads(sufia("report", "--compare", "reference", "mixtral", "--format", "json", store=store).stdout)
    overall = pairs["tables"][0]["rows"][-1]
    assert overall["pairs"] == 0 and overall["a_success_b_failure"] == 0
    assert overall["unpaired"]["excluded_causes"] == {"connection refused": 1}
    assert any("excluded: 1 (connection refused 1)" in note for note in pairs["tables"][0]["notes"])
    # Scenarios are linked by replay (parent_id): the mixtral originals are scenarios of their own.
    assert any("only A: 1, only B: 2" in note for note in pairs["tables"][0]["notes"])

    audit = sufia("audit", document["trials"][0]["id"], "--out", str(tmp_path / "audit.md"), store=store)
    assert audit.returncode == 0, audit.stderr
    text = (tmp_path / "audit.md").read_text()
    assert "error" in text and "connection refused" in text


def test_a_rejected_key_is_an_infrastructure_outcome(tmp_path):
    from chat_server import Status

    store = tmp_path / "store"
    with ChatServer([Status(401, "invalid api key")] * 3) as server:
        run = sufia("trial", "run", "--model", "loopback", "--format", "json", store=store,
                    models=models_file(tmp_path, server.base_url))
        asked = len(server.chat_requests)
    assert run.returncode == 1 and asked == 1
    [trial] = json.loads(run.stdout)["trials"]
    assert trial["outcome"] == "error" and trial["reason"].startswith("infrastructure error (HTTP 401)")


# ---- streaming --------------------------------------------------------------------------------

def test_a_streaming_server_gives_a_trial_recorded_like_a_plain_one(tmp_path):
    store = tmp_path / "store"
    ids = {}
    for stream in (False, True):
        with ChatServer([Respond(reference_answer)] * 12) as server:
            models = models_file(tmp_path, server.base_url, name="streamer" if stream else "plain",
                                 **({"stream": True} if stream else {}))
            run = sufia("trial", "run", "--model", "streamer" if stream else "plain", "--seed", "4", "--format", "json",
                        store=store, models=models)
            assert all(bool(r.body.get("stream")) == stream for r in server.chat_requests)
        assert run.returncode == 0, run.stderr
        [trial] = json.loads(run.stdout)["trials"]
        assert trial["outcome"] == "success", trial
        ids[stream] = trial["id"]
    plain, streamed = responses(store, ids[False]), responses(store, ids[True])
    assert [r.text for r in streamed] == [r.text for r in plain]
    assert [r.finish_reason for r in streamed] == [r.finish_reason for r in plain] == ["stop"] * len(plain)
    assert [r.usage for r in streamed] == [r.usage for r in plain]  # the server sent usage in the last chunk
    assert all(r.fingerprint == "fp_sufia_chat_server" for r in streamed)
    assert all(r.stream_chunks and r.stream_chunks > 3 for r in streamed)
    assert all(r.time_to_first_token_s is not None and r.time_to_first_token_s <= r.latency_s for r in streamed)
    assert all(r.stream_chunks is None for r in plain)
    with Store.open(store) as opened:  # the trial's model fingerprint is the server's system_fingerprint
        assert {opened.index_row(i)["header"]["model"]["fingerprint"] for i in ids.values()} == {"fp_sufia_chat_server"}
    # The streamed trial replays exactly from its recording, like any other.
    replay = sufia("replay", ids[True], store=store)
    assert replay.returncode == 0 and "identical" in replay.stdout, replay.stdout + replay.stderr


# ---- one configuration per row ----------------------------------------------------------------

def test_rows_are_configurations_and_a_scenario_counts_once_per_row(tmp_path):
    store = tmp_path / "store"
    originals = json.loads(sufia("trial", "run", "--trials", "2", "--seed", "0", "--format", "json", store=store).stdout)["trials"]
    instruction = tmp_path / "instruction.txt"
    instruction.write_text("Pick up the needle and lift it at least 3 cm above the table.")
    # One process replays both originals (--where takes originals only, never replays).
    for change in (("--perception", "color"), ("--prompt", str(instruction))):
        batch = sufia("replay", "--where", "task=needle_lift", *change, "--format", "json", store=store)
        assert batch.returncode == 0, batch.stderr
        assert sorted(r["original_id"] for r in json.loads(batch.stdout)["replays"]) == sorted(o["id"] for o in originals)
    # The same counterfactual twice: the repeat must not count the scenario twice.
    assert sufia("replay", originals[0]["id"], "--perception", "color", store=store).returncode == 0

    table = json.loads(sufia("report", "--format", "json", store=store).stdout)["tables"][0]
    rows = {(row["perception"], row["prompt"]): row for row in table["rows"]}
    assert len(rows) == 3, rows.keys()
    default_prompt = [k for k in rows if k[0] == "sim-segmentation" and "+" not in k[1]]
    custom_prompt = [k for k in rows if "+" in k[1]]
    assert len(default_prompt) == 1 and len(custom_prompt) == 1
    assert ("color", default_prompt[0][1]) in rows
    assert all(row["n"] == 2 for row in rows.values()), {k: r["n"] for k, r in rows.items()}
    assert any("1 repeated trial(s) of a scenario" in note for note in table["notes"])
    assert any(instruction.read_text() in note for note in table["notes"])  # the prompt legend

    by_prompt = json.loads(sufia("report", "--by", "prompt", "--format", "json", store=store).stdout)["tables"][0]
    assert by_prompt["name"] == "by_prompt" and len(by_prompt["rows"]) == 3
    by_perception = json.loads(sufia("report", "--by", "perception", "--format", "json", store=store).stdout)["tables"][0]
    assert sorted((r["perception"], r["n"]) for r in by_perception["rows"]) == [
        ("color", 2), ("sim-segmentation", 2), ("sim-segmentation", 2)]

    pairs = json.loads(sufia("report", "--compare", "perception:sim-segmentation", "perception:color", "--format", "json",
                             store=store).stdout)["tables"][0]
    # Each scenario has originals (and prompt replays) on side A: the earliest of each pairs with its colour replay.
    assert pairs["rows"][-1]["pairs"] == 2 and pairs["rows"][-1]["unpaired"]["only_a"] == 0


# ---- the paper's LLM comparison ---------------------------------------------------------------

WEAK_MODEL_MISTAKES = [
    # detect_object prints and returns None; the classic mistake of the paper
    "Plan: find the needle.\n```python\nneedle = detect_object('needle')\nx = needle[0]\n```",
    # millimetres for metres
    "Plan: move above it.\n```python\nmove_gripper(0, [[10.0, 0.0, 50.0]])\n```",
    # a name that was never defined
    "Plan: move to it.\n```python\nmove_gripper(0, [[needle_x, 0.0, 0.05]])\n```",
    # does not parse
    "Plan: move.\n```python\nmove_gripper(0, [[0.01, 0.0, 0.05]]\n```",
    # refused by the sandbox
    "Plan: look at the files.\n```python\nimport os\nprint(os.listdir('/'))\n```",
]


def test_the_error_taxonomy_counts_a_weak_models_five_mistakes(tmp_path):
    store = tmp_path / "store"
    with ChatServer([Reply(text) for text in WEAK_MODEL_MISTAKES]) as server:
        run = sufia("trial", "run", "--model", "weak", "--format", "json", store=store,
                    models=models_file(tmp_path, server.base_url, name="weak"))
    assert run.returncode == 0, run.stderr  # the model failed; the infrastructure did not
    [trial] = json.loads(run.stdout)["trials"]
    assert (trial["outcome"], trial["failure_mode"]) == ("failure", "planning")

    report = json.loads(sufia("report", "--by", "model", "--format", "json", store=store).stdout)
    [row] = report["tables"][0]["rows"]
    assert (row["model"], row["errors"], row["errors_per_trial"], row["error_limit_trials"]) == ("weak", 5, 5.0, 1)
    assert row["taxonomy"] == {
        "none_used": 1, "mm_for_m": 1, "undefined_name": 1, "syntax_error": 1, "sandbox_refusal": 1,
        "reach_error": 0, "no_code": 0, "other_exception": 0,
    }
    assert (row["verify_mismatches"], row["replans"]) == (0, 0)
    assert "None from detect_object used" in report["error_taxonomy_rule"]
    text = sufia("report", "--by", "model", "--format", "md", store=store).stdout
    assert "Errors / trial" in text and "millimetres for metres" in text


def test_replans_and_verify_mismatches_are_counted(tmp_path):
    """A needle moved mid-approach: the reference planner's verify catches it and it replans."""
    store = tmp_path / "store"
    moved = json.dumps({"kind": "move_object", "object": "needle", "trigger_distance": 0.03, "offset": [0.012, -0.01]})
    run = sufia("trial", "run", "--seed", "5", "--perturb", moved, "--format", "json", store=store)
    assert run.returncode == 0, run.stderr
    [row] = json.loads(sufia("report", "--by", "model", "--format", "json", store=store).stdout)["tables"][0]["rows"]
    assert row["verify_mismatches"] >= 1 and row["replans"] >= 1 and row["errors"] == 0


# ---- success criteria the model can know --------------------------------------------------------

LEGACY = Path(__file__).resolve().parent.parent / "fixtures" / "trials" / "v0.1.0"


def test_the_prompt_states_what_the_checker_needs_and_the_audit_shows_it_measured(tmp_path):
    store = tmp_path / "store"
    [trial] = json.loads(sufia("trial", "run", "--seed", "2", "--format", "json", store=store).stdout)["trials"]
    with Store.open(store) as opened:
        system = opened.read_trial(trial["id"], sensors=False).header.prompt.rendered_system
    environment = system[system.index("## 2. Environment"):system.index("## 3.")]
    assert "at least 0.020 m (20 mm) above the table surface" in environment  # the instruction says only "lift it"
    audit = sufia("audit", trial["id"], "--out", str(tmp_path / "audit.md"), store=store)
    assert audit.returncode == 0, audit.stderr
    text = (tmp_path / "audit.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| needle's lowest point above the table"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "≥ 20 mm" and cells[2].endswith(" mm") and float(cells[2].split()[0]) >= 20 and cells[3] == "yes"


def test_a_legacy_trial_replays_with_its_recorded_prompt(tmp_path):
    """Files recorded before the criteria were stated replay with the system prompt they recorded."""
    import shutil

    store = tmp_path / "store"
    shutil.copytree(LEGACY, store)
    assert sufia("store", "reindex", store=store).returncode == 0
    listed = json.loads(sufia("trial", "ls", "--task", "needle_lift", "--format", "json", store=store).stdout)["trials"]
    original = listed[0]["id"]
    replay = sufia("replay", original, "--perception", "color", "--format", "json", store=store)
    assert replay.returncode == 0, replay.stderr
    replay_id = json.loads(replay.stdout)["replays"][0]["replay_id"]
    with Store.open(store) as opened:
        recorded = opened.read_trial(original, sensors=False).header.prompt.rendered_system
        replayed = opened.read_trial(replay_id, sensors=False)
    assert "Success criteria" not in recorded
    assert replayed.header.prompt.rendered_system == recorded
    first_request = next(r for r in replayed.records if getattr(r, "kind", "") == "llm_request")
    assert first_request.messages[0].content == recorded
