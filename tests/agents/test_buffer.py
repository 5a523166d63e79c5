"""The replay buffer: a preallocated ring that keeps terminated apart from truncated."""

from __future__ import annotations

import numpy as np
import pytest

from rlverify.agents import DQN, DQNConfig, ReplayBuffer
from rlverify.errors import CheckpointError


def _filled(n: int, capacity: int) -> ReplayBuffer:
    buffer = ReplayBuffer(capacity, 2, ())
    for i in range(n):
        buffer.add([i, -i], i % 3, float(i), [i + 1, -i - 1], i % 5 == 4, i % 7 == 6)
    return buffer


def test_arrays_are_preallocated_and_typed() -> None:
    """All storage exists at construction, sized by the capacity, with the documented dtypes."""
    buffer = ReplayBuffer(50, 3, (2,))
    assert buffer.observations.shape == (50, 3)
    assert buffer.observations.dtype == np.float32
    assert buffer.actions.shape == (50, 2)
    assert buffer.actions.dtype == np.float32
    assert ReplayBuffer(5, 1, ()).actions.dtype == np.int64
    assert len(buffer) == 0


def test_ring_overwrites_the_oldest() -> None:
    """Past capacity, each new transition replaces the oldest one and the size stays at capacity."""
    buffer = _filled(13, capacity=10)
    assert len(buffer) == 10
    held = sorted(buffer.rewards.tolist())
    assert held == [float(i) for i in range(3, 13)]
    assert buffer.observations[0, 0] == 10.0  # the 11th transition wrapped round to row 0


def test_samples_only_the_filled_part() -> None:
    """A partly filled buffer never returns the zero rows it has not written yet."""
    buffer = _filled(5, capacity=1_000)
    rng = np.random.default_rng(0)
    seen: set[float] = set()
    for _ in range(300):
        batch = buffer.sample(5, rng)
        seen |= set(batch.rewards.tolist())
        np.testing.assert_array_equal(batch.next_observations[:, 0], batch.observations[:, 0] + 1)
    assert seen == {0.0, 1.0, 2.0, 3.0, 4.0}


def test_terminated_and_truncated_are_kept_apart() -> None:
    """Each flag comes back exactly as added, independently of the other."""
    buffer = _filled(40, capacity=40)
    batch = buffer.sample(40, np.random.default_rng(1))
    index = batch.rewards.astype(int)
    np.testing.assert_array_equal(batch.terminated, index % 5 == 4)
    np.testing.assert_array_equal(batch.truncated, index % 7 == 6)
    np.testing.assert_array_equal(batch.actions, index % 3)


def test_sampling_before_a_batch_is_held_is_a_clear_error() -> None:
    """Fewer transitions than the batch size: a ValueError that says how many are held."""
    buffer = _filled(3, capacity=10)
    with pytest.raises(ValueError, match=r"batch of 4 .* holding 3 transition"):
        buffer.sample(4, np.random.default_rng(0))
    with pytest.raises(ValueError, match="batch_size must be >= 1"):
        buffer.sample(0, np.random.default_rng(0))


@pytest.mark.parametrize(
    ("args", "match"),
    [((0, 2, ()), "capacity"), ((5, 0, ()), "observation_dim"), ((5, 2, (0,)), "action_shape")],
)
def test_bad_construction_is_named(args: tuple[int, int, tuple[int, ...]], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ReplayBuffer(*args)


def test_state_dict_round_trip_is_exact() -> None:
    """Saving and restoring keeps the content and the write position, so later adds match too."""
    original = _filled(13, capacity=10)
    copy = ReplayBuffer(10, 2, ())
    copy.load_state_dict(original.state_dict())
    for buffer in (original, copy):
        buffer.add([99, 99], 1, 99.0, [100, 100], True, False)
    for name in ("observations", "actions", "rewards", "next_observations", "terminated"):
        np.testing.assert_array_equal(getattr(original, name), getattr(copy, name))
    assert len(copy) == len(original)


def test_mismatched_state_is_a_checkpoint_error() -> None:
    state = _filled(5, capacity=10).state_dict()
    with pytest.raises(CheckpointError, match="capacity 10"):
        ReplayBuffer(20, 2, ()).load_state_dict(state)
    with pytest.raises(CheckpointError, match="observations has shape"):
        ReplayBuffer(10, 3, ()).load_state_dict(state)


def test_agent_stores_the_real_final_observation() -> None:
    """The agent's buffer never links two episodes: inside an episode the next observation is the
    following transition's observation; at an episode's end it is the final state, not the reset.

    CartPole terminates when the pole passes 12 degrees (0.2095 rad) or the cart leaves ±2.4, so a
    real final observation lies outside that box, and a reset one lies within ±0.05.
    """
    config = DQNConfig(learning_starts=10_000, buffer_size=3_000, batch_size=8)
    agent = DQN("CartPole-v1", config, seed=3)
    agent.learn(2_000)
    b = agent.buffer
    n = len(b)
    ends = b.terminated[: n - 1] | b.truncated[: n - 1]
    inside = ~ends
    np.testing.assert_array_equal(b.next_observations[: n - 1][inside], b.observations[1:n][inside])
    assert ends.sum() >= 20
    final = b.next_observations[: n - 1][ends]
    outside = (np.abs(final[:, 2]) > 0.2095) | (np.abs(final[:, 0]) > 2.4)
    assert outside.all()
    assert (np.abs(b.observations[1:n][ends]) <= 0.05).all()


def test_time_limit_is_truncation_not_termination() -> None:
    """An episode cut by the time limit is stored as truncated and not terminated."""
    import gymnasium as gym

    env = gym.make("CartPole-v1", max_episode_steps=8)
    agent = DQN(env, DQNConfig(learning_starts=10_000, buffer_size=500, batch_size=8), seed=0)
    agent.learn(200)
    b = agent.buffer
    n = len(b)
    assert b.truncated[:n].sum() > 0
    assert not (b.terminated[:n] & b.truncated[:n]).any()
    lengths = agent.episode_log["length"]
    truncated_count = sum(1 for length in lengths if length == 8)
    assert b.truncated[:n].sum() == truncated_count
