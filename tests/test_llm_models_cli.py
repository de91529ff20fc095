"""``sufia models`` lists the registry in effect; JSON on stdout only."""

import json

import typer
from typer.testing import CliRunner

from sufia.cli import models_cmd


def make_app() -> typer.Typer:
    app = typer.Typer()
    models_cmd.register(app)

    @app.callback()
    def root() -> None:  # keep "models" a subcommand
        pass

    return app


def test_models_json_reflects_user_file_and_key(tmp_path, monkeypatch):
    user = tmp_path / "models.toml"
    user.write_text('[models.mixtral]\nbase_url = "http://gpu-box:11434/v1"\n')
    monkeypatch.setenv("SUFIA_MODELS", str(user))
    monkeypatch.setenv("OPENAI_API_KEY", "sk-x")
    result = CliRunner().invoke(make_app(), ["models", "--format", "json"])
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    rows = {row["name"]: row for row in document["models"]}
    assert document["user_file"] == str(user)
    assert rows["mixtral"]["base_url"] == "http://gpu-box:11434/v1" and rows["mixtral"]["key_set"] is None
    assert rows["gpt-4-turbo"]["key_set"] is True and rows["reference"]["scripted"] is True
    assert rows["gpt-4-turbo"]["parameters"] == {"temperature": 0.0, "seed": 0, "max_tokens": 2048}


def test_models_table(monkeypatch, tmp_path, fresh_cli_consoles):
    monkeypatch.delenv("SUFIA_MODELS", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.setenv("COLUMNS", "200")
    result = CliRunner().invoke(make_app(), ["models"])
    assert result.exit_code == 0, result.output
    assert "OPENAI_API_KEY (not set)" in result.stdout and "codellama" in result.stdout
