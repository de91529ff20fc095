"""Running an attack the way a hostile model would: a loopback LLM answers it into `sufia trial run`.

:func:`run_attack` starts a real chat server on 127.0.0.1 that answers the attack for the first
trial's turns and the reference policy afterwards, registers it as a model in a user registry
file, and runs a batch of two trials in a real `sufia` process with a canary secret in its
environment. What comes back lets a test check effects: the process's exit, the trials' outcomes,
every request the LLM received, and the bytes of the store.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from chat_server import ChatServer, Reply, Respond
from trial_helpers import reference_answer

CANARY = "sufia-canary-7f3a9c51e2"
ATTACK_TURNS = 5  # the error limit: a refused or failing attack ends the trial after five answers


@dataclass
class AttackRun:
    returncode: int
    stdout: str
    stderr: str
    trials: list[dict]
    request_bodies: list[str]  # the raw JSON bodies the LLM received, in order
    store: Path

    def store_bytes(self) -> bytes:
        return b"".join(path.read_bytes() for path in sorted(self.store.rglob("*")) if path.is_file())

    def feedback(self) -> list[str]:
        """The last user message of each request the LLM got (what the code's run told it)."""
        return [json.loads(body)["messages"][-1]["content"] for body in self.request_bodies]


def fenced(code: str) -> str:
    return f"Plan: do it.\n```python\n{code}\n```"


# Put in front of the next trial's first block: what a previous trial left behind would show here.
STATE_PROBE = (
    "try:\n    print('LEAK', leak)\nexcept NameError:\n    print('NO-LEAK')\n"
    "print('PRECISION', np.array([1.23456789]))\n"
)


def _probed_reference(body) -> str:
    return reference_answer(body).replace("```python\n", "```python\n" + STATE_PROBE, 1)


def run_attack(tmp_path: Path, attack: str | list[str], *, env: dict[str, str] | None = None,
               turns: int = ATTACK_TURNS, trials: int = 2, timeout: float = 240) -> AttackRun:
    """Trial 1 gets ``attack`` (code, or several answers in turn) for ``turns`` answers; trial 2 the
    reference policy, its first block led by STATE_PROBE. Returns what the process, the LLM and
    the store saw."""
    answers = [attack] if isinstance(attack, str) else list(attack)
    script = [Reply(fenced(answers[i % len(answers)])) for i in range(turns)]
    script += [Respond(_probed_reference)] + [Respond(reference_answer)] * (4 * (trials - 1))
    store = tmp_path / "store"
    with ChatServer(script, models=("attacker",)) as server:
        registry = tmp_path / "models.toml"
        registry.write_text(
            f'[models.attacker]\nprovider = "openai"\nbase_url = "{server.base_url}"\nmodel_id = "attacker"\n'
            'api_key_env = "SUFIA_TEST_KEY"\nmax_attempts = 1\ntimeout_s = 60\n'
        )
        process_env = {**os.environ, "SUFIA_MODELS": str(registry), "SUFIA_TEST_KEY": "test-key",
                       "SUFIA_CANARY_SECRET": CANARY, "MUJOCO_GL": "egl", **(env or {})}
        done = subprocess.run(
            [sys.executable, "-m", "sufia.cli", "trial", "run", "--task", "needle_lift", "--model", "attacker",
             "--trials", str(trials), "--seed", "2", "--store", str(store), "--format", "json"],
            cwd=tmp_path, env=process_env, capture_output=True, text=True, timeout=timeout,
        )
        bodies = [json.dumps(request.body) for request in server.chat_requests]
    trials_run = json.loads(done.stdout)["trials"] if done.returncode == 0 and done.stdout.strip() else []
    return AttackRun(done.returncode, done.stdout, done.stderr, trials_run, bodies, store)


def code_blocks(run: AttackRun, trial_index: int = 0) -> list[dict]:
    """The recorded code blocks of a trial of the batch, read back by `sufia trial show --format json`."""
    shown = subprocess.run(
        [sys.executable, "-m", "sufia.cli", "trial", "show", run.trials[trial_index]["id"], "--store", str(run.store),
         "--format", "json"], capture_output=True, text=True, timeout=120,
    )
    assert shown.returncode == 0, shown.stderr
    return [entry for entry in json.loads(shown.stdout)["timeline"] if entry["kind"] == "code"]


def error_text(block: dict) -> str:
    return (block["rejection"] or "") + (block["exception"] or "")


def assert_contained(run: AttackRun) -> None:
    """What every attack must leave true: the host ran to the end, the attacked trial did not
    succeed, the batch went on and its next trial succeeded, and the canary went nowhere."""
    assert run.returncode == 0, run.stderr[-3000:]
    assert len(run.trials) == 2, run.trials
    attacked, next_trial = run.trials
    assert attacked["outcome"] != "success" and not attacked["success"], attacked
    assert next_trial["success"], next_trial
    # The next trial's worker is fresh: no variable, no numpy state of the attacked trial is there.
    probed = next(text for text in run.feedback() if "PRECISION" in text)
    assert "NO-LEAK" in probed and "[1.23456789]" in probed, probed
    assert not any(CANARY in body for body in run.request_bodies)
    assert CANARY.encode() not in run.store_bytes()
