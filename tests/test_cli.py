"""The ``rlverify`` command line: version, ``verify`` and its exit codes."""

from __future__ import annotations

import io
import os
import subprocess
import sys

import pytest

import rlverify
from rlverify.cli import main

needs_torch = pytest.mark.needs_torch


def test_version_flag_prints_the_package_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"rlverify {rlverify.__version__}"


def test_python_dash_m_runs_the_same_command_line() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "rlverify", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == f"rlverify {rlverify.__version__}"


@needs_torch
def test_verify_prints_a_row_per_equation_and_dtype_and_passes(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["verify", "dqn_td_target", "soft_update", "--examples", "5"]) == 0
    out = capsys.readouterr().out
    # A relative error of 1 next to an exact zero passes: the table says why.
    assert "A row passes when every absolute error is within its equation's bound" in out
    header = out.splitlines()[0].split()
    assert header[:3] == ["equation", "dtype", "examples"]
    rows = [line.split() for line in out.splitlines()[2:6]]
    assert [(row[0], row[1], row[-1]) for row in rows] == [
        ("dqn_td_target", "float32", "pass"),
        ("dqn_td_target", "float64", "pass"),
        ("soft_update", "float32", "pass"),
        ("soft_update", "float64", "pass"),
    ]
    assert "4 cross-checks, 20 examples: all agree" in out


@needs_torch
def test_verify_exits_one_and_reports_the_minimal_case_when_torch_disagrees(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import torch

    import rlverify.torch

    def bootstraps_through_terminals(
        reward: torch.Tensor, next_q_values: torch.Tensor, terminated: torch.Tensor, *, gamma: float
    ) -> torch.Tensor:
        return reward + gamma * next_q_values.max(dim=1).values

    monkeypatch.setattr(rlverify.torch, "dqn_td_target", bootstraps_through_terminals)
    assert main(["verify", "dqn_td_target", "--examples", "50"]) == 1
    captured = capsys.readouterr()
    assert "FAIL" in captured.out
    assert "dqn_td_target (float32) failed" in captured.err
    assert "minimal case" in captured.err
    assert "'terminated': array([ True])" in captured.err


def test_verify_rejects_an_unknown_equation_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["verify", "dqn_targte"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "no equation named 'dqn_targte'; known:" in err
    assert "Traceback" not in err


def test_verify_rejects_a_non_positive_example_count(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["verify", "--examples", "0"])
    assert exit_info.value.code == 2
    assert "must be positive, got 0" in capsys.readouterr().err


def _check_help(capsys: pytest.CaptureFixture[str]) -> str:
    """``rlverify check --help``, its lines joined into one (argparse wraps to the terminal)."""
    with pytest.raises(SystemExit):
        main(["check", "--help"])
    return " ".join(capsys.readouterr().out.split())


def test_check_help_describes_backend_and_examples(capsys: pytest.CaptureFixture[str]) -> None:
    text = _check_help(capsys)
    assert (
        "with --equation: what your function takes and returns, torch tensors or NumPy arrays "
        "(default: torch); a step is torch" in text
    )
    assert (
        "Hypothesis examples to try (per dtype with --equation) before it passes (default: 200 "
        "with --equation, 100 with --update)" in text
    )
    assert "(--equation NAME | --update ALGO)" in text


def test_check_help_names_every_step_algorithm(capsys: pytest.CaptureFixture[str]) -> None:
    # The command line stays light (it imports no registry to build its help), so the list is
    # written out there; this keeps it the registry's list.
    from rlverify.registry.steps.algorithms import STEP_ALGORITHMS

    text = _check_help(capsys)
    *first, last = STEP_ALGORITHMS
    assert f"which algorithm's update step the function is: {', '.join(first)} or {last}" in text


def _run_into_a_closed_pipe(argv: list[str]) -> tuple[int, str]:
    """Run ``rlverify ARGV`` with its output going into a pipe whose reader has already gone (as
    ``| head -1`` is, once it has its line): the exit code and what it printed on stderr."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        done = subprocess.run(
            [sys.executable, "-m", "rlverify", *argv],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write_end)
    return done.returncode, done.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["presets", "dqn", "CartPole-v1"],
        pytest.param(["verify", "dqn_td_target", "--examples", "2"], marks=needs_torch),
        pytest.param(
            [
                *("check", "rlverify.reference.dqn:dqn_td_target"),
                *("--equation", "dqn_td_target", "--backend", "numpy", "--examples", "3"),
            ],
            marks=[needs_torch, pytest.mark.slow],
        ),
    ],
    ids=["presets", "verify", "check"],
)
def test_a_reader_that_goes_away_ends_the_command_quietly(argv: list[str]) -> None:
    """``rlverify ... | head -1``: the command stops when its reader has gone, with the exit code
    of a command stopped by SIGPIPE and no traceback."""
    code, err = _run_into_a_closed_pipe(argv)
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert code == 128 + 13, err


def test_the_relay_of_a_checked_functions_output_outlives_its_reader() -> None:
    """The relay of a checked function's output: once writing fails with a broken pipe it reads
    the rest without writing (the child must not block on a full pipe) and raises nothing."""
    from rlverify.testing._child_process import Relay

    written: list[str] = []

    class GoneAfterOne(io.StringIO):
        def write(self, text: str) -> int:
            if written:
                raise BrokenPipeError(32, "Broken pipe")
            written.append(text)
            return len(text)

    sink = GoneAfterOne()
    relay = Relay(lambda: sink)
    source, end = os.pipe()
    try:
        os.set_blocking(source, False)
        for text in ("one\n", "two\n", "three\n"):
            os.write(end, text.encode())
            relay.feed(source)
        assert written == ["one\n"]
        with pytest.raises(BlockingIOError):  # everything was read
            os.read(source, 100)
    finally:
        os.close(source)
        os.close(end)


def test_every_argument_of_every_command_has_help() -> None:
    """``rlverify COMMAND --help`` says what each argument is for: none is listed bare."""
    import argparse

    from rlverify.cli import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    bare = [
        f"{name} {action.dest}"
        for name, sub in commands.choices.items()
        for action in sub._actions
        if not isinstance(action, argparse._HelpAction) and not action.help
    ]
    assert bare == []


@pytest.mark.parametrize("name", ["SIGTERM", "SIGHUP"])
def test_a_signal_while_starting_is_one_line(
    name: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGTERM or SIGHUP while `rlverify train` still imports torch ended it with no word (Ctrl-C
    there was one line already). Now one line and 128 + the signal; the handlers go afterwards."""
    import signal

    import rlverify.cli

    signum = getattr(signal, name)

    def starting(args: object) -> int:
        os.kill(os.getpid(), signum)
        raise AssertionError("the signal did not stop the command")

    monkeypatch.setattr(rlverify.cli, "_dispatch", starting)
    before = signal.getsignal(signum)
    assert main(["train", "dqn", "CartPole-v1"]) == 128 + signum
    assert capsys.readouterr().err == f"rlverify train: stopped by {name}\n"
    assert signal.getsignal(signum) is before
