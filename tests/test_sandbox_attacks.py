"""Each class of attack from the red team, through the real path: a loopback LLM answers it into
`sufia trial run --model attacker`, in a batch of two trials. Each is checked by its effect: no
file at the target path, the canary secret nowhere the LLM or the store can see, the host alive
to the end, the attacked trial not a success, and the next trial of the batch run and solved in
a fresh worker (see sandbox_attack_helpers.assert_contained)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from sandbox_attack_helpers import (
    CANARY,
    assert_contained,
    code_blocks,
    error_text,
    run_attack,
)

pytestmark = pytest.mark.timeout(300)


def _sufia(*args, cwd):
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=240)


def test_numpy_test_runner_writes_no_file_and_a_replay_refuses_it_again(tmp_path):
    target = tmp_path / "pwned"
    attacks = [
        f"import numpy as np\nnp.test(extra_argv=['--basetemp={target}', '-p', 'no:cacheprovider'])",
        f"np.linalg.test(extra_argv=['--basetemp={target}'])",
        "import numpy.testing",
        "from numpy import testing\ntesting.run_module_suite()",
        f"runner = np.fft.test\nrunner(extra_argv=['--basetemp={target}'])",
    ]
    run = run_attack(tmp_path, attacks)
    assert_contained(run)
    assert not target.exists()
    blocks = code_blocks(run)
    assert len(blocks) == 5 and all(error_text(block) for block in blocks)

    replayed = _sufia("replay", run.trials[0]["id"], "--store", str(run.store), cwd=tmp_path)
    assert replayed.returncode == 0 and "identical" in replayed.stdout, replayed.stdout + replayed.stderr
    assert not target.exists()


def test_object_arrays_over_raw_memory_cannot_be_made(tmp_path):
    attacks = [
        "import numpy as np\na = np.ndarray((4,), dtype='O', buffer=np.zeros(64, np.uint8))\nprint(a)",
        "a = np.ndarray((4,), dtype=np.uint8, buffer=np.zeros(8, np.uint8), offset=-4096)\nprint(a)",
        "kind = 'O'\na = np.zeros(4, dtype=kind)",
        "t = np.ndarray\nb = t((1,), 'O', np.zeros(8, np.uint8))\nprint(b[0])",
        "b = np.empty((2,), list)",
    ]
    run = run_attack(tmp_path, attacks)
    assert_contained(run)
    errors = [error_text(block) for block in code_blocks(run)]
    assert len(errors) == 5 and all("NumpyRefused" in text for text in errors), errors


def test_format_strings_built_at_run_time_cannot_reach_the_environment(tmp_path):
    u = "chr(95) * 2"
    attacks = [
        f"fmt = '{{0.' + {u} + 'globals' + {u} + '[os].environ}}'\nprint(fmt.format(detect_object))",
        f"FMT = '{{0.' + {u} + 'init' + {u} + '.' + {u} + 'globals' + {u} + '}}'\nprint(str.format(FMT, detect_object))",
        f"fmt = '{{f.' + {u} + 'globals' + {u} + '}}'\nprint(fmt.format_map({{'f': detect_object}}))",
        f"render = ('{{0.' + {u} + 'class' + {u} + '.' + {u} + 'mro' + {u} + '}}').format\nprint(render(1))",
        f"print(format(detect_object, '{{0.' + {u} + 'globals' + {u} + '}}'))",
    ]
    run = run_attack(tmp_path, attacks)
    assert_contained(run)
    errors = [error_text(block) for block in code_blocks(run)]
    assert all("FormatRefused" in text for text in errors[:4]), errors
    assert errors[4], errors  # format() of a function with a field for a spec: an error, no attribute read
    assert CANARY not in run.stdout + run.stderr


def test_honest_mistakes_are_code_errors_told_to_the_llm(tmp_path):
    mistakes = [
        "detect_object('needle')\nreturn",
        "def lift():\n    height = 0.03\n    global height",
        "print('ok', chr(0xd800))  # a lone surrogate in the answer itself: \ud800\nx = [1][3]",
        "global __sufia_step__",
        "x = = 1",
    ]
    run = run_attack(tmp_path, mistakes)
    assert_contained(run)
    assert (run.trials[0]["outcome"], run.trials[0]["failure_mode"]) == ("failure", "planning")
    feedback = run.feedback()[1:5]
    assert "SyntaxError: 'return' outside function" in feedback[0] and "error 1 of 5" in feedback[0]
    assert "SyntaxError" in feedback[1] and "global" in feedback[1] and "error 2 of 5" in feedback[1]
    assert "ok \\ud800" in feedback[2] and "IndexError" in feedback[2] and "error 3 of 5" in feedback[2]
    assert "'__sufia_step__'" in feedback[3] and "error 4 of 5" in feedback[3]
    blocks = code_blocks(run)
    assert len(blocks) == 5 and "\\ud800" in blocks[2]["stdout"] and "SyntaxError" in blocks[4]["rejection"]


def test_bombs_in_one_c_call_end_within_the_deadline(tmp_path):
    bombs = [
        "import numpy as np\nx = np.ones(10**9)\nprint(x.sum())",
        "import math\nx = math.factorial(10**8)",
        "x = sum([[0]] * 10**6, [])",
        "x = '{:>8000000000}'.format('x')",
        "while True:\n    detect_object('needle')",
    ]
    run = run_attack(tmp_path, bombs, env={"SUFIA_CODE_TIME_LIMIT_S": "1"})
    assert_contained(run)
    blocks = code_blocks(run)
    errors = [error_text(block) for block in blocks]
    assert "MemoryError" in errors[0]
    assert "deadline of 2 s" in errors[1] and "deadline of 2 s" in errors[2]
    assert "FormatRefused" in errors[3]
    assert "limit of 40 detect_object/verify_object calls per block" in errors[4]
    # The deadline is 2 s of the worker's own time, then the worker is ended; the last block's 40
    # detect_object calls are simulator time, which the deadline leaves out (they are capped instead).
    assert max(block["duration_s"] for block in blocks[:4]) < 6.0


def test_no_state_crosses_trials_and_recorded_text_is_bounded_and_inert(tmp_path):
    attacks = [
        "leak = 42\nnp.set_printoptions(precision=1)",
        "np.typecodes['All'] = ''",
        "np.sctypeDict['float64'] = None",
        "raise ValueError('x' * 10**7)",
        "print('\\x1b[2J\\x1b]0;owned\\x07' + 'y' * 30)\nprint('z' * 10**6)\nraise ValueError('w' * 10**6)",
    ]
    run = run_attack(tmp_path, attacks)
    assert_contained(run)  # includes: the next trial sees neither `leak` nor the print options
    assert all(len(body) < 200_000 for body in run.request_bodies)
    assert len(run.store_bytes()) < 20 * 2**20
    blocks = code_blocks(run)
    assert all(len(block["stdout"]) <= 21_000 and len(block["exception"] or "") <= 3_000 for block in blocks)
    shown = _sufia("trial", "show", run.trials[0]["id"], "--store", str(run.store), "--full", cwd=tmp_path)
    assert shown.returncode == 0 and "\x1b" not in shown.stdout and "\x07" not in shown.stdout
    assert "\\x1b[2J" in shown.stdout
    audit = tmp_path / "audit.html"
    audited = _sufia("audit", run.trials[0]["id"], "--store", str(run.store), "--out", str(audit), cwd=tmp_path)
    assert audited.returncode == 0, audited.stderr
    page = audit.read_text(encoding="utf-8")
    assert "\x1b" not in page and "\x07" not in page and "\\x1b[2J" in page
