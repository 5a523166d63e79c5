"""A training step is all or nothing.

Whatever raises inside a step (Ctrl-C, an env that fails, a network, the optimiser, a target update),
the agent is left at its last whole step: equal, bit for bit, to an uninterrupted run stopped there;
and what ``save()`` writes then loads and finishes the run exactly as if nothing had happened.
"""

from __future__ import annotations

import copy
import dataclasses
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
import torch

import rlverify.torch as rlt
from rlverify.agents import DDPG, DQN, DDPGConfig, DQNConfig, ReplayBuffer
from rlverify.agents.base import OffPolicyAgent
from rlverify.agents.networks import Actor, Critic, QNetwork
from rlverify.agents.noise import OrnsteinUhlenbeckNoise
from tests.agents.conftest import agent_state, state_equal

TOTAL = 240

DQN_CONFIG = DQNConfig(
    total_timesteps=TOTAL,
    learning_starts=50,
    batch_size=8,
    buffer_size=150,  # full after 150 steps: later adds overwrite, and must be taken back too
    hidden_sizes=(8,),
    train_freq=1,
    gradient_steps=2,  # two optimiser steps a step: the second can fail after the first
    target_update_interval=3,
    tau=0.5,
)
# Steps of four kinds: no tensor written (most), a target update only (every 3rd), gradient steps
# only (every 4th), both (every 12th): a take-back must restore exactly what each kind wrote.
SPARSE_DQN_CONFIG = dataclasses.replace(DQN_CONFIG, train_freq=4, target_update_interval=3)
DDPG_CONFIG = DDPGConfig(
    total_timesteps=TOTAL,
    learning_starts=50,
    batch_size=8,
    buffer_size=150,
    actor_hidden_sizes=(8,),
    critic_hidden_sizes=(8,),
)


def _make(algo: str) -> OffPolicyAgent[Any]:
    if algo == "dqn":
        return DQN("CartPole-v1", DQN_CONFIG, seed=3)
    if algo == "dqn-sparse":
        return DQN("CartPole-v1", SPARSE_DQN_CONFIG, seed=3)
    return DDPG("Pendulum-v1", DDPG_CONFIG, seed=3)


class _Boom(Exception):
    """Raised by a patched function at its k-th call."""


class _Reference:
    """The uninterrupted run: its state after every step, and after every reset.

    Both are whole states: an agent stopped between two steps has either not yet reset the env for
    the next episode (``after[n]``) or has (``reset[n]``, for a step ``n`` that ended an episode).
    """

    def __init__(self, algo: str) -> None:
        agent = _make(algo)
        self.after = [copy.deepcopy(_comparable(agent))]
        self.reset: dict[int, dict[str, Any]] = {}
        start = agent._start_episode

        def recording_start() -> None:
            start()
            self.reset[agent.num_timesteps] = copy.deepcopy(_comparable(agent))

        agent._start_episode = recording_start  # type: ignore[method-assign]

        def record(current: OffPolicyAgent[Any]) -> None:
            self.after.append(copy.deepcopy(_comparable(current)))

        agent.learn(TOTAL, callback=record)
        self.final = self.after[TOTAL]

    def matches(self, agent: OffPolicyAgent[Any]) -> bool:
        """``agent`` is in one of the run's whole states after as many steps."""
        state = _comparable(agent)
        steps = agent.num_timesteps
        if state_equal(state, self.after[steps]):
            return True
        return steps in self.reset and state_equal(state, self.reset[steps])


_REFERENCES: dict[str, _Reference] = {}


def _reference(algo: str) -> _Reference:
    if algo not in _REFERENCES:
        _REFERENCES[algo] = _Reference(algo)
    return _REFERENCES[algo]


def _comparable(agent: OffPolicyAgent[Any]) -> dict[str, Any]:
    state = agent_state(agent)
    if agent.num_timesteps == 0 and agent.episode.observation is None:
        # Before the first reset the env's generator is unseeded (gymnasium seeds it from the OS
        # when first asked); that reset seeds it from the agent's seed, so it does not matter.
        del state["env"]
    state["action_space"] = agent.env.action_space.np_random.bit_generator.state
    state["episode"] = [
        list(agent.episode.actions),
        agent.episode.total_return,
        agent.episode.length,
        list(agent.episode.loss_sums),
        agent.episode.loss_count,
        agent._last_losses,
    ]
    return state


def _failing(
    calls: set[int], after: bool, error: type[BaseException], agent: OffPolicyAgent[Any]
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Wrap a function so that its calls numbered in ``calls`` raise ``error``: before doing
    anything, or (``after``) once it has done its work, so that the step has changed whatever
    that function changes (an optimiser step taken, a target updated) when it fails. Only calls
    from ``agent``'s steps count: not those of a load's or a take-back's replay of the episode."""
    count = [0]

    def wrap(function: Callable[..., Any]) -> Callable[..., Any]:
        def patched(*args: Any, **kwargs: Any) -> Any:
            if agent._clock_start is None or agent._taking_back:
                return function(*args, **kwargs)
            count[0] += 1
            if count[0] in calls and not after:
                raise error
            result = function(*args, **kwargs)
            if count[0] in calls:
                raise error
            return result

        return patched

    return wrap


# (where, owner, attribute, calls): patch owner.attribute; ``calls`` number the calls that fail
# (spread over the warm-up, the updates, a full buffer; consecutive ones fail twice in a row). Each
# runs twice: failing before the function's work and after it.
LOCATIONS: dict[str, list[tuple[str, Any, str, list[int]]]] = {
    "dqn": [
        ("act", DQN, "_act", [1, 2, 49, 120, 151, 200]),
        ("env.step", gym.wrappers.TimeLimit, "step", [1, 30, 31, 160, 230]),
        ("env.reset", gym.wrappers.TimeLimit, "reset", [1, 2, 5, 6]),
        ("buffer.add", ReplayBuffer, "add", [1, 70, 151, 152, 180]),
        ("target update", rlt, "soft_update", [1, 20, 21, 60]),
        ("sample", ReplayBuffer, "sample", [1, 2, 3, 200, 301]),
        ("forward", QNetwork, "forward", [1, 2, 200, 523, 901]),
        ("td target", rlt, "double_dqn_td_target", [1, 2, 151, 300]),
        ("loss", rlt, "dqn_loss", [2, 97, 98]),
        ("backward", torch.Tensor, "backward", [1, 2, 150, 301]),
        ("clip", rlt, "clip_grad_norm", [1, 4, 99]),
        ("optimiser", torch.optim.Adam, "step", [1, 2, 3, 4, 181, 350]),
        ("finish episode", OffPolicyAgent, "_finish_episode", [1, 4, 5]),
    ],
    "dqn-sparse": [
        ("env.step", gym.wrappers.TimeLimit, "step", [52, 53, 54, 60, 61, 180]),
        ("target update", rlt, "soft_update", [1, 17, 18, 20, 61]),
        ("optimiser", torch.optim.Adam, "step", [1, 2, 7, 8, 60]),
        ("backward", torch.Tensor, "backward", [2, 5, 90]),
    ],
    "ddpg": [
        ("act", DDPG, "_act", [1, 60, 190]),
        ("env.step", gym.wrappers.TimeLimit, "step", [1, 100, 199, 200, 201]),  # around 200:
        ("env.reset", gym.wrappers.TimeLimit, "reset", [2]),  # Pendulum's time limit
        ("noise", OrnsteinUhlenbeckNoise, "sample", [1, 50, 150]),
        ("buffer.add", ReplayBuffer, "add", [1, 170]),
        ("critic target", rlt, "ddpg_critic_target", [1, 77]),
        ("critic forward", Critic, "forward", [1, 2, 3, 250]),
        ("actor forward", Actor, "forward", [2, 3, 301]),
        ("actor loss", rlt, "actor_loss", [1, 45]),
        ("backward", torch.Tensor, "backward", [1, 2, 3, 120]),
        ("optimiser", torch.optim.Adam, "step", [1, 2, 3, 4, 99, 100]),  # critic's, then actor's
        ("soft update", rlt, "soft_update", [1, 2, 3, 4, 101, 102]),  # actor's target, critic's
    ],
}

CASES = [
    pytest.param(algo, where, owner, attribute, calls, after, id=f"{algo}-{where}-{when}")
    for algo, locations in LOCATIONS.items()
    for where, owner, attribute, calls in locations
    if calls
    for after, when in ((False, "before"), (True, "after"))
    if not (after and where in ("env.reset", "finish episode"))
]


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "where", "owner", "attribute", "calls", "after"), CASES)
def test_an_interrupted_step_leaves_the_last_whole_step_and_resumes_bit_for_bit(
    algo: str,
    where: str,
    owner: Any,
    attribute: str,
    calls: list[int],
    after: bool,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """One run, failing at each of the listed calls of one function (Ctrl-C before the function's
    work, another exception after it). After each failure the agent is in the uninterrupted run's
    state after as many steps, and so is what it saves, once loaded; learn then goes on from
    there, and the run ends exactly where the uninterrupted one ends."""
    reference = _reference(algo)
    agent = _make(algo)
    error = _Boom if after else KeyboardInterrupt
    failing = _failing(set(calls), after, error, agent)
    monkeypatch.setattr(owner, attribute, failing(getattr(owner, attribute)))
    failures = 0
    while True:
        try:
            agent.learn(TOTAL)
            break
        except error:
            failures += 1
        assert reference.matches(agent), f"not a whole state after {agent.num_timesteps} steps"
        agent.save(tmp_path / "c.pt")
        assert reference.matches(type(agent).load(tmp_path / "c.pt"))
    monkeypatch.undo()
    assert failures == len(calls)
    assert state_equal(_comparable(agent), reference.final)
    resumed = type(agent).load(tmp_path / "c.pt").learn(TOTAL)
    assert state_equal(_comparable(resumed), reference.final)


@pytest.mark.slow
def test_every_location_is_reached(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each patched function is called at least as often as the largest k above (a case whose k
    is never reached would pass without testing anything)."""
    for algo, locations in LOCATIONS.items():
        counts: dict[str, int] = {}
        for where, owner, attribute, _ in locations:
            original = getattr(owner, attribute)

            def counted(
                *args: Any, _f: Any = original, _w: str = where, _c: Any = counts, **kwargs: Any
            ) -> Any:
                _c[_w] = _c.get(_w, 0) + 1
                return _f(*args, **kwargs)

            monkeypatch.setattr(owner, attribute, counted)
        _make(algo).learn(TOTAL)
        monkeypatch.undo()
        for where, _, _, calls in locations:
            assert counts.get(where, 0) >= max(calls, default=0), (algo, where, counts.get(where))


# -- real signals ----------------------------------------------------------------------------------


def _signal_at(k: int, times: int) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Send SIGINT ``times`` times to this process from inside the k-th call."""
    calls = [0]

    def wrap(function: Callable[..., Any]) -> Callable[..., Any]:
        def patched(*args: Any, **kwargs: Any) -> Any:
            calls[0] += 1
            if calls[0] == k:
                for _ in range(times):
                    signal.raise_signal(signal.SIGINT)
            return function(*args, **kwargs)

        return patched

    return wrap


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["dqn", "ddpg"])
def test_ctrl_c_finishes_the_step_then_stops(algo: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A first Ctrl-C inside a step (here: in the middle of the loss's backward pass) lets that
    step finish; learn then raises KeyboardInterrupt with the agent at that step."""
    reference = _reference(algo)
    agent = _make(algo)
    monkeypatch.setattr(torch.Tensor, "backward", _signal_at(30, 1)(torch.Tensor.backward))
    with pytest.raises(KeyboardInterrupt):
        agent.learn(TOTAL)
    monkeypatch.undo()
    assert 50 < agent.num_timesteps < TOTAL
    assert reference.matches(agent)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@pytest.mark.parametrize("algo", ["dqn", "ddpg"])
def test_a_second_ctrl_c_stops_at_once_and_takes_the_step_back(
    algo: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two Ctrl-C inside one step (an env that hangs, and an impatient user): the second raises
    there and then; the step is taken back, the agent is at the step before, and resumes."""
    reference = _reference(algo)
    agent = _make(algo)
    monkeypatch.setattr(
        gym.wrappers.TimeLimit, "step", _signal_at(120, 2)(gym.wrappers.TimeLimit.step)
    )
    with pytest.raises(KeyboardInterrupt):
        agent.learn(TOTAL)
    monkeypatch.undo()
    assert agent.num_timesteps == 119
    assert reference.matches(agent)
    agent.save(tmp_path / "c.pt")
    resumed = type(agent).load(tmp_path / "c.pt").learn(TOTAL)
    assert state_equal(_comparable(resumed), reference.final)


def test_a_callback_that_raises_leaves_its_whole_step(monkeypatch: pytest.MonkeyPatch) -> None:
    """The callback runs after the step is whole: an error there does not take the step back."""
    reference = _reference("dqn")
    agent = _make("dqn")

    def callback(current: OffPolicyAgent[Any]) -> None:
        if current.num_timesteps == 77:
            raise _Boom

    with pytest.raises(_Boom):
        agent.learn(TOTAL, callback=callback)
    assert agent.num_timesteps == 77
    assert reference.matches(agent)


# -- what a step with a target update and no gradient step copies ----------------------------------


def _every_tensor(agent: OffPolicyAgent[Any]) -> dict[int, tuple[str, torch.Tensor]]:
    """Every tensor of the agent's networks and optimisers, by identity, with a name and a copy."""
    found: dict[int, tuple[str, torch.Tensor]] = {}
    for name, value in vars(agent).items():
        if isinstance(value, torch.nn.Module):
            for key, tensor in [*value.named_parameters(), *value.named_buffers()]:
                found[id(tensor)] = (f"{name}.{key}", tensor.detach().clone())
        elif isinstance(value, torch.optim.Optimizer):
            for index, entry in enumerate(value.state.values()):
                for key, tensor in entry.items():
                    if isinstance(tensor, torch.Tensor):
                        found[id(tensor)] = (f"{name}.state.{index}.{key}", tensor.clone())
    return found


def _live(agent: OffPolicyAgent[Any]) -> dict[int, torch.Tensor]:
    live: dict[int, torch.Tensor] = {}
    for value in vars(agent).values():
        if isinstance(value, torch.nn.Module):
            live.update((id(t), t) for t in (*value.parameters(), *value.buffers()))
        elif isinstance(value, torch.optim.Optimizer):
            for entry in value.state.values():
                live.update((id(t), t) for t in entry.values() if isinstance(t, torch.Tensor))
    return live


@pytest.mark.parametrize("tau", [0.5, 1.0], ids=["soft", "hard"])
def test_a_target_update_writes_only_what_its_copy_holds(tau: float) -> None:
    """A step with a target update and no gradient step copies the target networks alone (not the
    online networks and optimiser state); every tensor the target update writes must be in that
    copy, or a take-back would leave it changed."""
    agent = DQN("CartPole-v1", dataclasses.replace(SPARSE_DQN_CONFIG, tau=tau), seed=3)
    agent.learn(62)  # optimiser state exists; step 63 is a target update alone
    config = agent.config  # as rlverify.agents.loop decides: a target update, no gradient step
    assert 63 % agent.target_update_interval == 0
    assert not (config.learning_starts < 63 and 63 % config.train_freq == 0)
    before = _every_tensor(agent)
    agent._update_targets()
    live = _live(agent)
    written = {
        key: name
        for key, (name, old) in before.items()
        if not torch.equal(live[key], old.view_as(live[key]))
    }
    assert written, "the target update wrote nothing: the test would test nothing"
    copied = {id(t) for t in agent._target_snapshot._tensors()}
    missed = sorted(name for key, name in written.items() if key not in copied)
    assert not missed, f"the target-only copy misses tensors the target update writes: {missed}"


@pytest.mark.parametrize("tau", [0.5, 1.0], ids=["soft", "hard"])
def test_a_target_only_step_that_fails_is_taken_back_whole(
    tau: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A step whose target update (and no gradient step) is done when the step raises: every
    network and optimiser tensor is back, bit for bit, as it was before the step."""
    agent = DQN("CartPole-v1", dataclasses.replace(SPARSE_DQN_CONFIG, tau=tau), seed=3)
    agent.learn(62)
    before = _every_tensor(agent)
    update = type(agent)._update_targets

    def update_then_fail(self: DQN) -> None:
        update(self)
        raise _Boom

    monkeypatch.setattr(DQN, "_update_targets", update_then_fail)
    with pytest.raises(_Boom):
        agent.learn(63)
    monkeypatch.undo()
    assert agent.num_timesteps == 62
    live = _live(agent)
    assert live.keys() == before.keys()
    changed = sorted(name for key, (name, old) in before.items() if not torch.equal(live[key], old))
    assert not changed, f"taken back, yet changed: {changed}"


def test_an_agent_that_names_no_target_networks_copies_all_of_them_on_a_target_only_step() -> None:
    """An agent class that does not say which modules its target update writes (DDPG: its targets
    follow its gradient steps) gets every module in its target-only copy, never fewer: an empty
    default would leave a target update that a subclass adds unprotected."""
    agent = DDPG("Pendulum-v1", DDPGConfig(learning_starts=64, batch_size=8), seed=0)
    assert type(agent)._target_modules is OffPolicyAgent._target_modules
    modules = {id(module) for module in agent._target_snapshot.modules}
    every = {id(value) for value in vars(agent).values() if isinstance(value, torch.nn.Module)}
    assert every and modules == every
