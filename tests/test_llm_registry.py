"""Model registry: built-in entries, the user file, keys, lazy providers."""

import subprocess
import sys

import pytest
from chat_server import ChatServer, Reply

from sufia.errors import UnknownName, UsageError
from sufia.llm.base import RetryPolicy
from sufia.llm.registry import MissingAPIKey, get_model_spec, load_registry, make_backend, model_names
from sufia.records import ChatMessage


@pytest.fixture(autouse=True)
def isolated_registry(monkeypatch, tmp_path):
    monkeypatch.delenv("SUFIA_MODELS", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))


def test_builtin_entries():
    names = model_names()
    for name in ("reference", "gpt-4-turbo", "gpt-3.5-turbo", "mixtral", "llama2", "codellama",
                 "vllm-example", "llamacpp-example", "recorded"):
        assert name in names
    gpt4 = get_model_spec("gpt-4-turbo")
    assert (gpt4.provider, gpt4.base_url, gpt4.api_key_env) == ("openai", "https://api.openai.com/v1", "OPENAI_API_KEY")
    mixtral = get_model_spec("mixtral")
    assert (mixtral.base_url, mixtral.api_key_env, mixtral.model_id) == ("http://127.0.0.1:11434/v1", None, "mixtral")
    reference = get_model_spec("reference")
    assert reference.provider == "scripted" and reference.model_info().scripted is True
    assert gpt4.request_parameters() == {"temperature": 0.0, "seed": 0, "max_tokens": 2048}


def test_unknown_model_lists_valid_names():
    with pytest.raises(UnknownName) as caught:
        get_model_spec("gpt-5-ultra")
    assert "gpt-5-ultra" in str(caught.value) and "mixtral" in str(caught.value) and "reference" in str(caught.value)


def test_user_file_overrides_field_by_field_and_extends(tmp_path, monkeypatch):
    user = tmp_path / "models.toml"
    user.write_text(
        '[models.mixtral]\nbase_url = "http://gpu-box:11434/v1"\n[models.mixtral.parameters]\nnum_ctx = 8192\n\n'
        '[models.my-vllm]\nprovider = "openai"\nbase_url = "http://127.0.0.1:9000/v1"\nmodel_id = "qwen"\n'
        '[models.my-vllm.parameters]\ntemperature = 0.2\n'
    )
    monkeypatch.setenv("SUFIA_MODELS", str(user))
    mixtral = get_model_spec("mixtral")
    assert mixtral.base_url == "http://gpu-box:11434/v1" and mixtral.model_id == "mixtral"
    assert mixtral.parameters == {"num_ctx": 8192} and mixtral.source == str(user)
    assert get_model_spec("my-vllm").request_parameters() == {"temperature": 0.2, "seed": 0, "max_tokens": 2048}
    assert "gpt-4-turbo" in load_registry()


def test_default_user_file_in_home(tmp_path, monkeypatch):
    config = tmp_path / "home" / ".config" / "sufia"
    config.mkdir(parents=True)
    (config / "models.toml").write_text('[models.codellama]\nmodel_id = "codellama:13b"\n')
    assert get_model_spec("codellama").model_id == "codellama:13b"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[models.x\n", "not valid TOML"),
        ('[models.x]\nprovider = "openai"\n', "model_id"),
        ('[models.x]\nprovider = "openai"\nmodel_id = "x"\ncolour = "red"\n', "colour"),
    ],
)
def test_bad_user_file_names_the_file(tmp_path, monkeypatch, text, message):
    user = tmp_path / "bad.toml"
    user.write_text(text)
    monkeypatch.setenv("SUFIA_MODELS", str(user))
    with pytest.raises(UsageError, match=message) as caught:
        get_model_spec("gpt-4-turbo")
    assert str(user) in str(caught.value)


def test_unknown_provider_and_missing_user_file(tmp_path, monkeypatch):
    user = tmp_path / "models.toml"
    user.write_text('[models.x]\nprovider = "bard"\nmodel_id = "x"\n')
    with pytest.raises(UnknownName, match="bard"):
        load_registry(user)
    monkeypatch.setenv("SUFIA_MODELS", str(tmp_path / "absent.toml"))
    with pytest.raises(UsageError, match="absent.toml"):
        model_names()


def test_missing_api_key_names_the_variable(monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(MissingAPIKey, match="OPENAI_API_KEY") as caught:
        make_backend("gpt-4-turbo")
    assert "gpt-4-turbo" in str(caught.value)
    make_backend("mixtral").close()  # local servers need no key


def test_key_is_sent_as_bearer_token(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-123")
    with ChatServer([Reply("hello")]) as server:
        backend = make_backend("gpt-4-turbo", base_url=server.base_url, retry=RetryPolicy(max_attempts=1, timeout_s=5))
        reply = backend.complete([ChatMessage(role="user", content="hi")], {"seed": 7})
        backend.close()
    request = server.chat_requests[0]
    assert request.headers["authorization"] == "Bearer sk-test-123"
    assert request.body["model"] == "gpt-4-turbo" and request.body["seed"] == 7
    assert reply.text == "hello" and backend.info.name == "gpt-4-turbo"


def test_providers_are_imported_lazily():
    probe = (
        "import sys, sufia.llm, sufia.llm.registry\n"
        "print(sorted(m for m in ('openai', 'anthropic', 'sufia.planner.reference', 'sufia.replay.recorded') "
        "if m in sys.modules))"
    )
    output = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert output.strip() == "[]"


def test_missing_anthropic_package_is_a_clear_error(monkeypatch):
    # Whether or not anthropic is installed here, make its import fail the way a missing one does.
    monkeypatch.setitem(sys.modules, "anthropic", None)
    monkeypatch.delitem(sys.modules, "sufia.llm.anthropic_backend", raising=False)
    monkeypatch.setenv("ANTHROPIC_API_KEY", "sk-ant-test")
    with pytest.raises(UsageError, match=r"provider 'anthropic' is not available.*sufia\[anthropic\]"):
        make_backend("claude-example")
