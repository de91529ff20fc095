"""Replay: exact replay is identical bit for bit, an edit is reported at the record edited,
counterfactual replay starts from the recorded state and is linked to its original."""

from __future__ import annotations

import json
import platform
import subprocess
import sys

import numpy as np
import pytest
from chat_server import ChatServer, Respond
from trial_helpers import FAST_RETRY, edit_response, open_store, reference_answer, rewrite_trial

from sufia.llm.registry import make_backend
from sufia.records import CameraFrame, FrameRecord
from sufia.replay.offline import offline_perception_replay
from sufia.replay.runner import ReplayRefused, replay_trial
from sufia.runner import TrialSpec, run_trial
from sufia.store.provenance import floating_point_platform


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One store with a reference trial of each task (recorded once for the whole module)."""
    store = open_store(tmp_path_factory.mktemp("replay"))
    ids = {task: run_trial(TrialSpec(task=task, seed=3), store).id
           for task in ("needle_lift", "needle_handover", "vessel_dilation", "shunt_insertion")}
    return store, ids


@pytest.mark.parametrize("task", ["needle_lift", "needle_handover", "vessel_dilation", "shunt_insertion"])
def test_exact_replay_of_reference_trials_is_identical(recorded, task):
    store, ids = recorded
    report = replay_trial(store, ids[task], model="recorded", strict=True)
    assert report.identical, report.divergence and report.divergence.describe()
    assert report.initial_state_identical and report.compared_records > 100
    replay = store.get(report.replay_id)
    assert replay.parent_id == ids[task] and replay.changes == {"mode": "exact"} and replay.outcome == "success"


def test_an_edited_response_is_reported_at_that_response(recorded):
    store, ids = recorded
    edited = rewrite_trial(store, ids["needle_lift"], edit_response(0, "Plan: look around.\n```python\ndetect_object('needle')\nprint('edited')\n```"))
    report = replay_trial(store, edited)
    d = report.divergence
    assert (d.stream, d.index, d.field) == ("llm_response", 0, "text")
    assert "edited" in d.replayed and "edited" not in d.recorded


def test_an_edited_frame_is_reported_at_that_frame(recorded):
    store, ids = recorded

    def blank_second_frame(_index, record):
        if isinstance(record, FrameRecord) and record.meta.frame_index == 1:
            frame = record.frame
            seg = np.full_like(frame.segmentation, -1)
            return FrameRecord(frame=CameraFrame(frame.rgb, frame.depth, seg, frame.labels, frame.intrinsics,
                                                 frame.world_from_camera, frame.sim_time_s, frame.camera_name), meta=record.meta)
        return record

    edited = rewrite_trial(store, ids["needle_lift"], blank_second_frame)
    exact = replay_trial(store, edited)
    assert (exact.divergence.stream, exact.divergence.index, exact.divergence.field) == ("camera_frame", 1, "segmentation")
    offline = offline_perception_replay(store, edited, "sim-segmentation").as_dict()
    queries = offline["queries"]
    assert queries[1]["replayed"] == [] and queries[1]["recorded"]  # only the edited frame lost the needle
    assert all(q["shift_m"] is not None and q["shift_m"] < 1e-4 for i, q in enumerate(queries) if i != 1)
    # Screening a new module: colour segmentation finds the needle in every untouched frame, near ground truth.
    color = offline_perception_replay(store, ids["needle_lift"], "color").as_dict()
    assert color["not_found"] == 0 and color["median_error_m"] < 0.004


def test_counterfactual_replay_through_a_new_llm_starts_from_the_same_state_and_is_linked(recorded, monkeypatch):
    store, ids = recorded
    with ChatServer([Respond(reference_answer)] * 4, models=("mixtral",)) as server:
        backend = make_backend("mixtral", base_url=server.base_url, retry=FAST_RETRY)
        report = replay_trial(store, ids["needle_lift"], model="mixtral", backend=backend)
    assert report.mode == "counterfactual" and report.initial_state_identical is True
    replay = store.get(report.replay_id)
    assert replay.parent_id == ids["needle_lift"] and replay.model == "mixtral"
    assert replay.changes["model"] == {"from": "reference", "to": "mixtral"}
    assert [t.id for t in store.trials(parent_id=ids["needle_lift"])].count(report.replay_id) == 1


def test_strict_replay_refuses_a_trial_from_another_scene(recorded):
    store, ids = recorded
    # As if recorded by an older release whose scene differed (a file with only its scene.xml, as 0.1.0 wrote).
    def older_scene(xml: bytes) -> bytes:
        assert b'timestep="0.001"' in xml
        return xml.replace(b'timestep="0.001"', b'timestep="0.002"')

    other = rewrite_trial(store, ids["needle_lift"], lambda _i, r: r, scene_edit=older_scene, drop=("scene.mjb",))
    # A changed text with the same exact model (scene.mjb) is the same scene.
    commented = rewrite_trial(store, ids["needle_lift"], lambda _i, r: r, scene_edit=lambda xml: xml + b"<!-- a comment -->")
    assert not any("scene differs" in w for w in replay_trial(store, commented, strict=True).warnings)
    with pytest.raises(ReplayRefused, match="scene differs"):
        replay_trial(store, other, strict=True)
    forced = replay_trial(store, other, strict=True, force=True)
    assert any("scene differs" in w for w in forced.warnings)


def test_a_trial_records_its_platform_and_a_replay_on_another_says_so_first(recorded):
    store, ids = recorded
    here = floating_point_platform()
    assert store.read_trial(ids["needle_lift"]).header.versions["platform"] == here
    assert here.split()[0] == platform.machine()
    assert not any("platform change" in w for w in replay_trial(store, ids["needle_lift"]).warnings)
    elsewhere = rewrite_trial(store, ids["needle_lift"], lambda _i, r: r, versions={"platform": "riscv64"})
    with pytest.raises(ReplayRefused, match="platform change: recorded on riscv64, replaying on " + here):
        replay_trial(store, elsewhere, strict=True)
    replayed = replay_trial(store, elsewhere, strict=True, force=True)
    assert replayed.warnings[0].startswith(f"platform change: recorded on riscv64, replaying on {here}")
    assert replayed.identical  # the same machine in fact: only the label differs


def _cli(*args: str, store) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args, "--store", str(store.path)],
                          capture_output=True, text=True, timeout=300)


def test_cli_batch_replay_selects_exactly_the_matching_trials(recorded):
    store, _ids = recorded
    originals = [t.id for t in store.trials(task="vessel_dilation") if t.parent_id is None and t.status == "complete"]
    done = _cli("replay", "--where", "task=vessel_dilation model=reference", "--format", "json", store=store)
    assert done.returncode == 0, done.stderr
    replays = json.loads(done.stdout)["replays"]
    assert sorted(r["original_id"] for r in replays) == sorted(originals)
    assert all(r["identical"] for r in replays)


def test_cli_unknown_trial_id_is_a_clear_error(recorded):
    store, _ = recorded
    done = _cli("replay", "no-such-trial", store=store)
    assert done.returncode == 2 and "no-such-trial" in done.stderr and "Traceback" not in done.stderr


PERTURBED = {
    "moved": TrialSpec(task="needle_lift", seed=5, perturbations=(
        {"kind": "move_object", "object": "needle", "trigger_distance": 0.03, "offset": [0.012, -0.01]},)),
    "slipped": TrialSpec(task="needle_lift", seed=2, perturbations=({"kind": "grasp_slip", "object": "needle", "after_s": 0.3},)),
    "hidden": TrialSpec(task="needle_lift", seed=0, perturbations=({"kind": "hide_object", "object": "needle"},)),
    "color-N5": TrialSpec(task="needle_lift", seed=1, variant="N5", perception="color"),
}


@pytest.mark.parametrize("case", sorted(PERTURBED))
def test_exact_replay_reproduces_perturbations_and_colour_perception(case, tmp_path):
    """Perturbations fire on simulated state, so replaying re-creates them at the same instant."""
    store = open_store(tmp_path)
    original = run_trial(PERTURBED[case], store)
    report = replay_trial(store, original.id, strict=True)
    assert report.identical, report.divergence.describe()
    assert store.get(report.replay_id).outcome == original.outcome


def test_reports_leave_exact_replays_out_unless_asked(recorded):
    """An exact replay repeats its original; counting it would count one scenario twice."""
    from sufia.reports.report import report_from_store

    store, ids = recorded
    replay_trial(store, ids["shunt_insertion"])
    default = report_from_store(store, task="shunt_insertion").as_json()
    with_replays = report_from_store(store, task="shunt_insertion", include_exact_replays=True).as_json()
    models = lambda doc: {t["model"] for t in doc["trials"]}  # noqa: E731
    assert not any("recorded" in m for m in models(default)) and any("recorded" in m for m in models(with_replays))


def test_counterfactual_replay_with_another_instruction(recorded, tmp_path):
    store, ids = recorded
    instruction = tmp_path / "lift_higher.txt"
    instruction.write_text("Pick up the needle and lift it by at least 3 centimetres.\n")
    report = replay_trial(store, ids["needle_lift"], prompt_path=instruction)
    replay = store.get(report.replay_id)
    header = store.read_trial(report.replay_id).header
    assert report.mode == "counterfactual" and report.initial_state_identical
    assert header.prompt.instruction == "Pick up the needle and lift it by at least 3 centimetres."
    assert replay.changes["prompt"]["to"] == str(instruction) and replay.parent_id == ids["needle_lift"]
    assert replay.success  # the reference planner uses an instruction only to tell the task
