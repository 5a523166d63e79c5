"""The storage side: ScriptedEnv, and check_storage on what collection loops stored, end to end."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("torch")

import torch

from rlverify.errors import ConfigError
from rlverify.testing import (
    Batch,
    Episode,
    ScriptedEnv,
    StorageMismatch,
    StorageReport,
    check_storage,
)
from tests.testing import correct_steps as cs
from tests.testing import step_catalogue as bad

pytestmark = pytest.mark.needs_torch

STEPS = 26
"""Two passes of the default script: every ending occurs twice."""

Store = Callable[[dict[str, Any]], dict[str, Any]]
"""What a loop stores from one step: the fields of the step (obs, action, reward, next_obs,
terminated, truncated, and the previous step's) → the row."""


def _batch(rows: list[dict[str, Any]]) -> Batch:
    def column(name: str, dtype: torch.dtype) -> torch.Tensor:
        return torch.as_tensor(np.array([row[name] for row in rows]), dtype=dtype)

    actions = column("action", torch.float32 if np.ndim(rows[0]["action"]) else torch.int64)
    return Batch(
        observations=column("obs", torch.float32),
        actions=actions,
        rewards=column("reward", torch.float32),
        next_observations=column("next_obs", torch.float32),
        terminated=column("terminated", torch.bool),
        truncated=column("truncated", torch.bool),
    )


def right(step: dict[str, Any]) -> dict[str, Any]:
    return {k: step[k] for k in ("obs", "action", "reward", "next_obs", "terminated", "truncated")}


def collect(env: ScriptedEnv, store: Store = right, steps: int = STEPS) -> Batch:
    """A single-env loop as CleanRL writes it, storing what ``store`` makes of each step."""
    rows = []
    obs, _ = env.reset(seed=0)
    previous: dict[str, Any] | None = None
    for _ in range(steps):
        action = env.action_space.sample()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        step = {
            "obs": obs,
            "action": action,
            "reward": reward,
            "next_obs": next_obs,
            "terminated": terminated,
            "truncated": truncated,
            "previous": previous,
        }
        rows.append(store(step))
        previous = step
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    return _batch(rows)


def stores_done(step: dict[str, Any]) -> dict[str, Any]:
    return right(step) | {"terminated": step["terminated"] or step["truncated"]}


def ignores_done_at_the_limit(step: dict[str, Any]) -> dict[str, Any]:
    # "a done at the time limit is not a real done", also when the state was terminal
    return right(step) | {"terminated": step["terminated"] and not step["truncated"]}


def stores_the_previous_flag(step: dict[str, Any]) -> dict[str, Any]:
    previous = step["previous"]
    return right(step) | {"terminated": previous is not None and previous["terminated"]}


def drops_terminations(step: dict[str, Any]) -> dict[str, Any]:
    return right(step) | {"terminated": False}


def stores_the_previous_reward(step: dict[str, Any]) -> dict[str, Any]:
    previous = step["previous"]
    return right(step) | {"reward": 0.0 if previous is None else previous["reward"]}


def test_scripted_env_passes_gymnasiums_env_checker_and_follows_its_script() -> None:
    from gymnasium.utils.env_checker import check_env

    check_env(ScriptedEnv(), skip_render_check=True)
    env = ScriptedEnv([Episode(2, "truncated"), Episode(1, "terminated_at_limit")], index=3)
    obs, _ = env.reset()
    assert obs.tolist() == [3.0, 0.0, 0.0]
    assert env.step(0)[1:4] == (2.0, False, False)
    _, reward, terminated, truncated, _ = env.step(1)
    assert (reward, terminated, truncated) == (3.0, False, True)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)
    env.reset()
    next_obs, reward, terminated, truncated, _ = env.step(0)
    assert next_obs.tolist() == [3.0, 1.0, 1.0]
    assert (reward, terminated, truncated) == (2.25, True, True)
    assert [(t.episode, t.step, t.terminated, t.truncated) for t in env.log] == [
        (0, 1, False, False),
        (0, 2, False, True),
        (1, 1, True, True),
    ]
    with pytest.raises(ValueError, match="ending must be"):
        Episode(2, "ended")  # type: ignore[arg-type]


def test_a_right_loop_passes_and_the_report_counts_each_ending() -> None:
    env = ScriptedEnv()
    report = check_storage(env, collect(env))
    assert isinstance(report, StorageReport)
    assert (report.rows, report.truncations, report.terminations, report.terminations_at_limit) == (
        26,
        4,
        4,
        2,
    )


@pytest.mark.parametrize(
    ("store", "bug"),
    [
        (stores_done, "truncation_stored_as_terminal"),
        (ignores_done_at_the_limit, "terminal_at_limit_stored_as_truncation"),
        (stores_the_previous_flag, "flag_on_wrong_step"),
        (drops_terminations, "termination_not_stored"),
        (stores_the_previous_reward, "reward_mismatch"),
    ],
    ids=lambda value: getattr(value, "__name__", value),
)
def test_each_storage_bug_is_named_with_its_rows(store: Store, bug: str) -> None:
    env = ScriptedEnv()
    with pytest.raises(StorageMismatch) as caught:
        check_storage(env, collect(env, store))
    assert caught.value.bugs == (bug,)
    assert f"[{bug}]" in str(caught.value)


def _vector_loop(envs: Any, skip_after_done: bool, steps: int = STEPS) -> Batch:
    """A vector-env loop under Gymnasium's default next-step auto-reset."""
    rows = []
    obs, _ = envs.reset(seed=0)
    done = np.zeros(envs.num_envs, dtype=bool)
    for _ in range(steps):
        actions = envs.action_space.sample()
        next_obs, rewards, terminated, truncated, _ = envs.step(actions)
        for i in range(envs.num_envs):
            if skip_after_done and done[i]:  # this step only reset env i
                continue
            rows.append(
                {
                    "obs": obs[i],
                    "action": actions[i],
                    "reward": rewards[i],
                    "next_obs": next_obs[i],
                    "terminated": terminated[i],
                    "truncated": truncated[i],
                }
            )
        done = terminated | truncated
        obs = next_obs
    return _batch(rows)


def _scripted(index: int) -> Callable[[], ScriptedEnv]:
    return lambda: ScriptedEnv(index=index)


def _vector_env() -> Any:
    return gym.vector.SyncVectorEnv([_scripted(i) for i in range(2)])


def test_a_vector_loop_that_stores_the_auto_reset_step_stores_a_transition_that_never_happened() -> (
    None
):
    envs = _vector_env()
    with pytest.raises(StorageMismatch) as caught:
        check_storage(envs, _vector_loop(envs, skip_after_done=False))
    assert caught.value.bugs == ("cross_episode_transition",)
    envs = _vector_env()
    assert check_storage(envs, _vector_loop(envs, skip_after_done=True)).rows > STEPS


def test_a_same_step_loop_that_keeps_the_reset_observation_loses_the_final_one() -> None:
    mode = getattr(gym.vector, "AutoresetMode", None)
    if mode is None:
        pytest.skip("this Gymnasium has no same-step auto-reset")
    envs = gym.vector.SyncVectorEnv([lambda: ScriptedEnv()], autoreset_mode=mode.SAME_STEP)
    rows = []
    obs, _ = envs.reset(seed=0)
    for _ in range(STEPS):
        actions = envs.action_space.sample()
        next_obs, rewards, terminated, truncated, _ = envs.step(actions)
        rows.append(
            {
                "obs": obs[0],
                "action": actions[0],
                "reward": rewards[0],
                "next_obs": next_obs[0],  # the bug: after a done this is the reset observation
                "terminated": terminated[0],
                "truncated": truncated[0],
            }
        )
        obs = next_obs
    with pytest.raises(StorageMismatch) as caught:
        check_storage(envs, _batch(rows))
    assert caught.value.bugs == ("final_observation_lost",)
    assert "infos['final_obs']" in str(caught.value)


def test_done_mask_and_sb3_columns_are_read_as_such() -> None:
    env = ScriptedEnv()
    batch = collect(env)
    columns = Batch(
        observations=batch.observations,
        actions=batch.actions[:, None],
        rewards=batch.rewards[:, None],
        next_observations=batch.next_observations,
        terminated=(~batch.terminated).float()[:, None],
        truncated=batch.truncated[:, None],
    )
    check_storage(env, columns, done_mask=True)
    with pytest.raises(StorageMismatch):
        check_storage(env, columns)


@pytest.mark.slow
def test_the_step_runs_on_what_was_stored_and_is_judged_by_what_happened() -> None:
    env = ScriptedEnv()
    good = collect(env)
    report = check_storage(env, good, algorithm="dqn", step=cs.dqn_step)
    assert report.step is not None
    # A right loop and a step that masks with terminated or truncated: the step's bug.
    with pytest.raises(StorageMismatch) as caught:
        check_storage(env, good, algorithm="dqn", step=bad.dqn_done_is_terminated_or_truncated)
    assert caught.value.problems == ()
    assert caught.value.bugs[0] == "truncation_as_terminal"
    # The loop's bug, and what it does to a right step's target.
    env = ScriptedEnv()
    with pytest.raises(StorageMismatch) as caught:
        check_storage(env, collect(env, stores_done), algorithm="dqn", step=cs.dqn_step)
    assert caught.value.bugs == ("truncation_stored_as_terminal", "truncation_as_terminal")


@pytest.mark.slow
def test_the_ddpg_step_end_to_end_on_a_continuous_scripted_env() -> None:
    env = ScriptedEnv(continuous=True)
    batch = collect(env)
    check_storage(env, batch, algorithm="ddpg", step=cs.ddpg_step)
    with pytest.raises(StorageMismatch) as caught:
        check_storage(env, batch, algorithm="ddpg", step=bad.ddpg_target_with_online_actor)
    assert caught.value.bugs[0] == "target_uses_online_actor"


@pytest.mark.slow
def test_the_td3_step_end_to_end_on_a_continuous_scripted_env() -> None:
    env = ScriptedEnv(continuous=True)
    batch = collect(env)
    report = check_storage(env, batch, algorithm="td3", step=cs.td3_step)
    assert report.step is not None and report.step.algorithm == "td3"
    two = check_storage(env, batch, algorithm="td3", step=cs.td3_step_two_optimizers)
    assert two.step is not None and "critic_2_optimizer" in two.step.order
    for step, bug in (
        (bad.td3_done_is_terminated_or_truncated, "truncation_as_terminal"),
        (bad.td3_without_delay, "policy_delay_ignored"),
        (bad.td3_two_own_target_critics, "own_target_critic"),  # one optimiser per critic
    ):
        with pytest.raises(StorageMismatch) as caught:
            check_storage(env, batch, algorithm="td3", step=step)
        assert caught.value.bugs[0] == bug


def test_bad_uses_are_named() -> None:
    env = ScriptedEnv()
    with pytest.raises(ConfigError, match="must be a ScriptedEnv"):
        check_storage(gym.make("CartPole-v1"), collect(ScriptedEnv()))
    with pytest.raises(ConfigError, match="no truncations"):
        check_storage(env, collect(env, steps=3))
    env = ScriptedEnv()
    with pytest.raises(ConfigError, match="needs algorithm="):
        check_storage(env, collect(env), step=cs.dqn_step)
    env = ScriptedEnv()
    with pytest.raises(ConfigError, match="needs ScriptedEnv"):
        check_storage(env, collect(env), algorithm="ddpg", step=cs.ddpg_step)
