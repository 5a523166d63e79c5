"""The stand-in that ``rlverify check`` hands the kit in the parent judges as the function would.

The parent runs :func:`~rlverify.testing.check_equation` on a
:class:`~rlverify.testing._remote.RemoteFunction`, whose calls the child evaluates: arguments out
and the reply back as plain data. Here the child's evaluation (``_check_child._call``) runs in this
process behind the same wire, so that every catalogued bug can be compared, fast: the kit names
the same bugs through the wire as in process, the in-place writes, aliasing, ``.grad``, critic
calls and generator states included. And a reply that is not the protocol's (or that lies about
its inputs' kinds) stops the check with a failure, never a pass.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import pytest

pytest.importorskip("torch")

from rlverify.testing import EquationMismatch, check_equation
from rlverify.testing._check_child import _call, _signature
from rlverify.testing._child_process import Stop
from rlverify.testing._remote import RemoteFunction
from rlverify.testing._wire import frame, loads, write_array
from tests.testing.catalogue import CATALOGUE, Bug

pytestmark = pytest.mark.needs_torch


class _Loopback:
    """The child, in this process: each request and reply crosses the wire's encoding. ``tamper``
    may rewrite a reply on its way back."""

    def __init__(
        self,
        implementation: Callable[..., Any],
        tamper: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
    ) -> None:
        self.implementation = implementation
        self.tamper = tamper
        self.calls = 0
        self.exchanges = 0
        self.time_limit = 600.0

    def exchange(self, request: Any) -> Any:
        self.exchanges += 1
        request = loads(frame(request)[8:])
        reply = _call(self.implementation, request["call"], deadline=60.0)
        reply = loads(frame(reply)[8:])
        return self.tamper(reply) if self.tamper is not None else reply


def _remote(
    implementation: Callable[..., Any],
    backend: str,
    tamper: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
) -> RemoteFunction:
    hello = {"name": implementation.__name__, "signature": _signature(implementation)}
    loopback: Any = _Loopback(implementation, tamper)
    return RemoteFunction(loopback, hello, "mine.py:f", 60.0, backend == "torch")


def _bugs(implementation: Callable[..., Any], bug: Bug) -> tuple[str, ...]:
    try:
        check_equation(
            bug.equation,
            implementation,
            backend=bug.backend,  # type: ignore[arg-type]
            max_examples=50,  # as tests/testing/test_catalogue.py
            shrink=False,
            hazards=bug.hazards,  # type: ignore[arg-type]
        )
    except EquationMismatch as mismatch:
        return mismatch.bugs
    return ()


@pytest.mark.slow
@pytest.mark.parametrize("bug", CATALOGUE, ids=lambda bug: bug.id)
def test_the_kit_names_the_same_bugs_through_the_wire(bug: Bug) -> None:
    """Every catalogued bug: the diagnosis through the wire is the in-process one. The in-process
    diagnosis is the catalogue's ``(bug, *also)``: tests/testing/test_catalogue.py holds the same
    call (the same examples, no shrinking, the same hazards) in process to exactly that, in the
    same tier, so it is not run a second time here."""
    in_process = (bug.bug, *bug.also)
    assert _bugs(_remote(bug.implementation, bug.backend), bug) == in_process


def test_a_correct_torch_function_passes_through_the_wire() -> None:
    """Gradients, in-place target writes and generators come back as the kit needs them."""
    import rlverify.torch as implementations

    for name in ("dqn_loss", "actor_loss", "soft_update", "epsilon_greedy", "sac_actor_loss"):
        function = getattr(implementations, name)
        check_equation(name, _remote(function, "torch"), max_examples=10)


def _first_array(node: Any) -> dict[str, Any]:
    found: dict[str, Any] = node if node.get("t") in ("ndarray", "tensor") else node["items"][0]
    return found


def _object_dtype(reply: dict[str, Any]) -> dict[str, Any]:
    _first_array(reply["result"])["dtype"] = "object"
    return reply


def _short_bytes(reply: dict[str, Any]) -> dict[str, Any]:
    _first_array(reply["result"])["data"] = "AAAA"
    return reply


def _input_reshaped(reply: dict[str, Any]) -> dict[str, Any]:
    reply["leaves"][0]["value"] = write_array(__import__("numpy").zeros(3))
    return reply


def _input_missing(reply: dict[str, Any]) -> dict[str, Any]:
    reply["leaves"] = reply["leaves"][:-1]
    return reply


def _alias_out_of_range(reply: dict[str, Any]) -> dict[str, Any]:
    _first_array(reply["result"])["alias"] = 99
    return reply


def _unknown_kind(reply: dict[str, Any]) -> dict[str, Any]:
    reply["result"] = {"t": "pickle", "data": "gASVAAAAAAAAAAAu"}
    return reply


def _not_an_object(reply: dict[str, Any]) -> Any:
    del reply
    return ["pass"]


def _a_generator_never_sent(reply: dict[str, Any]) -> dict[str, Any]:
    reply = copy.deepcopy(reply)
    reply["generators"] = {"0": {"bit_generator": "MT19937", "state": {}}}
    return reply


@pytest.mark.parametrize(
    "tamper",
    [
        _object_dtype,
        _short_bytes,
        _input_reshaped,
        _input_missing,
        _alias_out_of_range,
        _unknown_kind,
        _not_an_object,
        _a_generator_never_sent,
    ],
    ids=lambda tamper: tamper.__name__.strip("_"),
)
def test_a_reply_that_is_not_the_protocols_fails_the_check(
    tamper: Callable[[dict[str, Any]], dict[str, Any]],
) -> None:
    """A malformed or lying reply to a correct function: the check stops with a failure that says
    the protocol was broken; it never passes."""
    import rlverify.reference as reference

    with pytest.raises(Stop, match="not the check's protocol"):
        check_equation(
            "dqn_td_target",
            _remote(reference.dqn_td_target, "numpy", tamper),
            backend="numpy",
            max_examples=5,
        )


def test_a_reply_with_the_right_values_is_a_pass() -> None:
    """The other side of the same coin: what the child says it returned is what the function
    returned; a child that sends the reference's values passes, as a function that calls the
    reference does (docs/safety.md: what the check does not guarantee)."""
    import rlverify.reference as reference

    check_equation(
        "dqn_td_target", _remote(reference.dqn_td_target, "numpy"), backend="numpy", max_examples=5
    )


def test_a_write_into_an_earlier_calls_input_reaches_the_parent() -> None:
    """A function that keeps call 1's ``reward`` and zeroes it during call 2: the child reports
    the write, and the parent's call-1 array is zeroed as it would be in process (so a kit that
    checks every call's inputs after all calls sees it)."""
    import numpy as np

    kept: list[Any] = []

    def remembers(reward: Any, next_q_values: Any, terminated: Any, *, gamma: float) -> Any:
        if kept:
            kept[0][...] = 0.0
        kept.append(reward)
        return reward + gamma * np.where(terminated, 0.0, next_q_values.max(axis=1))

    remote = _remote(remembers, "numpy")
    first = np.array([1.0, 2.0])
    arguments = (np.zeros((2, 3)), np.array([False, True]))
    remote(first, *arguments, gamma=0.9)
    assert first.tolist() == [1.0, 2.0]
    remote(np.array([3.0, 4.0]), *arguments, gamma=0.9)
    assert first.tolist() == [0.0, 0.0]


@pytest.mark.parametrize("draws", [True, False], ids=["global-generator", "its-rng"])
def test_a_draw_from_a_global_generator_shows_in_the_parent(draws: bool) -> None:
    """A function that draws from NumPy's global generator instead of the ``rng`` it is given:
    the parent's global generator moves too (the child's is another process's: here it is put
    back before the reply comes), so a kit that watches it sees the draw; one that keeps to its
    ``rng`` leaves it alone."""
    import numpy as np

    def greedy(q_values: Any, *, epsilon: float, rng: Any) -> Any:
        source = np.random if draws else rng
        return np.where(source.random(len(q_values)) < epsilon, 0, q_values.argmax(axis=1))

    saved: Any = np.random.get_state(legacy=True)  # noqa: NPY002

    def separate_process(reply: dict[str, Any]) -> dict[str, Any]:
        np.random.set_state(saved)  # noqa: NPY002
        return reply

    remote = _remote(greedy, "numpy", separate_process)
    remote(np.zeros((3, 2)), epsilon=0.5, rng=np.random.default_rng(0))
    after: Any = np.random.get_state(legacy=True)  # noqa: NPY002
    moved = not np.array_equal(after[1], saved[1]) or after[2] != saved[2]
    assert moved == draws


def test_repeated_calls_are_one_exchange_with_every_result_as_it_was() -> None:
    """``repeat``: the calls run one after another in the child (the generator it is given
    advancing), in one exchange; each result keeps the values it had when its call returned,
    though a later call writes into it, and the parent's generator ends where the last call left
    the child's, as after the same calls in process."""
    import torch

    buffer = torch.zeros(2)

    def reuses_its_output(q_values: Any, *, epsilon: float, rng: Any) -> Any:
        del q_values
        buffer.copy_(torch.rand(2, generator=rng) * epsilon)
        return buffer

    in_process = torch.Generator().manual_seed(3)
    expected = [reuses_its_output(None, epsilon=2.0, rng=in_process).clone() for _ in range(4)]
    remote = _remote(reuses_its_output, "torch")
    loopback: Any = remote.child
    through = torch.Generator().manual_seed(3)
    got = remote.repeat(4, (torch.zeros((2, 2)),), {"epsilon": 2.0, "rng": through})
    assert loopback.exchanges == 1
    assert [g.tolist() for g in got] == [e.tolist() for e in expected]
    assert torch.equal(through.get_state(), in_process.get_state())


def test_a_samplers_diagnosis_through_the_wire_repeats_its_calls_in_few_exchanges() -> None:
    """The kit judges a sampler over thousands of calls on the same rows: through the wire those
    are one exchange each time, not one per call (a buggy ``epsilon_greedy`` took about 26,000
    exchanges before)."""
    bug = next(b for b in CATALOGUE if b.id == "epsilon_greedy-argmin-torch")
    remote = _remote(bug.implementation, bug.backend)
    loopback: Any = remote.child
    assert _bugs(remote, bug) == ("argmin",)
    assert 0 < loopback.exchanges < 500
