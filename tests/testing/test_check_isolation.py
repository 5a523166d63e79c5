"""``rlverify check`` cannot be fooled into a pass: the function runs in a child process, and the
verdict is made from what that process sends back (tests/testing/test_check_attacks.py tries to
forge one).

Any exit, exception or missing verdict is a failure with its own message; a call past the deadline
or a check past the time limit fails; an import that never returns is bounded; Ctrl-C is one line.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rlverify.cli import main
from rlverify.testing.commands import check_command

# Child processes run to their deadlines and time limits (nox -s slow).
pytestmark = pytest.mark.slow

CORRECT = """
import numpy as np

def td_target(reward, next_q_values, terminated, *, gamma):
    return reward + gamma * np.where(terminated, 0.0, next_q_values.max(axis=1))
"""


def _module(tmp_path: Path, body: str, name: str = "mine") -> Path:
    path = tmp_path / f"{name}.py"
    path.write_text(CORRECT + textwrap.dedent(body))
    return path


def _check(
    capsys: pytest.CaptureFixture[str], path: Path, attribute: str, *options: str
) -> tuple[int, str, str]:
    code = main(
        ["check", f"{path}:{attribute}", "--equation", "dqn_td_target", "--backend", "numpy",
         "--examples", "10", *options]
    )  # fmt: skip
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_the_correct_function_still_passes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = _check(capsys, _module(tmp_path, ""), "td_target")
    assert code == 0, out
    assert out.rstrip().endswith("PASS")


@pytest.mark.parametrize(
    ("body", "said"),
    [
        ("import sys\ndef f(*a, **k):\n    sys.exit(0)\n", "raised SystemExit(0) (sys.exit)"),
        ("def f(*a, **k):\n    raise SystemExit\n", "raised SystemExit(None) (sys.exit)"),
        ("def f(*a, **k):\n    raise KeyboardInterrupt\n", "raised KeyboardInterrupt"),
    ],
    ids=["sys.exit(0)", "SystemExit", "KeyboardInterrupt"],
)
def test_a_function_that_exits_fails(
    body: str, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = _check(capsys, _module(tmp_path, body), "f")
    assert code == 1, out
    assert f"call 1 of {tmp_path / 'mine.py'}:f {said} instead of returning" in out
    assert out.rstrip().endswith("FAIL")


def test_a_function_that_ends_the_process_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """os._exit(0) skips every handler: only the missing verdict tells."""
    body = "import os\ndef f(*a, **k):\n    print('PASS', flush=True)\n    os._exit(0)\n"
    code, out, _ = _check(capsys, _module(tmp_path, body), "f")
    assert code == 1, out
    assert "the process running the check exited with code 0 while checking" in out
    assert "without a verdict: does the function or its module call os._exit" in out
    assert out.rstrip().endswith("FAIL")


def test_a_function_that_kills_its_process_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    body = "import os, signal\ndef f(*a, **k):\n    os.kill(os.getpid(), signal.SIGKILL)\n"
    code, out, _ = _check(capsys, _module(tmp_path, body), "f")
    assert code == 1, out
    assert "the process running the check was killed by SIGKILL while checking" in out


@pytest.mark.parametrize(
    ("body", "said"),
    [
        ("import sys\nsys.exit(0)\n", "raised SystemExit(0) (sys.exit); a module under check"),
        ("raise KeyboardInterrupt\n", "raised KeyboardInterrupt; a module under check"),
        ("import os\nos._exit(0)\n", "ended the process that runs the check (exited with code 0)"),
    ],
    ids=["sys.exit(0)", "KeyboardInterrupt", "os._exit(0)"],
)
def test_a_module_that_exits_when_imported_is_one_line(
    body: str, said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _check(capsys, _module(tmp_path, body), "td_target")
    assert code == 2, err
    (line,) = err.strip().splitlines()
    assert line.startswith(f"rlverify check: error: importing {tmp_path / 'mine.py'}")
    assert said in line


def test_a_call_past_the_deadline_fails(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    body = "import time\ndef f(*a, **k):\n    while True:\n        time.sleep(1)\n"
    code, out, _ = _check(capsys, _module(tmp_path, body), "f", "--deadline", "0.5")
    assert code == 1, out
    assert "call 1 of" in out
    assert "took more than 0.5 s (the per-example deadline, --deadline)" in out
    assert out.rstrip().endswith("FAIL")


def test_a_call_that_swallows_the_deadline_fails_at_the_time_limit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A function that catches everything cannot be stopped from inside: the time limit ends its
    process."""
    body = """
    import time
    def f(*a, **k):
        while True:
            try:
                time.sleep(100)
            except BaseException:
                pass
    """
    code, out, _ = _check(
        capsys, _module(tmp_path, body), "f", "--deadline", "0.5", "--time-limit", "8"
    )
    assert code == 1, out
    assert "did not finish within the time limit of 8 s (--time-limit); it was stopped" in out
    assert out.rstrip().endswith("FAIL")


def test_an_import_that_never_returns_is_bounded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _check(
        capsys, _module(tmp_path, "import time\ntime.sleep(1000)\n"), "td_target",
        "--time-limit", "6",
    )  # fmt: skip
    assert code == 2, err
    (line,) = err.strip().splitlines()
    assert "did not finish within the time limit of 6 s (--time-limit); nothing was checked" in line


def test_a_long_check_prints_progress(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    body = "import time\ndef slow(*a, **k):\n    time.sleep(0.05)\n    return td_target(*a, **k)\n"
    path = _module(tmp_path, body)
    code = check_command(
        f"{path}:slow", equation="dqn_td_target", backend="numpy", examples=30, progress_every=0.5
    )
    captured = capsys.readouterr()
    assert code == 0, captured.out
    assert "calls so far (time limit 600 s)" in captured.err


@pytest.mark.parametrize("option", ["--deadline", "--time-limit"])
@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "soon"])
def test_bad_limits_are_refused(
    option: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["check", "x.py:f", "--equation", "dqn_td_target", option, value])
    assert exit_info.value.code == 2
    assert f"argument {option}: " in capsys.readouterr().err


def test_ctrl_c_ends_the_check_in_one_line(tmp_path: Path) -> None:
    """Ctrl-C while the function hangs: one line, exit 130, and the child process is gone."""
    pid_file = tmp_path / "child.pid"
    body = f"""
    import os, time
    def f(*a, **k):
        open({str(pid_file)!r}, "w").write(str(os.getpid()))
        print("started", flush=True)
        time.sleep(1000)
    """
    path = _module(tmp_path, body)
    code = "import sys\nfrom rlverify.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    process = subprocess.Popen(
        [sys.executable, "-c", code, "check", f"{path}:f", "--equation", "dqn_td_target",
         "--backend", "numpy"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert process.stdout is not None
    for _ in range(20):
        if process.stdout.readline().strip() == "started":
            break
    else:
        process.kill()
        raise AssertionError(process.communicate())
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGINT
    assert err.strip().splitlines() == ["rlverify check: interrupted"]
    with pytest.raises(ProcessLookupError):
        os.kill(int(pid_file.read_text()), 0)
