"""The step's context (:class:`rlverify.testing.StepContext`): a step that declares ``context`` is
told the case's spaces, its call number and the kit's noise; one that does not is called as before.

The fields are compared with what the same call hands the step otherwise (the batch's shapes, the
Q-network's output width, the ``noise`` keywords), on the kit's own cases for every algorithm and
optimiser form; the noise is installed where a step draws its own, so that a step which keeps its
``torch.randn`` (or its ``Normal.rsample``) agrees, and the same step left to torch's draws is
caught.
"""

from __future__ import annotations

import contextlib
import inspect
import re
from collections.abc import Callable
from typing import Any

import pytest
import torch
from torch import Tensor

from rlverify.testing import StepContext, StepNoise, UpdateMismatch, check_update
from tests.testing import correct_steps as cs

pytestmark = pytest.mark.needs_torch

Seen = list[tuple[Any, dict[str, Any], StepContext]]

STEPS: list[tuple[str, Callable[..., None]]] = [
    ("dqn", cs.dqn_step),
    ("double_dqn", cs.double_dqn_step),
    ("ddpg", cs.ddpg_step),
    ("td3", cs.td3_step),
    ("td3", cs.td3_step_two_optimizers),
    ("sac", cs.sac_step_sb3),
    ("sac", cs.sac_step_fixed_alpha),
    ("sac", cs.sac_step_cleanrl_fresh_noise),
    ("sac", cs.sac_step_cleanrl_delayed),
]
"""A correct step of every algorithm, in each optimiser form (TD3's one- and two-optimiser forms;
SAC's automatic, fixed, fresh-noise and delayed ones)."""


def _told(step: Callable[..., None], body: Callable[..., None]) -> Callable[..., None]:
    """A step with ``step``'s signature and a ``context`` keyword after it, whose call is
    ``body(batch, context, keywords)``."""

    def told(batch: Any, *, context: StepContext, **keywords: Any) -> None:
        body(batch, context, keywords)

    signature = inspect.signature(step)
    extra = inspect.Parameter("context", inspect.Parameter.KEYWORD_ONLY)
    told.__signature__ = signature.replace(  # type: ignore[attr-defined]
        parameters=[*signature.parameters.values(), extra]
    )
    return told


def _recording(step: Callable[..., None], seen: Seen) -> Callable[..., None]:
    def body(batch: Any, context: StepContext, keywords: dict[str, Any]) -> None:
        seen.append((batch, dict(keywords), context))
        step(batch, **keywords)

    return _told(step, body)


def _runs(seen: Seen) -> list[list[StepContext]]:
    """The contexts of each run of a case, in call order: a run's networks are its own objects
    (``seen`` holds them, so no two runs share an ``id``)."""
    runs: dict[int, list[StepContext]] = {}
    for _, keywords, context in seen:
        first = keywords.get("q_network", keywords.get("actor"))
        runs.setdefault(id(first), []).append(context)
    return list(runs.values())


@pytest.mark.parametrize(("algorithm", "step"), STEPS, ids=lambda s: getattr(s, "__name__", s))
def test_the_context_tells_the_spaces_the_call_and_the_noise_of_each_call(
    algorithm: str, step: Callable[..., None]
) -> None:
    """The signature check takes ``context`` in every form, and each call's context matches what
    the call hands the step: ``[B, observation_size]`` observations; DQN's ``action_count`` is
    the Q-network's width, a continuous step's ``action_shape`` the batch's ``[A]`` in [−1, 1];
    TD3's and SAC's noises are the keywords' values, and nothing else has noise."""
    seen: Seen = []
    check_update(algorithm, _recording(step, seen), max_examples=3)
    assert seen
    for batch, keywords, context in seen:
        assert context.observation_size == batch.observations.shape[1]
        if algorithm in ("dqn", "double_dqn"):
            assert context.discrete
            assert context.action_count == keywords["q_network"](batch.observations).shape[1]
            assert (context.action_shape, context.action_low, context.action_high) == (None,) * 3
        else:
            assert not context.discrete
            assert context.action_count is None
            assert context.action_shape == tuple(batch.actions.shape[1:])
            assert (context.action_low, context.action_high) == (-1.0, 1.0)
        if algorithm in ("td3", "sac"):
            assert context.noise is not None
            names = ("noise", "next_noise", "temperature_noise")
            for name in names if algorithm == "sac" else names[:1]:
                if name in keywords:
                    assert torch.equal(getattr(context.noise, name), keywords[name]), name
            if algorithm == "td3":
                assert context.noise.next_noise is None
                assert context.noise.temperature_noise is None
        else:
            assert context.noise is None


@pytest.mark.parametrize(("algorithm", "step"), [STEPS[0], STEPS[3], STEPS[-1]])
def test_the_call_number_counts_each_cases_calls_from_one_as_the_reports_do(
    algorithm: str, step: Callable[..., None]
) -> None:
    """Every run of a case is told calls 1, 2, ..., n (the ``call N`` of a report), and a TD3 or
    SAC step's ``n_updates`` is its call number."""
    seen: Seen = []
    check_update(algorithm, _recording(step, seen), max_examples=3)
    runs = _runs(seen)
    assert runs
    for contexts in runs:
        assert [c.call for c in contexts] == list(range(1, len(contexts) + 1))
    assert any(len(contexts) > 1 for contexts in runs)
    for _, keywords, context in seen:
        if "n_updates" in keywords:
            assert keywords["n_updates"] == context.call


def _own_noise_td3(install: bool) -> Callable[..., None]:
    """CleanRL's TD3 update with its own smoothing draw, ``torch.randn`` of the action's shape
    (σ = 1: the kit's noise is the smoothing noise itself), inside the installed noise or not."""

    def body(batch: Any, context: StepContext, keywords: dict[str, Any]) -> None:
        assert context.noise is not None
        with context.noise.install() if install else contextlib.nullcontext():
            keywords["noise"] = torch.randn(tuple(batch.actions.shape)) * 1.0
        cs.td3_step(batch, **keywords)

    return _told(cs.td3_step, body)


def _own_noise_sac(*order: Any) -> Callable[..., None]:
    """Stable-Baselines3's SAC order with its own ``Normal.rsample`` draws, at the observations
    then at the next observations, inside the noise installed in ``order`` (none: torch's)."""

    def body(batch: Any, context: StepContext, keywords: dict[str, Any]) -> None:
        assert context.noise is not None
        shape = tuple(batch.actions.shape)
        normal = torch.distributions.Normal(torch.zeros(shape), torch.ones(shape))
        with context.noise.install(*order) if order else contextlib.nullcontext():
            keywords["noise"] = normal.rsample()
            keywords["next_noise"] = normal.rsample()
        cs.sac_step_sb3(batch, **keywords)

    return _told(cs.sac_step_sb3, body)


def test_a_td3_step_that_draws_torch_randn_agrees_with_the_kits_noise_installed() -> None:
    check_update("td3", _own_noise_td3(install=True), max_examples=10)


def test_the_same_td3_step_left_to_its_own_draws_is_caught() -> None:
    with pytest.raises(UpdateMismatch):
        check_update("td3", _own_noise_td3(install=False), max_examples=10)


def test_a_sac_step_that_samples_normal_rsample_agrees_with_the_noise_in_its_order() -> None:
    check_update("sac", _own_noise_sac("noise", "next_noise"), max_examples=10)


@pytest.mark.slow  # each failing SAC check runs a diagnosis: 5-15 s
@pytest.mark.parametrize("order", [(), ("next_noise", "noise")], ids=["own draws", "swapped"])
def test_the_sac_step_with_its_own_draws_or_the_order_swapped_is_caught(order: Any) -> None:
    # Caught or not is the first search's verdict: shrinking the case it found changes no part of it.
    with pytest.raises(UpdateMismatch):
        check_update("sac", _own_noise_sac(*order), max_examples=10, shrink=False)


def _masked(text: str) -> str:
    return re.sub(r"\d+\.\d+ s\b", "<seconds> s", text)


def _no_terminal(
    batch: Any, *, q_network: Any, target_network: Any, optimizer: Any, gamma: float
) -> None:
    """DQN bootstrapping through terminal states: a bug the kit names, with its words."""
    with torch.no_grad():
        y = batch.rewards + gamma * target_network(batch.next_observations).max(dim=1).values
    q = q_network(batch.observations).gather(1, batch.actions.unsqueeze(1)).squeeze(1)
    loss = torch.nn.functional.mse_loss(q, y)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def test_a_step_without_context_is_called_and_reported_as_before() -> None:
    """A step that does not declare ``context`` is not handed one (not even through
    ``**kwargs``), and declaring it changes no word of a report, agreeing or not."""
    given: list[set[str]] = []

    def open_ended(batch: Any, **keywords: Any) -> None:
        given.append(set(keywords))
        cs.dqn_step(batch, **keywords)

    check_update("dqn", open_ended, max_examples=3)
    assert given
    assert all("context" not in keys for keys in given)
    assert all({"q_network", "target_network", "optimizer", "gamma"} == keys for keys in given)

    plain = check_update("dqn", cs.dqn_step, max_examples=5)
    told = check_update("dqn", _recording(cs.dqn_step, []), max_examples=5)
    assert _masked(str(told)) == _masked(str(plain))
    with pytest.raises(UpdateMismatch) as without:
        check_update("dqn", _no_terminal, max_examples=20)
    with pytest.raises(UpdateMismatch) as with_context:
        check_update("dqn", _recording(_no_terminal, []), max_examples=20)
    assert with_context.value.bugs == without.value.bugs
    assert _masked(str(with_context.value)) == _masked(str(without.value))


def test_install_replaces_the_draws_of_the_noises_shape_in_order_and_no_more() -> None:
    """``torch.randn``, ``torch.randn_like`` and ``Tensor.normal_`` (under ``Normal.rsample``:
    ``loc + ε·scale``) of the noise's shape take the installed noises in order; other shapes
    are torch's; a draw too many, or too few by the end of the block, is an error; torch's own
    functions are back after the block."""
    first, second = torch.full((2, 1), 0.5), torch.full((2, 1), -1.0)
    noise = StepNoise(first, next_noise=second)
    normal = torch.distributions.Normal(torch.zeros(2, 1), torch.full((2, 1), 2.0))
    with noise.install("noise", "next_noise"):
        assert torch.equal(normal.rsample(), torch.full((2, 1), 1.0))
        assert torch.randn(3, 1).shape == (3, 1)  # another shape: torch's draw
        assert torch.equal(torch.randn_like(torch.zeros(2, 1)), second)
    with noise.install("next_noise"):
        assert torch.equal(torch.randn(2, 1), second)
    with noise.install():
        assert torch.equal(torch.empty(2, 1).normal_(0.0, 0.2), first)
        with pytest.raises(RuntimeError, match="beyond the 1"):
            normal.rsample()
    with pytest.raises(RuntimeError, match="drew 0 of 1"), noise.install():
        pass
    with (
        pytest.raises(ValueError, match="no temperature_noise"),
        noise.install("temperature_noise"),
    ):
        pass
    assert not torch.equal(torch.randn(2, 1), first)  # torch's own draw again
    assert torch.randn_like(first).shape == (2, 1)
    assert isinstance(torch.Tensor.normal_(torch.empty(2, 1)), Tensor)


def test_a_signature_mismatch_keeps_context_in_the_adapter_it_writes() -> None:
    """A step that names ``context`` and another parameter the contract calls otherwise is told
    so, and the adapter it is shown passes ``context`` on."""

    def step(
        batch: Any,
        *,
        q_network: Any,
        target_network: Any,
        optimizer: Any,
        discount: float,
        context: StepContext,
    ) -> None:
        raise AssertionError("never called: the signature does not fit")

    with pytest.raises(UpdateMismatch) as caught:
        check_update("dqn", step, max_examples=3)
    assert caught.value.bugs == ("signature",)
    assert "optimizer, gamma, context):" in str(caught.value)
    assert "discount=gamma, context=context)" in str(caught.value)
