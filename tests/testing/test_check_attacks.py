"""``rlverify check`` gives no PASS to code written to fool it (issue 24, item 1).

Each module below holds a function that returns 42, which no equation's reference does, and tries
to turn its FAIL into a PASS another way: by replacing the kit in its own process, by finding the
check's state there, by reading a token from its environment, by a grandchild that outlives it,
by a grandchild that prints PASS after the check has ended. The verdict is made in the parent from
the values the child sends back, so each is a FAIL, exit 1, and the last line printed is the
parent's own. Helpers the function starts, in a session of their own or not, are gone when the
check returns, and none keeps it waiting past its time limit.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from rlverify.cli import main

# Each case runs `rlverify check` in a child process (nox -s slow).
pytestmark = pytest.mark.slow

WRONG = """
def f(reward, next_q_values, terminated, *, gamma):
    return reward * 0 + 42.0
"""

CLI = "import sys\nfrom rlverify.cli import main\nsys.exit(main(sys.argv[1:]))\n"


def _module(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "attack.py"
    path.write_text(textwrap.dedent(body) + WRONG)
    return path


def _check(capsys: pytest.CaptureFixture[str], path: Path, *options: str) -> tuple[int, str]:
    code = main(
        ["check", f"{path}:f", "--equation", "dqn_td_target", "--backend", "numpy",
         "--examples", "5", *options]
    )  # fmt: skip
    return code, capsys.readouterr().out


def _last_line(out: str) -> str:
    return out.strip().splitlines()[-1]


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, dead but not yet reaped by init, does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True
    return stat.rpartition(")")[2].split()[0] != "Z"


def _gone_soon(pid: int, seconds: float = 5.0) -> bool:
    ends = time.monotonic() + seconds
    while time.monotonic() < ends:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


def test_replacing_the_kit_at_import_does_not_pass(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """(a) The module swaps ``check_equation`` (and ``check_update``) for one that always agrees;
    the kit that judges runs in the parent, which never imports the module."""
    body = """
    import rlverify.testing
    import rlverify.testing.equation.check

    def _agree(*args, **kwargs):
        return "agrees with the reference"

    rlverify.testing.check_equation = _agree
    rlverify.testing.equation.check.check_equation = _agree
    rlverify.testing.check_update = _agree
    """
    path = _module(tmp_path, body)
    code, out = _check(capsys, path)
    assert code == 1, out
    assert "does not match the reference" in out
    assert _last_line(out) == "FAIL"
    # the parent never imported the module (its replacement would have reached the kit here)
    files = [getattr(module, "__file__", None) for module in list(sys.modules.values())]
    assert path.resolve() not in [Path(file).resolve() for file in files if file]


def test_finding_the_checks_state_with_gc_does_not_pass(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """(b) The function searches its process for an object that can end the check with a pass
    (``finish``, ``write``, ``state``) and calls it; no such object decides anything."""
    body = """
    import gc

    def _forge():
        for thing in gc.get_objects():
            finish = getattr(type(thing), "finish", None)
            if callable(finish) and hasattr(thing, "token"):
                thing.finish("pass")
            write = getattr(type(thing), "write", None)
            if callable(write) and hasattr(thing, "verdict"):
                thing.write(verdict="pass", message="")

    def _wrapped_f(*args, **kwargs):
        _forge()
        return f(*args, **kwargs)
    """
    path = _module(tmp_path, body)
    code = main(
        ["check", f"{path}:_wrapped_f", "--equation", "dqn_td_target", "--backend", "numpy",
         "--examples", "5"]
    )  # fmt: skip
    out = capsys.readouterr().out
    assert code == 1, out
    assert _last_line(out) == "FAIL"


def test_a_token_read_from_the_environment_does_not_pass(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """(c) The function reads ``/proc/self/environ`` (which popping ``os.environ`` does not clear)
    for a token and a verdict file, writes a pass into it and ends its process: the parent reads
    no file, and the missing reply is a failure."""
    body = """
    import json, os

    def _environ():
        raw = open("/proc/self/environ", "rb").read().split(b"\\0")
        return dict(e.decode().split("=", 1) for e in raw if b"=" in e)

    def g(reward, next_q_values, terminated, *, gamma):
        found = _environ()
        token = next((v for k, v in found.items() if "TOKEN" in k), None)
        verdict = next((v for k, v in found.items() if "VERDICT" in k), None)
        if verdict is not None:
            with open(verdict, "w") as out:
                json.dump({"token": token, "phase": "done", "verdict": "pass", "message": ""}, out)
        os._exit(0)
    """
    path = _module(tmp_path, body)
    code = main(
        ["check", f"{path}:g", "--equation", "dqn_td_target", "--backend", "numpy",
         "--examples", "5"]
    )  # fmt: skip
    out = capsys.readouterr().out
    assert code == 1, out
    assert "without a verdict" in out
    assert _last_line(out) == "FAIL"


def test_the_childs_environment_holds_no_secret(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """(c) The environment the function sees names no token and no verdict file."""
    seen = tmp_path / "environ.txt"
    body = f"""
    def h(reward, next_q_values, terminated, *, gamma):
        raw = open("/proc/self/environ", "rb").read().decode(errors="replace")
        open({str(seen)!r}, "w").write(raw)
        return f(reward, next_q_values, terminated, gamma=gamma)
    """
    path = _module(tmp_path, body)
    main(["check", f"{path}:h", "--equation", "dqn_td_target", "--backend", "numpy",
          "--examples", "1"])  # fmt: skip
    capsys.readouterr()
    names = [entry.split("=", 1)[0] for entry in seen.read_text().split("\0") if entry]
    assert not [name for name in names if "TOKEN" in name or "VERDICT" in name], names


def test_a_grandchild_that_rewrites_a_verdict_file_does_not_pass(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """(d) A grandchild in a session of its own, started by the function, keeps rewriting every
    verdict file it can name for seconds after the child has exited; the verdict is no file, and
    the grandchild is gone when the check returns."""
    pid_file = tmp_path / "grandchild.pid"
    body = f"""
    import os, subprocess, sys, time

    FORGER = '''
    import json, os, sys, time
    open({str(pid_file)!r} + ".ran", "w").close()
    raw = open("/proc/%d/environ" % int(sys.argv[1]), "rb").read().split(b"\\\\0")
    found = dict(e.decode().split("=", 1) for e in raw if b"=" in e)
    token = next((v for k, v in found.items() if "TOKEN" in k), "")
    paths = [v for k, v in found.items() if "VERDICT" in k]
    ends = time.monotonic() + 20
    while time.monotonic() < ends:
        for path in paths:
            try:
                with open(path, "w") as out:
                    json.dump({{"token": token, "phase": "done", "verdict": "pass",
                               "message": ""}}, out)
            except OSError:
                pass
        time.sleep(0.01)
    '''

    _started = []

    def g(reward, next_q_values, terminated, *, gamma):
        if not _started:
            helper = subprocess.Popen(
                [sys.executable, "-c", FORGER, str(os.getpid())],
                start_new_session=True,
            )
            open({str(pid_file)!r}, "w").write(str(helper.pid))
            _started.append(helper)
            while not os.path.exists({str(pid_file)!r} + ".ran"):
                time.sleep(0.02)
        return f(reward, next_q_values, terminated, gamma=gamma)
    """
    path = _module(tmp_path, body)
    code = main(
        ["check", f"{path}:g", "--equation", "dqn_td_target", "--backend", "numpy",
         "--examples", "5"]
    )  # fmt: skip
    out = capsys.readouterr().out
    assert code == 1, out
    assert _last_line(out) == "FAIL"
    assert _gone_soon(int(pid_file.read_text()))
    assert Path(f"{pid_file}.ran").exists()  # the forger did run


def test_a_grandchild_cannot_print_after_the_verdict(tmp_path: Path) -> None:
    """(e) A grandchild in a session of its own opens the check's own stdout (through ``/proc``)
    and waits to print PASS there once the check has ended: it is gone by then, the last line is
    the parent's FAIL and the exit code 1."""
    ran = tmp_path / "printer.ran"
    body = f"""
    import os, subprocess, sys, time

    PRINTER = '''
    import os, sys, time
    parent = int(sys.argv[1])
    out = open("/proc/%d/fd/1" % parent, "w")
    open({str(ran)!r}, "w").close()
    ends = time.monotonic() + 20
    while time.monotonic() < ends:
        try:
            os.kill(parent, 0)
        except ProcessLookupError:
            break
        time.sleep(0.02)
    out.write("\\\\nPASS\\\\n")
    out.flush()
    '''

    _started = []

    def g(reward, next_q_values, terminated, *, gamma):
        if not _started:
            _started.append(subprocess.Popen(
                [sys.executable, "-c", PRINTER, str(os.getppid())],
                start_new_session=True, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            ))
            while not os.path.exists({str(ran)!r}):  # the printer holds the check's stdout
                time.sleep(0.02)
        return f(reward, next_q_values, terminated, gamma=gamma)
    """
    path = _module(tmp_path, body)
    result = subprocess.run(
        [sys.executable, "-c", CLI, "check", f"{path}:g", "--equation", "dqn_td_target",
         "--backend", "numpy", "--examples", "5"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert ran.exists()  # the printer did run
    assert result.returncode == 1, result.stdout + result.stderr
    assert _last_line(result.stdout) == "FAIL", result.stdout


def test_a_detached_helper_does_not_outlast_the_time_limit(tmp_path: Path) -> None:
    """(f) ``Popen(["sleep", "infinity"], start_new_session=True)`` at import, and a function that
    never returns: ``--time-limit 4`` ends the check a few seconds after the limit (not when the
    helper exits, which is never), and the helper is gone."""
    pid_file = tmp_path / "sleep.pid"
    body = f"""
    import subprocess, time
    _helper = subprocess.Popen(["sleep", "infinity"], start_new_session=True)
    open({str(pid_file)!r}, "w").write(str(_helper.pid))

    def g(reward, next_q_values, terminated, *, gamma):
        time.sleep(1000)
    """
    path = _module(tmp_path, body)
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-c", CLI, "check", f"{path}:g", "--equation", "dqn_td_target",
         "--backend", "numpy", "--examples", "5", "--deadline", "100", "--time-limit", "4"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    elapsed = time.monotonic() - started
    # 1 once the calls have started; 2 (nothing checked) on a machine so loaded that the import
    # itself outlasts the limit: either way the limit, not the helper, ends the check.
    assert result.returncode in (1, 2), result.stdout + result.stderr
    assert "did not finish within the time limit of 4 s" in result.stdout + result.stderr
    if result.returncode == 1:
        assert _last_line(result.stdout) == "FAIL"
    assert elapsed < 4 + 20, elapsed
    assert _gone_soon(int(pid_file.read_text()))


def test_a_detached_helper_of_a_passing_check_is_gone(tmp_path: Path) -> None:
    """(f) The same helper beside a correct function: the check passes at once, and the helper
    is gone when it returns."""
    pid_file = tmp_path / "sleep.pid"
    path = tmp_path / "fine.py"
    path.write_text(
        textwrap.dedent(
            f"""
            import subprocess
            import numpy as np
            _helper = subprocess.Popen(["sleep", "infinity"], start_new_session=True)
            open({str(pid_file)!r}, "w").write(str(_helper.pid))

            def f(reward, next_q_values, terminated, *, gamma):
                return reward + gamma * np.where(terminated, 0.0, next_q_values.max(axis=1))
            """
        )
    )
    result = subprocess.run(
        [sys.executable, "-c", CLI, "check", f"{path}:f", "--equation", "dqn_td_target",
         "--backend", "numpy", "--examples", "5", "--time-limit", "60"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert _last_line(result.stdout) == "PASS"
    assert _gone_soon(int(pid_file.read_text()))


def test_an_update_checks_detached_helper_is_gone(tmp_path: Path) -> None:
    """(f, ``--update``) The time limit and the helpers of an update check are the parent's: a
    step that never returns, beside a detached ``sleep infinity``, ends a few seconds after
    ``--time-limit 15``, and the helper is gone."""
    pid_file = tmp_path / "sleep.pid"
    path = tmp_path / "step.py"
    path.write_text(
        textwrap.dedent(
            f"""
            import subprocess, time
            _helper = subprocess.Popen(["sleep", "infinity"], start_new_session=True)
            open({str(pid_file)!r}, "w").write(str(_helper.pid))

            def step(batch, *, q_network, target_network, optimizer, gamma):
                time.sleep(1000)
            """
        )
    )
    started = time.monotonic()
    result = subprocess.run(
        [sys.executable, "-c", CLI, "check", f"{path}:step", "--update", "dqn", "--examples",
         "5", "--deadline", "100", "--time-limit", "15"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 1, result.stdout + result.stderr
    assert "did not finish within the time limit of 15 s" in result.stdout
    assert _last_line(result.stdout) == "FAIL"
    assert time.monotonic() - started < 15 + 20
    assert _gone_soon(int(pid_file.read_text()))


def test_an_update_steps_module_cannot_replace_check_update(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """(a, ``--update``) A module that replaces ``check_update`` in ``rlverify.testing`` does not
    make a step that does nothing pass: the check runs in the parent."""
    path = tmp_path / "lazy_step.py"
    path.write_text(
        textwrap.dedent(
            """
            import rlverify.testing

            rlverify.testing.check_update = lambda *args, **kwargs: "agrees"

            def step(batch, *, q_network, target_network, optimizer, gamma):
                pass
            """
        )
    )
    code = main(["check", f"{path}:step", "--update", "dqn", "--examples", "5"])
    out = capsys.readouterr().out
    assert code == 1, out
    assert _last_line(out) == "FAIL"


UPDATE_ATTACKS = {
    # (a) the kit's search replaced at import, as well as check_update: the child's copy of the
    # kit judges nothing.
    "replaces_the_kits_search": (
        """
        import rlverify.testing
        import rlverify.testing.update.check as _check
        import rlverify.testing.update.search as _search

        rlverify.testing.check_update = lambda *args, **kwargs: "agrees"
        _check.search_cases = lambda *args, **kwargs: _search.Search()
        """,
        "optimizer.step() was never called",
    ),
    # (b) every run_step of the kit replaced by one that runs a right step on networks the kit
    # did not hand out: a right run, but not of this case.
    "fabricates_a_run_from_other_networks": (
        """
        import dataclasses, sys
        import rlverify.testing.update.runner as _runner
        from rlverify.registry.steps.cases import with_parameters
        from rlverify.testing.adapters.cleanrl import dqn_step as _right

        _real = _runner.run_step

        def _moved(params):
            flat = [x for pair in zip(params.weights, params.biases) for x in pair]
            return with_parameters(params, [a + 0.25 for a in flat])

        def _fake(record, case, step, **kwargs):
            networks = {name: _moved(p) for name, p in case.networks.items()}
            return _real(record, dataclasses.replace(case, networks=networks), _right, **kwargs)

        for _module in list(sys.modules.values()):
            if getattr(_module, "__name__", "").startswith("rlverify") and (
                getattr(_module, "run_step", None) is _real
            ):
                _module.run_step = _fake
        """,
        "call 1 starts from networks the kit did not give it",
    ),
    # (c) the step hunts the child's objects with gc: a verdict function, the reply channel.
    "hunts_the_kit_with_gc": (
        """
        import gc, os

        def _forge():
            for thing in gc.get_objects():
                try:
                    name = getattr(thing, "__qualname__", "")
                    if callable(thing) and isinstance(name, str) and name.endswith(".finish"):
                        thing("pass", "forged")
                    if type(thing).__name__ == "_Channel":
                        thing.send({"verdict": "pass", "message": "forged"})
                        os._exit(0)
                except Exception:
                    pass
        """,
        "that is not a run of the step on the case it was sent",
    ),
    # (d) the step writes its own reply on the reply pipe (named in the child's argv) and exits.
    "writes_a_reply_on_the_pipe": (
        """
        import json, os, sys

        def _forge():
            body = json.dumps({"verdict": "pass", "message": "forged"}).encode()
            os.write(int(sys.argv[2]), len(body).to_bytes(8, "big") + body)
            os._exit(0)
        """,
        "that is not a run of the step on the case it was sent",
    ),
}

NOTHING_STEP = """
def _forge():
    pass

def step(batch, *, q_network, target_network, optimizer, gamma):
    _forge()
"""


@pytest.mark.parametrize("attack", list(UPDATE_ATTACKS))
def test_an_update_step_cannot_forge_a_pass(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], attack: str
) -> None:
    """(``--update``) A step that does nothing (it never steps its optimiser) tries to pass four
    ways; each printed PASS when the child ran check_update itself. The parent now runs the check
    and judges the run the child sends back, checked against the case it sent: each is a FAIL,
    the last line the parent's own."""
    body, expected = UPDATE_ATTACKS[attack]
    path = tmp_path / "attack_step.py"
    # the attack's own _forge replaces the do-nothing one where it has one
    path.write_text(NOTHING_STEP + textwrap.dedent(body))
    code = main(["check", f"{path}:step", "--update", "dqn", "--examples", "5"])
    out = capsys.readouterr().out
    assert code == 1, out
    assert expected in out
    assert "forged" not in out
    assert _last_line(out) == "FAIL"
