"""The sandbox runs the LLM's code: what it refuses, what it stops, what it lets through."""

import time

import pytest

from sufia.errors import SufiaError
from sufia.planner import feedback
from sufia.planner.sandbox import ExecResult, SandboxRejected, check_code, new_namespace, run_code


@pytest.mark.parametrize(
    ("code", "expected"),
    [
        ("import os", "import of 'os' is not allowed"),
        ("import subprocess\nsubprocess.run(['ls'])", "import of 'subprocess' is not allowed"),
        ("from os import path", "import of 'os' is not allowed"),
        ("import numpy.random", "import of 'numpy.random' is not allowed"),
        ("from math import *", "import *"),
        ("with open('/etc/passwd') as f:\n    print(f.read())", "'open' is not available"),
        ("().__class__.__mro__[1].__subclasses__()", "'__class__'"),
        ("__import__('os').system('true')", "'__import__'"),
        ("getattr((), '__cla' + 'ss__')", "'getattr' is not available"),
        ("f = lambda: 0\nf.__globals__", "'__globals__'"),
        ("__builtins__['open']", "'__builtins__'"),
        ("eval('1+1')", "'eval' is not available"),
        ("exec('x = 1')", "'exec' is not available"),
        ("compile('1', 'f', 'eval')", "'compile' is not available"),
        ("globals()", "'globals' is not available"),
        ("import numpy as np\nnp.load('trial.npy')", "'load' is not available"),
        ("np.save('x.npy', np.zeros(3))", "'save' is not available"),
        ("np.zeros(3).tofile('x')", "'tofile' is not available"),
        ("np.fromfile('/etc/passwd')", "'fromfile' is not available"),
        ("np.memmap('x')", "'memmap' is not available"),
        ("np.ctypeslib", "'ctypeslib' is not available"),
        ("np.lib.format", "'lib' is not available"),
        ("g = (x for x in [1])\ng.gi_frame.f_back.f_globals", "'gi_frame' is not available"),
        ("'{0.__class__}'.format(1)", "format fields"),
        ("class Evil:\n    pass", "class definitions"),
        ("async def f():\n    pass", "async"),
        ("def f(__x):\n    return __x", "'__x'"),
        ("x = = 1", "SyntaxError"),
        ("match 1:\n    case int(__class__=c):\n        pass", "'__class__'"),
        ("detect_object('needle')\nexit()", "call task_completed()"),
    ],
)
def test_rejects_escapes_before_running(code, expected):
    with pytest.raises(SandboxRejected) as caught:
        check_code(code)
    assert expected in str(caught.value)
    assert isinstance(caught.value, SufiaError)
    result = run_code(code, {})
    assert result.accepted is False and result.exception is None
    assert expected in result.rejection
    assert feedback.code_rejected(result.rejection, [], 1, 5).startswith(f"Your code was rejected before it ran:\n{result.rejection}")


def test_rejection_names_the_line():
    with pytest.raises(SandboxRejected) as caught:
        check_code("x = 1\ny = 2\nimport os\n")
    assert caught.value.line == 3 and str(caught.value).startswith("line 3:")


def test_rejected_code_has_no_side_effect():
    calls = []
    result = run_code("move(1)\nimport os", {"move": calls.append})
    assert not result.accepted and calls == []


@pytest.mark.parametrize(
    "code",
    [
        "while True:\n    pass",
        # neither a bare except nor a finally with continue can swallow the stop
        "while True:\n    try:\n        while True:\n            pass\n    except:\n        pass",
        "while True:\n    try:\n        pass\n    finally:\n        continue",
        "def spin():\n    while True:\n        yield 1\nsum(spin())",
        "total = sum(1 for _ in range(10_000_000))",
    ],
)
def test_stops_endless_loops(code):
    result = run_code(code, {}, max_steps=20_000)
    assert result.accepted and result.stopped and "step budget" in result.stopped
    assert "Stopped" in result.exception
    assert result.steps == 20_001  # deterministic: the same code stops at the same step


def test_wall_clock_limit_excludes_api_time():
    # Each API call sleeps 0.1 s (a simulator step); 4 calls exceed the 0.2 s limit only if
    # API time were counted, so the code finishes.
    def slow_move(robot):
        time.sleep(0.1)

    result = run_code("for i in range(4):\n    slow_move(0)", {"slow_move": slow_move}, time_limit_s=0.2)
    assert result.ok, result.exception
    assert result.api_time_s >= 0.4

    spin = run_code("while True:\n    x = 1", {}, max_steps=10**9, time_limit_s=0.2)
    assert spin.stopped and "time limit" in spin.stopped


def test_allows_ordinary_numpy_and_math_code_and_captures_print():
    code = (
        "import math\n"
        "import numpy as np\n"
        "from numpy.linalg import norm\n"
        "centre = np.array([0.01, -0.02, 0.0])\n"
        "waypoints = [centre + [0, 0, h] for h in np.linspace(0.0, 0.03, 4)]\n"
        "yaw = math.atan2(centre[1], centre[0])\n"
        "print(f'{len(waypoints)} waypoints, yaw {yaw:.3f}, top {waypoints[-1][2]:.3f}')\n"
        "print('distance', round(float(norm(centre)), 4), sep='=')\n"
    )
    result = run_code(code, {})
    assert result.ok, result.exception
    assert result.stdout == "4 waypoints, yaw -1.107, top 0.030\ndistance=0.0224\n"


def test_api_functions_are_called_and_their_prints_captured():
    moves = []

    def detect_object(name):
        print(f"{name}: position [0.010, 0.020, 0.001]")

    def move_gripper(robot, waypoints):
        moves.append((robot, waypoints))

    code = "result = detect_object('needle')\nprint('returned', result)\nmove_gripper(0, [[0.01, 0.02, 0.03]])"
    result = run_code(code, {"detect_object": detect_object, "move_gripper": move_gripper})
    assert result.ok
    assert result.stdout == "needle: position [0.010, 0.020, 0.001]\nreturned None\n"
    assert moves == [(0, [[0.01, 0.02, 0.03]])]


def test_exception_traceback_is_trimmed_to_the_llm_code():
    def move_gripper(robot, waypoints):
        raise ValueError(f"robot must be 0 or 1, got {robot}")

    code = "print('start')\ndef go():\n    move_gripper(3, [[0, 0, 0.01]])\ngo()\nprint('never')"
    result = run_code(code, {"move_gripper": move_gripper})
    assert result.accepted and not result.ok
    assert result.stdout == "start\n"
    assert result.exception == (
        "Traceback (most recent call last):\n"
        '  File "<block 1>", line 4, in <module>\n'
        "    go()\n"
        '  File "<block 1>", line 3, in go\n'
        "    move_gripper(3, [[0, 0, 0.01]])\n"
        "ValueError: robot must be 0 or 1, got 3\n"
    )
    assert "sandbox" not in result.exception and "test_sandbox" not in result.exception
    assert feedback.code_raised(result.exception, [result.stdout.rstrip("\n")], 2, 5) == (
        f"Your code raised an error:\n{result.exception}\nOutput before the error:\nstart\n\n"
        "Fix the problem and answer with the complete corrected code. (error 2 of 5; at 5 the trial ends)")
    record = result.to_record(code, call_index=1, block_index=0)
    assert record.accepted and record.stdout == "start\n" and record.exception == result.exception


def test_variables_persist_across_blocks_and_api_is_rebound():
    namespace = new_namespace()
    api = {"task_completed": lambda: print("done")}
    first = run_code("height = 0.03\ntask_completed = None", api, namespace=namespace)
    second = run_code("print(height * 2)\ntask_completed()", api, namespace=namespace)
    assert first.ok and second.ok, second.exception
    assert second.stdout == "0.06\ndone\n"
    assert feedback.executed([]).startswith("Execution output:\n(no output)\n")


def test_traceback_points_into_the_block_that_defined_the_function():
    namespace = new_namespace()
    run_code("def lift(height):\n    return 1 / height", {}, namespace=namespace)
    result = run_code("x = 1\nlift(0)", {}, namespace=namespace)
    assert result.exception == (
        "Traceback (most recent call last):\n"
        '  File "<block 2>", line 2, in <module>\n'
        "    lift(0)\n"
        '  File "<block 1>", line 2, in lift\n'
        "    return 1 / height\n"
        "ZeroDivisionError: division by zero\n"
    )


def test_detect_object_value_is_none_like_the_paper():
    # GPT-3.5's mistake from the paper: using detect_object's value gives a TypeError the LLM sees.
    result = run_code("pos = detect_object('needle')\nx = pos[0]", {"detect_object": lambda name: None})
    assert "TypeError: 'NoneType' object is not subscriptable" in result.exception


def test_runtime_proxies_refuse_what_the_policy_cannot_see():
    result = run_code("np.pi = 3", {})
    assert "read-only" in result.exception
    assert run_code("print(np.pi)", {}).stdout == "3.141592653589793\n"
    huge = run_code("x = 10 ** 10 ** 10", {})
    assert "SandboxLimitError: integer power" in huge.exception
    repeated = run_code("x = [0] * 10**9", {})
    assert "too large" in repeated.exception
    two_argument_iter = run_code("list(iter(int, 1))", {})
    assert "iter() takes 1 positional argument" in two_argument_iter.exception


def test_huge_output_is_truncated():
    result = run_code("for i in range(100000):\n    print('x' * 50)", {})
    assert result.ok and len(result.stdout) < 21_000
    assert "output truncated" in result.stdout


def test_same_code_same_result():
    code = "v = [math.sin(i) for i in range(1000)]\nprint(sum(v))\nwhile True:\n    pass"
    first, second = run_code(code, {}, max_steps=5000), run_code(code, {}, max_steps=5000)
    assert (first.stdout, first.exception, first.steps) == (second.stdout, second.exception, second.steps)
    assert isinstance(first, ExecResult)


def test_ordinary_names_that_shadow_missing_builtins_are_fine():
    result = run_code("for object in ['needle', 'vessel']:\n    type = object.upper()\n    print(type)", {})
    assert result.ok and result.stdout == "NEEDLE\nVESSEL\n"
    assert "NameError: name 'super' is not defined" in run_code("super()", {}).exception


def test_memory_growth_is_stopped():
    result = run_code("rows = []\nwhile True:\n    rows.append(bytearray(1_000_000))", {"bytearray": bytearray},
                      memory_limit_mb=200)
    assert result.stopped and "memory limit" in result.stopped
    del result


def test_surgeon_interrupt_cannot_be_swallowed_and_output_is_kept():
    def move_gripper(robot, waypoints):
        print("moving")
        raise KeyboardInterrupt

    code = (
        "for attempt in range(3):\n"
        "    try:\n"
        "        move_gripper(0, [[0, 0, 0.02]])\n"
        "    except:\n"
        "        print('swallowed')\n"
        "    finally:\n"
        "        continue\n"
        "print('after')\n"
    )
    result = run_code(code, {"move_gripper": move_gripper})
    assert isinstance(result.signal, KeyboardInterrupt) and result.exception is None
    assert result.stdout == "moving\n"
    with pytest.raises(KeyboardInterrupt):
        result.raise_signal()


def test_no_file_or_foreign_memory_access_reachable_through_numpy():
    """Every public name reachable from the sandboxed numpy (module functions and the attributes
    of its classes) that reads or writes files or raw memory is refused by the policy; this fails
    when a numpy upgrade adds one."""
    import inspect
    import re

    from sufia.planner.sandbox_modules import SAFE_NUMPY
    from sufia.planner.sandbox_policy import FORBIDDEN_ATTRIBUTES

    risky = re.compile(r"file|load|save|dump|ctypes|pickle|memmap|txt|regex")
    reachable = set()
    for module in (SAFE_NUMPY, SAFE_NUMPY.linalg, SAFE_NUMPY.fft):
        for name in dir(module):
            reachable.add(name)
            value = getattr(module, name)
            if inspect.isclass(value):
                reachable.update(attr for attr in dir(value) if not attr.startswith("_"))
    exposed = sorted(name for name in reachable if risky.search(name) and name not in FORBIDDEN_ATTRIBUTES)
    assert exposed == []
    assert {"load", "save", "fromfile", "tofile", "memmap", "loadtxt", "savetxt"} <= FORBIDDEN_ATTRIBUTES


def test_numpy_is_an_allow_list_without_runners_raw_memory_object_dtypes_or_module_state():
    """What the red team used is not there; what plans use is; arrays over raw memory cannot be made."""
    import numpy

    from sufia.planner.sandbox_modules import SAFE_NUMPY

    exposed = set(dir(SAFE_NUMPY)) | {f"linalg.{n}" for n in dir(SAFE_NUMPY.linalg)} | {f"fft.{n}" for n in dir(SAFE_NUMPY.fft)}
    for absent in ("test", "linalg.test", "fft.test", "testing", "typecodes", "sctypeDict", "set_printoptions",
                   "printoptions", "seterr", "errstate", "object_", "void", "dtype", "frombuffer", "recarray",
                   "memmap", "frompyfunc", "lib", "ctypeslib", "fromfile"):
        assert absent not in exposed, absent
    assert {"array", "linspace", "cross", "linalg.norm", "arctan2", "pi", "float64", "fft.fft"} <= exposed
    assert exposed - {"ndarray", "linalg", "fft"} <= {n for n in dir(numpy)} | {f"linalg.{n}" for n in dir(numpy.linalg)} | {
        f"fft.{n}" for n in dir(numpy.fft)}
    result = run_code("a = np.zeros(3)\nprint(isinstance(a, np.ndarray), np.float64(1.5) * 2)\nb = np.ndarray((2,), 'O')", {})
    assert result.stdout == "True 3.0\n" and "NumpyRefused: np.ndarray(...) cannot be called" in result.exception
    for code in ("np.array([1, 2], dtype='O')", "np.empty(2, list)", "np.full(2, 0, [('a', 'O')])",
                 "np.asarray([1], dtype=dict)", "np.array([1]).reshape(1)\nnp.copy(np.zeros(2), buffer=1)"):
        assert "NumpyRefused" in run_code(code, {}).exception, code


@pytest.mark.parametrize("code", [
    "fmt = '{0.' + '_' * 2 + 'class' + '_' * 2 + '}'\nprint(fmt.format(1))",
    "print(str.format('{0.' + chr(95) * 2 + 'init' + chr(95) * 2 + '}', 1))",
    "f = ('{x.' + chr(95) + 'y}').format_map\nf({'x': 1})",
    "print(('{0.gi' + '_frame}').format((i for i in [1])))",
    "print(format('x', '>' + '9' * 12))",
    "print(('{:>' + '8' * 10 + '}').format('x'))",
])
def test_every_format_call_checks_its_format_string_at_run_time(code):
    result = run_code(code, {})
    assert result.accepted and "FormatRefused" in result.exception, result


def test_ordinary_formatting_is_untouched():
    result = run_code("print('{:.3f} {} {x}'.format(1.23456, [1], x='y'), format(2.5, '>6'), '{a}'.format_map({'a': 1}))", {})
    assert result.ok and result.stdout == "1.235 [1] y    2.5 1\n"


def test_compile_stage_syntax_errors_are_refusals():
    for code, message in (("return 1", "'return' outside function"), ("def f():\n    x = 1\n    global x", "global"),
                          ("yield 1", "'yield' outside function"), ("nonlocal x", "nonlocal")):
        result = run_code(code, {})
        assert not result.accepted and message in result.rejection, (code, result)
