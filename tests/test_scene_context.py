"""--scene-context: the endoscope frame goes to a vision model through a real loopback OpenAI server,
its description goes into the planner's prompt, the call and its frame are recorded, and exact
replay serves the recorded description with the server gone."""

from __future__ import annotations

import base64
import io
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from chat_server import ChatServer, Delay, Malformed, Reply
from PIL import Image

from sufia.planner.scene_context import SCENE_SECTION_END, SCENE_SECTION_HEADING
from sufia.records import FrameRecord, LLMRequest, LLMResponse
from sufia.replay.runner import replay_trial
from sufia.runner import TrialSpec, run_trial
from sufia.store.store import Store

DESCRIPTION = "A curved needle lies on the grey pad right of centre; both grippers are open above it."
VISION_MODEL = "vision-loopback"


def models_file(path: Path, base_url: str, **fields) -> Path:
    """A user model registry ($SUFIA_MODELS) with one OpenAI-compatible vision model at ``base_url``."""
    extra = "".join(f"{key} = {json.dumps(value)}\n" for key, value in {"max_attempts": 1, "timeout_s": 5, **fields}.items())
    path.write_text(f'[models.{VISION_MODEL}]\nprovider = "openai"\nbase_url = "{base_url}"\nmodel_id = "llava"\n{extra}')
    return path


@pytest.fixture
def registry(monkeypatch):
    def use(path: Path) -> None:
        monkeypatch.setenv("SUFIA_MODELS", str(path))
    return use


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One reference-planner trial with scene context from the loopback server, and what the server got."""
    root = tmp_path_factory.mktemp("scene-context")
    before = os.environ.get("SUFIA_MODELS")
    store = Store.open(root / "store", create=True)
    try:
        with ChatServer([Reply(DESCRIPTION)], models=("llava",)) as server:
            os.environ["SUFIA_MODELS"] = str(models_file(root / "models.toml", server.base_url))
            summary = run_trial(TrialSpec(task="needle_lift", seed=0, scene_context=VISION_MODEL), store)
            received = list(server.chat_requests)
        # The server is stopped from here on: a replay that called it would fail.
        replay = replay_trial(store, summary.id)
    finally:
        if before is None:
            os.environ.pop("SUFIA_MODELS", None)
        else:
            os.environ["SUFIA_MODELS"] = before
    yield store, summary, received, replay
    store.close()


def _scene_frame(trial) -> FrameRecord:
    [frame] = [r for r in trial.records if isinstance(r, FrameRecord) and r.meta.reason == "scene_context"]
    return frame


def test_the_request_carries_the_recorded_frame_as_a_png_data_url(recorded):
    store, summary, received, _ = recorded
    assert summary.outcome == "success" and len(received) == 1
    user = received[0].body["messages"][-1]
    text_part, image_part = user["content"]
    assert text_part["type"] == "text" and "Pick up the needle" in text_part["text"]
    assert image_part["type"] == "image_url"
    prefix = "data:image/png;base64,"
    url = image_part["image_url"]["url"]
    assert url.startswith(prefix)
    png = base64.b64decode(url[len(prefix):])
    sent = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    trial = store.read_trial(summary.id)
    frame = _scene_frame(trial)
    assert sent.shape == frame.frame.rgb.shape and np.array_equal(sent, frame.frame.rgb)
    # The request record names that frame and the bytes' hash, and does not inline them.
    [request] = [r for r in trial.records_of(LLMRequest) if r.purpose == "scene_context"]
    assert [(i.frame_index, i.media_type) for i in request.images] == [(frame.meta.frame_index, "image/png")]
    import hashlib

    assert request.images[0].sha256 == hashlib.sha256(png).hexdigest()
    assert "base64" not in request.model_dump_json()


def test_the_description_is_a_delimited_section_of_the_planner_prompt(recorded):
    store, summary, _, _ = recorded
    trial = store.read_trial(summary.id)
    planner = [r for r in trial.records_of(LLMRequest) if r.purpose == "planner"]
    first_user = planner[0].messages[1]
    assert first_user.role == "user"
    assert f"{SCENE_SECTION_HEADING}\n{DESCRIPTION}\n{SCENE_SECTION_END}" in first_user.content
    assert first_user.content.startswith(trial.header.prompt.instruction)  # the header keeps the bare instruction


def test_the_call_is_recorded_beside_the_planner_calls_without_renumbering_them(recorded):
    store, summary, _, _ = recorded
    trial = store.read_trial(summary.id)
    requests, responses = trial.records_of(LLMRequest), trial.records_of(LLMResponse)
    assert [(r.purpose, r.call_index) for r in requests][:2] == [("scene_context", -1), ("planner", 0)]
    assert [r.call_index for r in requests if r.purpose == "planner"] == list(range(summary.llm_calls))
    [answer] = [r for r in responses if r.purpose == "scene_context"]
    assert answer.call_index == -1 and answer.text == DESCRIPTION and answer.model_id
    # Perception frames keep unique indices after the scene frame.
    indices = [r.meta.frame_index for r in trial.records if isinstance(r, FrameRecord)]
    assert indices == list(range(len(indices))) and _scene_frame(trial).meta.frame_index == 0
    assert trial.header.config["scene_context"]["model"]["name"] == VISION_MODEL


def test_exact_replay_is_identical_without_the_server(recorded):
    store, summary, _, replay = recorded
    assert replay.identical, replay.divergence and replay.divergence.describe()
    assert replay.replay_outcome == summary.outcome
    again = store.read_trial(replay.replay_id)
    [answer] = [r for r in again.records_of(LLMResponse) if r.purpose == "scene_context"]
    assert answer.text == DESCRIPTION


def test_sufia_replay_needs_neither_the_server_nor_the_registry_entry(recorded):
    store, summary, _, _ = recorded
    environment = {key: value for key, value in os.environ.items() if key != "SUFIA_MODELS"}
    done = subprocess.run([sys.executable, "-m", "sufia.cli", "replay", summary.id, "--format", "json"], capture_output=True,
                          text=True, timeout=300, env={**environment, "SUFIA_STORE": str(store.path),
                                                       "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    assert done.returncode == 0, done.stderr
    assert '"identical": true' in done.stdout, done.stdout


def test_trial_show_and_the_audit_show_the_call_and_its_frame(recorded, tmp_path):
    store, summary, _, _ = recorded
    shown = _sufia("trial", "show", summary.id, store=store.path)
    assert shown.returncode == 0, shown.stderr
    assert "scene-context LLM #-1 request to llava" in shown.stdout and "image of frame 0" in shown.stdout
    assert DESCRIPTION[:40] in shown.stdout
    audit = _sufia("audit", summary.id, "--out", str(tmp_path / "audit.md"), store=store.path)
    assert audit.returncode == 0, audit.stderr
    text = (tmp_path / "audit.md").read_text()
    assert "Scene-context LLM request #-1" in text and "camera frame 0 as image/png" in text
    assert "Scene-context model" in text and f"{VISION_MODEL} (llava at http://127.0.0.1:" in text


@pytest.mark.parametrize("behaviour, cause", [(Delay(3.0), "timeout"), (Malformed("<html>not json</html>"), "protocol mismatch")])
def test_a_hanging_or_garbage_endpoint_ends_the_trial_as_an_infrastructure_error(tmp_path, registry, behaviour, cause):
    with ChatServer([behaviour], models=("llava",)) as server:
        registry(models_file(tmp_path / "models.toml", server.base_url, timeout_s=0.5))
        with Store.open(tmp_path / "store", create=True) as store:
            summary = run_trial(TrialSpec(task="needle_lift", seed=0, scene_context=VISION_MODEL), store)
            trial = store.read_trial(summary.id)
    assert summary.outcome == "error" and cause in summary.reason and "127.0.0.1" in summary.reason
    assert summary.llm_calls == 0  # the planner was never asked
    [failed] = [r for r in trial.records_of(LLMResponse) if r.purpose == "scene_context"]
    assert failed.error is not None and _scene_frame(trial).meta.frame_index == 0


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _sufia(*args: str, store: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    environment = {**os.environ, "SUFIA_STORE": str(store), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), **(env or {})}
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], capture_output=True, text=True, env=environment,
                          timeout=300)


def test_an_unreachable_endpoint_exits_1_naming_it_and_keeps_the_trial(tmp_path):
    port = _free_port()
    models = models_file(tmp_path / "models.toml", f"http://127.0.0.1:{port}/v1")
    done = _sufia("trial", "run", "--task", "needle_lift", "--scene-context", VISION_MODEL, "--format", "json",
                  store=tmp_path / "store", env={"SUFIA_MODELS": str(models)})
    assert done.returncode == 1, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and f"127.0.0.1:{port}" in errors[0] and "connection refused" in errors[0], done.stderr
    assert "Traceback" not in done.stderr
    [trial] = json.loads(done.stdout)["trials"]
    assert trial["outcome"] == "error"
    with Store.open(tmp_path / "store") as store:  # recorded, complete, with the failed call in it
        responses = store.read_trial(trial["id"]).records_of(LLMResponse)
    assert [(r.purpose, r.call_index, r.error is not None) for r in responses] == [("scene_context", -1, True)]


def test_a_model_that_takes_no_images_is_a_usage_error(tmp_path):
    done = _sufia("trial", "run", "--scene-context", "reference", store=tmp_path / "store")
    assert done.returncode == 2 and "does not take images" in done.stderr and "Traceback" not in done.stderr, done.stderr
