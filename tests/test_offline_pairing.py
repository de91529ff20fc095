"""Offline perception replay pairs each recorded frame with the text its own API call printed, by
call id: a verify_object refused before it rendered (so it took no frame) shifts no later pair,
in files that record CameraMeta.call_id and in files of format 1, which did not."""

from __future__ import annotations

from chat_server import ChatServer, Reply
from trial_helpers import FAST_RETRY, open_store, rewrite_trial

from sufia.llm.registry import make_backend
from sufia.records import ApiCall, ApiResult, FrameRecord
from sufia.replay.offline import offline_perception_replay
from sufia.runner import TrialSpec, run_trial

ANSWERS = [
    # tolerance outside (0, 0.05] m: refused before the camera renders
    "Step: check\n```python\nverify_object('needle', [0.0, 0.0, 0.0], tolerance=1.0)\n```",
    "Step: look\n```python\ndetect_object('needle')\nverify_object('needle', [0.0, 0.0, 0.0], tolerance=0.05)\n```",
    "Step: done\n```python\ntask_completed()\n```",
]


def test_a_refused_verify_object_does_not_shift_later_frame_text_pairs(tmp_path):
    store = open_store(tmp_path)
    with ChatServer([Reply(text) for text in ANSWERS], models=("mixtral",)) as server:
        backend = make_backend("mixtral", base_url=server.base_url, retry=FAST_RETRY)
        trial_id = run_trial(TrialSpec(task="needle_lift", seed=2, model="mixtral"), store, backend=backend).id
    trial = store.read_trial(trial_id)
    calls = {c.call_id: c.function for c in trial.records_of(ApiCall)}
    results = {r.call_id: r for r in trial.records_of(ApiResult)}
    assert calls == {0: "verify_object", 1: "detect_object", 2: "verify_object", 3: "task_completed"}
    assert "tolerance" in results[0].error and results[0].printed == ""
    frames = trial.records_of(FrameRecord)
    assert [f.meta.call_id for f in frames if f.meta.reason == "perception"] == [1, 2]

    def check(report: dict) -> None:
        queries = report["queries"]
        assert [q["call_id"] for q in queries] == [1, 2]
        # the same module on the same frames finds what the LLM was told, pair by pair
        for q in queries:
            assert q["recorded"] and q["replayed"] and q["shift_m"] < 1e-4, q

    check(offline_perception_replay(store, trial_id, "sim-segmentation").as_dict())

    def as_format_1(_index, record):  # files of format 1 have no call_id in CameraMeta
        if isinstance(record, FrameRecord):
            return FrameRecord(frame=record.frame, meta=record.meta.model_copy(update={"call_id": None}))
        return record

    legacy_like = rewrite_trial(store, trial_id, as_format_1)
    assert all(f.meta.call_id is None for f in store.read_trial(legacy_like).records_of(FrameRecord))
    check(offline_perception_replay(store, legacy_like, "sim-segmentation").as_dict())
