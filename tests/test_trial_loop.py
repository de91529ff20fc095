"""The SuFIA loop end to end: prompt -> model -> code -> sandbox -> API -> perception -> simulator
-> checker, recorded to a real store. LLM peers are real HTTP servers on 127.0.0.1."""

from __future__ import annotations

import signal

import pytest
from chat_server import ChatServer, Malformed, Reply, Respond
from terminal_signals import sigint_raises
from trial_helpers import FAST_RETRY, open_store, reference_answer

from sufia.llm.registry import make_backend
from sufia.records import CodeBlock, Event, LLMRequest, LLMResponse
from sufia.runner import TrialSpec, run_trial

TASKS = ("needle_lift", "needle_handover", "vessel_dilation", "shunt_insertion")


def _events(store, trial_id: str) -> list[Event]:
    return [r for r in store.read_trial(trial_id).records if isinstance(r, Event)]


@pytest.mark.parametrize("task", TASKS)
def test_reference_planner_solves_each_task_on_nine_of_ten_seeds(task, tmp_path):
    store = open_store(tmp_path)
    results = [run_trial(TrialSpec(task=task, seed=seed), store) for seed in range(10)]
    successes = [r for r in results if r.success]
    assert len(successes) >= 9, [(r.seed, r.outcome, r.reason) for r in results]
    assert all(r.model == "reference" and r.scripted for r in results)
    # Through the whole loop: every trial asked the planner, ran code and called the API.
    assert all(r.llm_calls >= 2 and r.planning_steps >= 5 for r in successes)


def test_reference_planner_lifts_every_needle_variant(tmp_path):
    store = open_store(tmp_path)
    for variant in ("N1", "N2", "N3", "N4", "N5"):
        result = run_trial(TrialSpec(task="needle_lift", seed=4, variant=variant), store)
        assert result.success, (variant, result.reason)


def test_full_needle_lift_through_an_openai_compatible_server(tmp_path):
    store = open_store(tmp_path)
    with ChatServer([Respond(reference_answer)] * 4, models=("mixtral",)) as server:
        backend = make_backend("mixtral", base_url=server.base_url, retry=FAST_RETRY)
        result = run_trial(TrialSpec(task="needle_lift", seed=2, model="mixtral"), store, backend=backend)
        sent = server.chat_requests
    assert result.success, result.reason
    assert (result.model, result.provider, result.scripted) == ("mixtral", "openai", False)
    assert result.llm_calls == len(sent) == 2
    assert all(r.body["model"] == "mixtral" and r.body["temperature"] == 0 and "seed" in r.body and "max_tokens" in r.body for r in sent)
    recorded = [r for r in store.read_trial(result.id).records if isinstance(r, LLMRequest)]
    assert [len(r.messages) for r in recorded] == [len(r.body["messages"]) for r in sent]
    assert recorded[0].messages[0].content == sent[0].body["messages"][0]["content"]


def test_five_errors_end_the_trial_as_a_planning_failure(tmp_path, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    # The paper's classic mistake: using the value of detect_object, which returns None.
    wrong = "Plan: get the needle position.\n```python\nneedle_position = detect_object('needle')\nx = needle_position[0]\n```"
    store = open_store(tmp_path)
    with ChatServer([Reply(wrong)] * 6) as server:
        backend = make_backend("gpt-4-turbo", base_url=server.base_url, retry=FAST_RETRY)
        result = run_trial(TrialSpec(task="needle_lift", seed=0, model="gpt-4-turbo"), store, backend=backend)
        asked = len(server.chat_requests)
    assert (result.outcome, result.failure_mode, result.errors, result.llm_calls, asked) == ("failure", "planning", 5, 5, 5)
    events = _events(store, result.id)
    assert [e.event for e in events].count("error") == 5 and events[-1].event == "error_limit"
    last_feedback = [r for r in store.read_trial(result.id).records if isinstance(r, LLMRequest)][-1].messages[-1].content
    assert "TypeError" in last_feedback and "error 4 of 5" in last_feedback


def test_an_answer_without_code_is_an_error_told_to_the_llm(tmp_path, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    store = open_store(tmp_path)
    script = [Reply("I would pick up the needle."), Respond(reference_answer), Respond(reference_answer), Respond(reference_answer)]
    with ChatServer(script) as server:
        backend = make_backend("gpt-4-turbo", base_url=server.base_url, retry=FAST_RETRY)
        result = run_trial(TrialSpec(task="needle_lift", seed=1, model="gpt-4-turbo"), store, backend=backend)
    assert result.success and result.errors == 1, result.reason
    requests = [r for r in store.read_trial(result.id).records if isinstance(r, LLMRequest)]
    assert "no ```python code block" in requests[1].messages[-1].content


def test_a_malformed_payload_is_an_infrastructure_error_not_a_model_mistake(tmp_path, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    store = open_store(tmp_path)
    with ChatServer([Malformed("{not json"), Respond(reference_answer)]) as server:
        backend = make_backend("gpt-4-turbo", base_url=server.base_url, retry=FAST_RETRY)
        result = run_trial(TrialSpec(task="needle_lift", seed=1, model="gpt-4-turbo"), store, backend=backend)
        asked = len(server.chat_requests)
    assert (asked, result.outcome, result.failure_mode, result.errors) == (1, "error", None, 0)
    assert result.reason.startswith("infrastructure error (protocol mismatch)")
    responses = [r for r in store.read_trial(result.id).records if isinstance(r, LLMResponse)]
    assert "not json" in responses[0].error.lower()
    assert [e.event for e in _events(store, result.id)][-1] == "infrastructure_error"


def test_needle_moved_mid_approach_is_caught_by_verify_and_replanned(tmp_path):
    store = open_store(tmp_path)
    moved = {"kind": "move_object", "object": "needle", "trigger_distance": 0.03, "offset": [0.012, -0.01]}
    result = run_trial(TrialSpec(task="needle_lift", seed=5, perturbations=(moved,)), store)
    kinds = [e.event for e in _events(store, result.id)]
    assert kinds.index("perturbation") < kinds.index("verify_mismatch") < kinds.index("replan")
    assert result.success, result.reason
    assert result.llm_calls == 4  # locate, plan (mismatch), locate again, new plan


def test_object_not_found_hands_control_back(tmp_path):
    store = open_store(tmp_path)
    hidden = {"kind": "hide_object", "object": "needle"}
    result = run_trial(TrialSpec(task="needle_lift", seed=0, perturbations=(hidden,)), store)
    assert (result.outcome, result.success, result.failure_mode) == ("transferred", False, None)
    events = _events(store, result.id)
    assert [e.event for e in events][-2:] == ["transfer_control", "surgeon"]
    assert "not visible" in events[-2].message


def test_interactive_surgeon_follow_up_goes_back_to_the_planner(tmp_path):
    store = open_store(tmp_path)
    answers = iter(["Look for the needle once more.", ""])
    hidden = {"kind": "hide_object", "object": "needle"}
    result = run_trial(TrialSpec(task="needle_lift", seed=0, surgeon="interactive", perturbations=(hidden,)), store,
                       ask_surgeon=lambda reason: next(answers))
    assert result.outcome == "transferred"
    requests = [r for r in store.read_trial(result.id).records if isinstance(r, LLMRequest)]
    assert any("The surgeon says: Look for the needle once more." in m.content for m in requests[-1].messages)
    assert [e.detail.get("mode") for e in _events(store, result.id) if e.event == "surgeon"] == ["interactive", "interactive"]


def test_ctrl_c_during_a_trial_is_recorded_as_the_surgeon_taking_over(tmp_path, monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    store = open_store(tmp_path)

    def press_ctrl_c(body):
        signal.raise_signal(signal.SIGINT)  # delivered to the main thread, waiting on this reply
        return reference_answer(body)

    with sigint_raises(), ChatServer([Respond(reference_answer), Respond(press_ctrl_c), Respond(reference_answer)]) as server:
        backend = make_backend("gpt-4-turbo", base_url=server.base_url, retry=FAST_RETRY)
        result = run_trial(TrialSpec(task="needle_lift", seed=0, model="gpt-4-turbo"), store, backend=backend)
    assert result.outcome == "interrupted" and result.status == "complete"
    records = store.read_trial(result.id).records
    assert any(isinstance(r, Event) and r.event == "interrupted" for r in records)
    assert any(isinstance(r, CodeBlock) for r in records)  # what happened before is kept


def test_grasp_slip_is_caught_after_the_lift_and_the_needle_regrasped(tmp_path):
    store = open_store(tmp_path)
    slip = {"kind": "grasp_slip", "object": "needle", "after_s": 0.3}
    result = run_trial(TrialSpec(task="needle_lift", seed=2, perturbations=(slip,)), store)
    kinds = [e.event for e in _events(store, result.id)]
    assert kinds.index("perturbation") < kinds.index("release") < kinds.index("verify_mismatch") < kinds.index("replan")
    assert kinds.count("grasp") == 2 and result.success, result.reason


def test_a_plan_that_never_verifies_loses_the_needle_to_a_slip_and_fails_in_execution(tmp_path, monkeypatch):
    """Without verify_object the slip goes unnoticed: the plan was sound, the physics failed it."""
    from sufia.perception.detections_text import parse_detections

    monkeypatch.setenv("OPENAI_API_KEY", "test-key")

    def careless(body):
        last = body["messages"][-1]["content"]
        if "detect_object('needle'):" not in last:
            return "Plan: find the needle.\n```python\ndetect_object('needle')\n```"
        grasp = parse_detections(last, "needle")[0].grasps[0]
        x, y, z = grasp.position
        return (
            "Plan: grasp and lift.\n```python\n"
            f"open_gripper(0)\nrotate_gripper(0, {grasp.yaw})\nmove_gripper(0, [[{x}, {y}, {z + 0.02}], [{x}, {y}, {z - 0.001}]])\n"
            f"close_gripper(0)\nmove_gripper(0, [[{x}, {y}, {z + 0.03}]])\ntask_completed()\n```"
        )

    store = open_store(tmp_path)
    slip = {"kind": "grasp_slip", "object": "needle", "after_s": 0.3}
    with ChatServer([Respond(careless)] * 2) as server:
        backend = make_backend("gpt-4-turbo", base_url=server.base_url, retry=FAST_RETRY)
        result = run_trial(TrialSpec(task="needle_lift", seed=2, model="gpt-4-turbo", perturbations=(slip,)), store, backend=backend)
    assert (result.outcome, result.failure_mode) == ("failure", "execution"), result.reason
    assert "lost without open_gripper" in result.reason


def test_a_rejected_api_key_ends_the_trial_at_once_with_the_reason(tmp_path, monkeypatch):
    from chat_server import Status

    monkeypatch.setenv("OPENAI_API_KEY", "wrong-key")
    store = open_store(tmp_path)
    with ChatServer([Status(401, "invalid api key")] * 6) as server:
        backend = make_backend("gpt-4-turbo", base_url=server.base_url, retry=FAST_RETRY)
        result = run_trial(TrialSpec(task="needle_lift", seed=0, model="gpt-4-turbo"), store, backend=backend)
        asked = len(server.chat_requests)
    assert (asked, result.llm_calls, result.outcome) == (1, 1, "error")
    assert result.reason.startswith("infrastructure error (HTTP 401)") and "invalid api key" in result.reason
