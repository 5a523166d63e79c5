"""Inputs refused up front, in one line, instead of failing late: seeds, buffer sizes, warm-ups,
empty batches."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

from rlverify.agents import DDPG, DQN, DDPGConfig, DQNConfig, ReplayBuffer
from rlverify.agents import buffer as buffer_module
from rlverify.agents.base import MAX_SEED
from rlverify.agents.networks import QNetwork
from rlverify.cli import main
from rlverify.errors import ConfigError

# -- seeds -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [2**32, 2**32 + 1, 2**64, 2**64 + 5, 10**30])
def test_a_seed_beyond_32_bits_is_refused_in_one_line(seed: int, tiny_dqn: DQNConfig) -> None:
    """torch keeps 32 bits of a seed: 2**32 + k would give seed k's networks, and 2**64 overflows.
    Seeds beyond 2**32 - 1 are refused instead of folded or crashed on."""
    with pytest.raises(ConfigError, match=r"seed must be at most 2\*\*32 - 1") as info:
        DQN("CartPole-v1", tiny_dqn, seed=seed)
    assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match="seed must be at most"):
        DDPG.from_preset("Pendulum-v1", seed=seed)
    with pytest.raises(ConfigError, match="seed must be at most"):
        DQN("CartPole-v1", tiny_dqn, seed=0).evaluate(1, seed=seed)


def test_the_largest_seed_is_accepted(tiny_dqn: DQNConfig) -> None:
    agent = DQN("CartPole-v1", tiny_dqn, seed=MAX_SEED)
    assert agent.seed == 2**32 - 1
    agent.learn(120)
    assert agent.evaluate(1, seed=MAX_SEED) is not None


@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_the_command_line_refuses_a_huge_seed_in_one_line(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = (
        ["train", "dqn", "CartPole-v1", "--steps", "10", "--out", str(tmp_path / "r")]
        if command == "train"
        else ["evaluate", str(tmp_path)]
    )
    code = main([*argv, "--seed", str(2**64)])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert "seed must be at most" in err


@pytest.mark.parametrize("seed", [0, 1, 2, 7, 12345, MAX_SEED])
def test_existing_seeds_seed_every_generator_as_before(seed: int, tiny_ddpg: DDPGConfig) -> None:
    """Seeds in range keep seeding every generator exactly as before the range was enforced
    (presets' regression results and the tutorials depend on it): NumPy's default_rng(seed),
    a torch generator and the networks' initialisation from manual_seed(seed), the env's first
    reset and its action space from seed."""
    agent = DDPG("Pendulum-v1", tiny_ddpg, seed=seed)
    assert agent._np_rng.bit_generator.state == np.random.default_rng(seed).bit_generator.state
    assert torch.equal(
        agent._torch_rng.get_state(), torch.Generator().manual_seed(seed).get_state()
    )
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        first = torch.nn.Linear(3, 16)  # the actor's first layer is the first module built
    assert torch.equal(agent.actor.net._linears[0].weight, first.weight)
    space = agent.env.action_space
    assert isinstance(space, gym.spaces.Box)
    expected = gym.spaces.Box(space.low, space.high, dtype=space.dtype)
    expected.seed(seed)
    state = agent.env.action_space.np_random.bit_generator.state
    assert state == expected.np_random.bit_generator.state
    agent.learn(1)
    reference = agent.env.spec.make()  # type: ignore[union-attr]
    observation, _ = reference.reset(seed=seed)
    assert np.array_equal(agent.buffer.observations[0], observation.astype(np.float32))


# Weights of seeds 0, 1 and 2 after 150 steps of a small DQN on CartPole, recorded with the code of
# commit c90bdf5 (before this file): what "the same run as before" means, bit for bit. A run is the
# same bit for bit only on CPUs that take the same matrix kernels, so each seed has one digest per
# kind of machine it was recorded on: the first, the machine of the stops up to 17; the second, an
# AMD EPYC with AVX2 and no AVX-512 (c90bdf5 checked out there gives these digests, as main does).
_RECORDED = {
    0: ("67821ffe20fbd3a3", "5ba383f0a4e9eff7"),
    1: ("ce323dbf0d65d568", "75e63bc127c7bf2e"),
    2: ("74d89e65464aa659", "2ce120b40739e0c0"),
}


def _weights_digest(network: QNetwork) -> str:
    digest = hashlib.sha256()
    for tensor in network.state_dict().values():
        digest.update(tensor.numpy().tobytes())
    return digest.hexdigest()[:16]


@pytest.mark.parametrize("seed", sorted(_RECORDED))
def test_seeds_zero_one_two_give_the_recorded_runs(seed: int) -> None:
    config = DQNConfig(
        learning_starts=40, batch_size=8, buffer_size=500, hidden_sizes=(8,), train_freq=1
    )
    agent = DQN("CartPole-v1", config, seed=seed).learn(150)
    digest = _weights_digest(agent.q_network)
    assert digest in _RECORDED[seed], (
        f"seed {seed} gave weights {digest}, none of the recorded {_RECORDED[seed]}: either the run "
        "changed, or this CPU takes matrix kernels none of the recording machines took (check out "
        "c90bdf5 here: if it gives the same digest, record it as this machine's)"
    )


# -- configs that fail late ------------------------------------------------------------------------


@pytest.mark.parametrize("cls", [DQNConfig, DDPGConfig])
def test_a_buffer_no_machine_can_hold_is_a_config_error(cls: Any) -> None:
    """buffer_size=10**12 is at least 18 TB of transitions: refused when the config is built,
    naming the field, instead of a MemoryError (or a process killed later, when it fills)."""
    with pytest.raises(ConfigError, match=rf"{cls.__name__}.buffer_size=10+ needs .* TB") as info:
        cls(buffer_size=10**12)
    assert "\n" not in str(info.value)


def test_a_buffer_too_big_for_this_env_is_refused_at_construction(
    monkeypatch: pytest.MonkeyPatch, tiny_dqn: DQNConfig
) -> None:
    """The agent checks again with its env's sizes: CartPole's transitions are 46 bytes, so a
    buffer the config allowed (at 18 bytes each) can still be too big for the machine."""
    monkeypatch.setattr(buffer_module, "physical_memory", lambda: 10**9)
    config = DQNConfig(**{**tiny_dqn.__dict__, "buffer_size": 30_000_000})  # 540 MB at 18 B
    with pytest.raises(ConfigError, match=r"capacity 30000000 needs 1.4 GB .*46 bytes each"):
        DQN("CartPole-v1", config)
    with pytest.raises(ConfigError, match="needs"):
        ReplayBuffer(30_000_000, 4, ())
    ReplayBuffer(1_000_000, 4, ())  # 46 MB fits


@pytest.mark.parametrize(
    ("cls", "field"),
    [
        (DQNConfig, "hidden_sizes"),
        (DDPGConfig, "actor_hidden_sizes"),
        (DDPGConfig, "critic_hidden_sizes"),
    ],
)
def test_a_network_no_machine_can_hold_is_a_config_error(
    monkeypatch: pytest.MonkeyPatch, cls: Any, field: str
) -> None:
    """hidden_sizes=(100000, 100000) is 10**10 weights between the two layers, 200 GB in five
    float32 copies: refused when the config is built, naming the field, where torch raised a bare
    RuntimeError from its allocator when the network was built."""
    monkeypatch.setattr(buffer_module, "physical_memory", lambda: 10**9)
    with pytest.raises(
        ConfigError, match=rf"{cls.__name__}.{field}=\(100000, 100000\) needs at least 200.0 GB"
    ) as info:
        cls(**{field: (100_000, 100_000)})
    assert "\n" not in str(info.value)
    # 5,000 x 5,000 is 25 million weights, 500 MB in training: it fits in 1 GB
    cls(**{field: (5_000, 5_000)})
    with pytest.raises(ConfigError, match=r"needs at least 2\.0 GB"):
        cls(**{field: (64, 10_000, 10_000)})  # only the layers between hidden widths count


def test_without_a_memory_figure_the_buffer_is_not_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(buffer_module, "physical_memory", lambda: None)
    DQNConfig(buffer_size=10**12)  # nothing to compare with; NumPy decides when it allocates


@pytest.mark.parametrize("cls", [DQNConfig, DDPGConfig])
def test_a_warm_up_shorter_than_a_batch_is_a_config_error(cls: Any) -> None:
    """With learning_starts=10 and batches of 64, the first gradient step (after step 11) would
    sample 64 of 11 transitions: refused when the config is built, not at step 11."""
    with pytest.raises(
        ConfigError, match=r"learning_starts \(10\) must be at least batch_size - 1"
    ):
        cls(learning_starts=10, batch_size=64)
    cls(learning_starts=10, batch_size=64, gradient_steps=0)  # never samples


def test_the_shortest_warm_up_trains() -> None:
    """learning_starts = batch_size - 1 is the least that works: the first step samples a batch
    from exactly batch_size transitions."""
    config = DQNConfig(learning_starts=15, batch_size=16, buffer_size=100, hidden_sizes=(8,))
    agent = DQN("CartPole-v1", config, seed=0).learn(20)
    assert agent.num_updates == 5  # steps 16 to 20


# -- predict on an empty batch -----------------------------------------------------------------------


@pytest.mark.parametrize("deterministic", [True, False])
def test_predict_on_an_empty_batch_gives_no_actions(
    deterministic: bool, tiny_dqn: DQNConfig, tiny_ddpg: DDPGConfig
) -> None:
    """Zero observations give zero actions, in the shape and dtype of a batch's, and draw nothing
    from the exploration generators."""
    dqn = DQN("CartPole-v1", tiny_dqn, seed=0)
    before = dqn._torch_rng.get_state()
    actions, state = dqn.predict(np.zeros((0, 4)), deterministic=deterministic)
    assert state is None
    assert actions.shape == (0,)
    assert actions.dtype == dqn.predict(np.zeros((2, 4)))[0].dtype
    assert torch.equal(dqn._torch_rng.get_state(), before)
    ddpg = DDPG("Pendulum-v1", tiny_ddpg, seed=0)
    noise_before = ddpg._np_rng.bit_generator.state
    actions, _ = ddpg.predict(np.zeros((0, 3), np.float32), deterministic=deterministic)
    assert actions.shape == (0, 1)
    assert actions.dtype == ddpg.predict(np.zeros((2, 3)))[0].dtype
    assert ddpg._np_rng.bit_generator.state == noise_before
