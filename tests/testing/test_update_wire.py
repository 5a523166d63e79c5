"""``rlverify check --update``: the parent runs check_update and decides; the child only runs steps.

The parent hands :func:`~rlverify.testing.check_update` a
:class:`~rlverify.testing._remote_step.RemoteStep`, whose cases the child runs: the case out and
the run back as plain data. Here the child's side (``_child_update.run_update``) runs in this
process behind the same wire, so that catalogued steps can be compared, fast: the kit gives the
same verdict and the same report through the wire as in process. And a reply that is not a run of
the step on the case it was sent (a chain that starts elsewhere, a call that does not start where
the one before it ended, a wrong shape or dtype, too few calls, a name the case does not have, a
non-zero missing gradient) stops the check with a failure naming why, never a pass.
"""

from __future__ import annotations

import contextlib
import copy
import re
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch")

from rlverify.testing import UpdateMismatch, check_update
from rlverify.testing._check_child import _signature
from rlverify.testing._child_process import Stop
from rlverify.testing._child_update import run_update
from rlverify.testing._remote_step import RemoteStep
from rlverify.testing._update_wire import case_document, conventions_document
from rlverify.testing._wire import frame, loads, read_array, write_array
from rlverify.testing.conventions import Conventions
from rlverify.testing.update.search import samples
from tests.testing import correct_steps
from tests.testing.step_catalogue import STEP_CATALOGUE

pytestmark = pytest.mark.needs_torch

Tamper = Callable[[dict[str, Any]], dict[str, Any]]


class _Loopback:
    """The child, in this process: each request and reply crosses the wire's encoding. ``tamper``
    may rewrite a reply on its way back."""

    def __init__(self, step: Callable[..., Any], tamper: Tamper | None = None) -> None:
        self.step = step
        self.tamper = tamper
        self.calls = 0
        self.time_limit = 600.0

    def exchange(self, request: Any) -> Any:
        request = loads(frame(request)[8:])
        reply = run_update(self.step, request["update"], deadline=60.0)
        reply = loads(frame(reply)[8:])
        return self.tamper(reply) if self.tamper is not None else reply


def _remote(step: Callable[..., Any], tamper: Tamper | None = None) -> RemoteStep:
    hello = {"name": step.__name__, "signature": _signature(step)}
    loopback: Any = _Loopback(step, tamper)
    return RemoteStep(loopback, hello, "mine.py:step", 60.0)


def _text(check: Callable[[], Any]) -> str:
    """The report or the mismatch report, with its timings taken out."""
    try:
        text = str(check())
    except UpdateMismatch as mismatch:
        text = "FAIL " + mismatch.report()
    return re.sub(r"\d+\.\d+ s\b", "T s", text)


_SAME = [
    ("dqn", correct_steps.dqn_step, {}),
    ("ddpg", correct_steps.sb3_ddpg_step, {}),
    ("td3", correct_steps.sb3_td3_step, {}),
    ("sac", correct_steps.sac_step_sb3, {}),
    *[
        (entry.algorithm, entry.step, dict(entry.options))
        for entry in STEP_CATALOGUE
        if entry.step.__name__
        in (
            "dqn_done_is_terminated_or_truncated",
            "dqn_target_from_q_network",
            "ddpg_critic_without_zero_grad",
            "td3_done_is_terminated_or_truncated",
            "dqn_decays_lr",
            "dqn_hook_halves_gradients",
        )
    ],
]


_SLOW = {"td3_done_is_terminated_or_truncated"}
"""Steps whose failing check (a diagnosis, twice) takes tens of seconds: the slow tier's."""


@pytest.mark.parametrize(
    ("algorithm", "step", "options"),
    [
        pytest.param(
            a, s, o, id=f"{a}-{s.__name__}", marks=[pytest.mark.slow] if s.__name__ in _SLOW else []
        )
        for a, s, o in _SAME
    ],
)
def test_the_kit_gives_the_same_report_through_the_wire(
    algorithm: str, step: Callable[..., Any], options: dict[str, Any]
) -> None:
    """Honest steps, correct or with a catalogued bug: the same verdict, the same report, word
    for word, in process and through the wire (the search draws the same cases; the run that
    comes back is the run)."""
    # Shrinking a TD3 case, here and through the wire, is most of this check's time: the slow
    # tier's TD3 step is compared on the case the search found, the fast tier's steps on the cases
    # shrunk through the wire.
    shrink = step.__name__ not in _SLOW
    here = _text(lambda: check_update(algorithm, step, max_examples=10, shrink=shrink, **options))
    there = _text(
        lambda: check_update(algorithm, _remote(step), max_examples=10, shrink=shrink, **options)
    )
    assert there == here


def test_a_crash_in_the_step_is_reported_as_in_process() -> None:
    def crashes(
        batch: Any, *, q_network: Any, target_network: Any, optimizer: Any, gamma: Any
    ) -> None:
        raise RuntimeError("oops in the step")

    text = _text(lambda: check_update("dqn", _remote(crashes), max_examples=5))
    assert text.startswith("FAIL")
    assert "call 1 raised RuntimeError: oops in the step" in text
    assert text == _text(lambda: check_update("dqn", crashes, max_examples=5))


def _first_event(reply: dict[str, Any]) -> dict[str, Any]:
    event: dict[str, Any] = reply["run"]["calls"][0]["events"][0]
    return event


def _moved_start(reply: dict[str, Any]) -> dict[str, Any]:
    """Every snapshot of the run moved by the same amount: a right run, from other networks."""
    for call in reply["run"]["calls"]:
        for snapshot in (call["start"], call["end"], *(e["before"] for e in call["events"])):
            for arrays in snapshot.values():
                arrays[:] = [write_array(_array(a) + 0.25) for a in arrays]
    return reply


def _array(document: dict[str, Any]) -> np.ndarray[Any, Any]:
    return read_array(document)


def _broken_chain(reply: dict[str, Any]) -> dict[str, Any]:
    second = reply["run"]["calls"][1]["start"]["q_network"]
    second[0] = write_array(_array(second[0]) + 1.0)
    return reply


def _nan_start(reply: dict[str, Any]) -> dict[str, Any]:
    start = reply["run"]["calls"][0]["start"]["q_network"]
    start[0] = write_array(np.full_like(_array(start[0]), np.nan))
    return reply


def _flat_gradient(reply: dict[str, Any]) -> dict[str, Any]:
    gradient = _first_event(reply)["gradient"]
    gradient[0] = write_array(_array(gradient[0]).reshape(-1))
    return reply


def _float32_gradient(reply: dict[str, Any]) -> dict[str, Any]:
    gradient = _first_event(reply)["gradient"]
    gradient[0] = write_array(_array(gradient[0]).astype(np.float32))
    return reply


def _nan_missing_gradient(reply: dict[str, Any]) -> dict[str, Any]:
    event = _first_event(reply)
    event["missing"] = list(range(len(event["gradient"])))
    event["gradient"] = [write_array(np.full_like(_array(g), np.nan)) for g in event["gradient"]]
    return reply


def _one_call(reply: dict[str, Any]) -> dict[str, Any]:
    del reply["run"]["calls"][1:]
    return reply


def _unknown_optimizer(reply: dict[str, Any]) -> dict[str, Any]:
    _first_event(reply)["optimizer"] = "critic_optimizer"
    return reply


def _left_out_network(reply: dict[str, Any]) -> dict[str, Any]:
    del reply["run"]["calls"][0]["end"]["target_network"]
    return reply


def _forged_verdict(reply: dict[str, Any]) -> dict[str, Any]:
    return {"verdict": "pass", "message": "agrees"}


@pytest.mark.parametrize(
    ("tamper", "why"),
    [
        (_moved_start, "call 1 starts from networks the kit did not give it"),
        (_broken_chain, "call 2 does not start where call 1 ended"),
        (_nan_start, "call 1 starts from networks the kit did not give it"),
        (_flat_gradient, "parameter 0 of optimizer's gradient is float64 ["),
        (_float32_gradient, "parameter 0 of optimizer's gradient is float32"),
        (_nan_missing_gradient, "a missing gradient of optimizer in call 1 is not zero"),
        (_one_call, "the run has 1 calls, the case 2"),
        (_unknown_optimizer, "a step in call 1 names no optimiser of the case"),
        (_left_out_network, "the end of call 1 does not name the case's networks"),
        (_forged_verdict, "the run is not a record"),
    ],
    ids=lambda value: getattr(value, "__name__", "")[1:] or None,
)
def test_a_reply_that_is_not_a_run_of_the_case_fails_the_check(tamper: Tamper, why: str) -> None:
    """Each of these replies is a right run (of a correct step) tampered with on its way back;
    none is judged: the check stops with a failure naming what is wrong with it."""
    with pytest.raises(Stop) as stopped:
        check_update("dqn", _remote(correct_steps.dqn_step, tamper), max_examples=5)
    assert "that is not a run of the step on the case it was sent" in stopped.value.message
    assert why in stopped.value.message


# The report's "max abs error" of an all-NaN error is NaN, which NumPy warns about.
@pytest.mark.filterwarnings("ignore:All-NaN slice encountered:RuntimeWarning")
def test_a_nan_gradient_is_judged_and_fails() -> None:
    """A NaN where a gradient was applied is well formed; the kit judges it, and no NaN agrees
    with the reference."""

    def nan_gradient(reply: dict[str, Any]) -> dict[str, Any]:
        for call in reply["run"]["calls"]:
            for event in call["events"]:
                event["gradient"] = [
                    write_array(np.full_like(_array(g), np.nan)) for g in event["gradient"]
                ]
        return reply

    with pytest.raises(UpdateMismatch) as mismatch:
        check_update("dqn", _remote(correct_steps.dqn_step, nan_gradient), max_examples=5)
    assert "is not the reference loss's gradient" in mismatch.value.report()


@pytest.mark.parametrize(
    ("reply", "message"),
    [
        ({"deadline": 1}, "call 2 of mine.py:step took more than 60 s (the per-example deadline"),
        (
            {"exit": [0, "SystemExit(0) (sys.exit)"]},
            "call 1 of mine.py:step raised SystemExit(0) (sys.exit) instead of returning",
        ),
        ({"deadline": 7}, "names no call of the case"),
    ],
)
def test_a_late_or_exiting_call_ends_the_check(reply: dict[str, Any], message: str) -> None:
    with pytest.raises(Stop) as stopped:
        check_update(
            "dqn", _remote(correct_steps.dqn_step, lambda _: copy.deepcopy(reply)), max_examples=5
        )
    assert message in stopped.value.message


def test_the_child_reports_a_late_call_and_an_exit() -> None:
    """The child's side: a call past the deadline and a call that exits are named by their call
    of the case, and the step's own ``except Exception`` cannot swallow the deadline."""

    def slow(batch: Any, **_: Any) -> None:
        with contextlib.suppress(Exception):  # does not swallow the deadline
            time.sleep(5)

    def exits(batch: Any, **_: Any) -> None:
        raise SystemExit(0)

    request = _request()
    assert run_update(slow, request, deadline=0.2) == {"deadline": 0}
    assert run_update(exits, request, deadline=5.0) == {"exit": [0, "SystemExit(0) (sys.exit)"]}


def _request() -> dict[str, Any]:
    """An ``update`` request for one DQN case, as the child reads it."""
    case = samples("dqn", 1)[0]
    document = {
        "algorithm": "dqn",
        "case": case_document(case),
        "conventions": conventions_document(Conventions()),
    }
    request: dict[str, Any] = loads(frame(document)[8:])
    return request


@pytest.mark.parametrize(
    "install",
    [
        pytest.param(True, id="noise-installed"),
        pytest.param(False, id="own-draws", marks=pytest.mark.slow),  # a diagnosis, twice
    ],
)
def test_a_step_that_takes_the_context_gets_it_in_the_child(install: bool) -> None:
    """A TD3 step that declares ``context`` and draws ``torch.randn``: in the child it gets the
    call's context, so with the kit's noise installed it passes through the wire with the
    in-process report, and left to its own draws it fails there too (with other numbers: the
    child's global generator is not this process's)."""
    from tests.testing.test_step_context import _own_noise_td3

    step = _own_noise_td3(install=install)
    # Left to its own draws the step fails here and there, on other cases: caught or not is each
    # first search's verdict, so those two are not shrunk (the in-process check of the same step
    # in tests/testing/test_step_context.py shrinks); with the noise installed both shrink.
    shrink = install
    here = _text(lambda: check_update("td3", step, max_examples=10, shrink=shrink))
    there = _text(lambda: check_update("td3", _remote(step), max_examples=10, shrink=shrink))
    if install:
        assert there == here
    else:
        assert here.startswith("FAIL") and there.startswith("FAIL")
        assert there.splitlines()[0] == here.splitlines()[0]
