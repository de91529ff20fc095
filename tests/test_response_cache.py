"""Opt-in response cache: a batch re-run against an unchanged model costs no LLM calls."""

from chat_server import ChatServer, Respond
from trial_helpers import FAST_RETRY, open_store, reference_answer

from sufia.llm.registry import make_backend
from sufia.records import LLMResponse
from sufia.replay.cache import CachingBackend, store_lookup
from sufia.runner import TrialSpec, run_trial


def test_identical_requests_are_answered_from_the_store(tmp_path):
    store = open_store(tmp_path)
    spec = TrialSpec(task="needle_lift", seed=6, model="mixtral")
    with ChatServer([Respond(reference_answer)] * 2, models=("mixtral",)) as server:
        backend = make_backend("mixtral", base_url=server.base_url, retry=FAST_RETRY)
        first = run_trial(spec, store, backend=backend)
        cached = CachingBackend(make_backend("mixtral", base_url=server.base_url, retry=FAST_RETRY), store_lookup(store))
        again = run_trial(spec, store, backend=cached)
        asked = len(server.chat_requests)
    assert first.success and again.success
    assert asked == first.llm_calls == 2  # the second run asked the server nothing
    responses = [r for r in store.read_trial(again.id).records if isinstance(r, LLMResponse)]
    assert [r.cache_hit for r in responses] == [True, True] and cached.hits == 2
    # A changed conversation (another seed moves the needle) is not a cache hit.
    other = TrialSpec(task="needle_lift", seed=7, model="mixtral")
    with ChatServer([Respond(reference_answer)] * 2, models=("mixtral",)) as server:
        cached = CachingBackend(make_backend("mixtral", base_url=server.base_url, retry=FAST_RETRY), store_lookup(store))
        run_trial(other, store, backend=cached)
        assert len(server.chat_requests) == 2 - cached.hits and cached.hits == 1  # only the opening request repeats
