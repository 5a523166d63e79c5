"""SAC: supported spaces, bad configs, seeding, checkpoints and exact resume, and an update made of
the rlverify.torch SAC functions alone."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import Tensor, nn

import rlverify.torch as rlt
from rlverify.agents import DDPG, SAC, SACConfig, sac_config
from rlverify.agents.buffer import Batch as AgentBatch
from rlverify.agents.commands import load_agent
from rlverify.agents.networks import LOG_STD_MAX, LOG_STD_MIN, GaussianActor
from rlverify.agents.overrides import field_docs
from rlverify.agents.presets import SAC_PRESETS, THRESHOLDS, threshold
from rlverify.cli import main
from rlverify.errors import CheckpointError, ConfigError, TrainingDiverged
from rlverify.testing import check_update
from tests.agents.conftest import agent_state, state_equal

TINY = SACConfig(
    total_timesteps=240,
    learning_starts=50,
    batch_size=8,
    buffer_size=150,  # full after 150 steps: later adds overwrite
    actor_hidden_sizes=(8,),
    critic_hidden_sizes=(8,),
)
"""Trains within a second or two on Pendulum (no claim that it learns)."""

FIXED = dataclasses.replace(TINY, alpha=0.2)

BOX_ENV = "RlverifyTestSACBox-v0"
"""A three-dimensional action Box with bounds other than [-1, 1], and a NaN-reward twin."""
NAN_REWARD_BOX_ENV = "RlverifyTestSACNaNReward-v0"


class _BoxTarget(gym.Env[np.ndarray, np.ndarray]):
    """Reward: minus the distance of the action to a point of the state; 50-step episodes. The
    action space is [0, 5] x [-3, 1] x [10, 11]. ``nan_after`` turns the reward NaN from that step."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(
        np.array([0.0, -3.0, 10.0], np.float32), np.array([5.0, 1.0, 11.0], np.float32)
    )

    def __init__(self, nan_after: int | None = None, **kwargs: Any) -> None:
        self._state = np.zeros(2, np.float32)
        self._nan_after = nan_after
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        super().reset(seed=seed)
        self._state = self.np_random.uniform(-1.0, 1.0, 2).astype(np.float32)
        return self._state.copy(), {}

    def step(self, action: Any) -> Any:
        self._steps += 1
        goal = np.array([2.5 + self._state[0], -1.0 + self._state[1], 10.5])
        reward = -float(np.linalg.norm(np.asarray(action, np.float64) - goal))
        if self._nan_after is not None and self._steps >= self._nan_after:
            reward = math.nan
        self._state = self.np_random.uniform(-1.0, 1.0, 2).astype(np.float32)
        return self._state.copy(), reward, False, False, {}


for _id, _kwargs in ((BOX_ENV, {}), (NAN_REWARD_BOX_ENV, {"nan_after": 120})):
    if _id not in gym.registry:
        gym.register(
            id=_id,
            entry_point=_BoxTarget,
            max_episode_steps=50,
            kwargs=_kwargs,
            disable_env_checker=True,
        )


def _stop_at(step: int) -> Callable[[Any], bool]:
    return lambda agent: agent.num_timesteps < step


# -- spaces, configs and bad input ---------------------------------------------------------------


def test_a_discrete_action_space_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"SAC needs a Box action space; CartPole-v1 .*use DQN"):
        SAC("CartPole-v1", TINY)


def test_unbounded_actions_are_refused() -> None:
    class Unbounded(gym.Env[np.ndarray, np.ndarray]):
        observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        action_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)

    with pytest.raises(ConfigError, match="SAC needs finite action bounds"):
        SAC(Unbounded(), TINY)


def test_discrete_observations_are_refused() -> None:
    with pytest.raises(ConfigError, match="Box observation space"):
        SAC(gym.make("FrozenLake-v1"), TINY)


def test_another_agents_config_is_refused() -> None:
    with pytest.raises(ConfigError, match="config must be a SACConfig, got DDPGConfig"):
        SAC("Pendulum-v1", DDPG.default_config("Pendulum-v1"))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("alpha", -0.1, r"SACConfig.alpha must be >= 0.0, got -0.1"),
        ("alpha", math.nan, r"SACConfig.alpha must be finite"),
        ("initial_alpha", 0.0, r"SACConfig.initial_alpha must be > 0.0, got 0.0"),
        ("target_entropy", math.inf, r"SACConfig.target_entropy must be finite"),
        ("target_entropy", "high", r"SACConfig.target_entropy must be a real number"),
        ("alpha_learning_rate", 0.0, r"SACConfig.alpha_learning_rate must be > 0.0"),
        ("gamma", 1.5, r"SACConfig.gamma must be <= 1.0, got 1.5"),
        ("tau", 0.0, r"SACConfig.tau must be > 0"),
        ("actor_hidden_sizes", (), r"SACConfig.actor_hidden_sizes must be a non-empty tuple"),
        ("batch_size", 0, r"SACConfig.batch_size must be >= 1"),
        ("max_grad_norm", 0.0, r"SACConfig.max_grad_norm must be > 0.0"),
        ("hidden_precision", "float16", r"SACConfig.hidden_precision must be one of"),
    ],
)
def test_a_bad_config_value_is_named(field: str, value: Any, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        dataclasses.replace(TINY, **{field: value})


def test_a_batch_larger_than_the_warm_up_is_refused_when_the_config_is_built() -> None:
    with pytest.raises(ConfigError, match=r"SACConfig.learning_starts \(10\) must be at least"):
        SACConfig(learning_starts=10, batch_size=64)


def test_the_defaults_learn_the_temperature_towards_minus_the_action_dimension() -> None:
    """Target entropy -dim(A) by default (3 on the test Box, 1 on Pendulum); a given one is kept;
    a fixed alpha builds no temperature parameter and no optimiser for it."""
    assert SACConfig().alpha is None
    assert SAC(BOX_ENV, TINY).target_entropy == -3.0
    assert SAC("Pendulum-v1", TINY).target_entropy == -1.0
    assert SAC("Pendulum-v1", dataclasses.replace(TINY, target_entropy=0.5)).target_entropy == 0.5
    learnt = SAC("Pendulum-v1", dataclasses.replace(TINY, initial_alpha=0.3))
    assert learnt.learns_alpha
    assert learnt.alpha == pytest.approx(0.3)
    fixed = SAC("Pendulum-v1", FIXED)
    assert not fixed.learns_alpha
    assert fixed.temperature is None
    assert fixed.alpha_optimizer is None
    assert fixed.alpha == 0.2


def test_every_field_is_documented_in_a_whole_sentence() -> None:
    """``rlverify presets sac`` prints each field's first docstring sentence, as for the others."""
    docs = field_docs(SACConfig)
    assert set(docs) == {field.name for field in dataclasses.fields(SACConfig)}
    for name, text in docs.items():
        assert text and text == text.strip(), (name, text)
        assert not text.endswith((",", "(", "...")), (name, text)
        assert text.count("(") == text.count(")"), (name, text)


def test_the_actor_clamps_log_std_inside_the_network() -> None:
    actor = GaussianActor(3, 2, (8,))
    states = torch.tensor([[1e4, -1e4, 1e4], [-1e4, 1e4, -1e4], [0.0, 0.0, 0.0]])
    with torch.no_grad():
        mean, log_std = actor(states)
    assert mean.shape == log_std.shape == (3, 2)
    assert float(log_std.min()) >= LOG_STD_MIN
    assert float(log_std.max()) <= LOG_STD_MAX
    assert {LOG_STD_MIN, LOG_STD_MAX} <= set(log_std[:2].flatten().tolist())


def test_the_preset_and_its_threshold() -> None:
    """Pendulum-v1 has a preset held to DDPG's threshold there; other envs get the defaults. SAC
    is not in THRESHOLDS, the list of the regression tier's presets."""
    assert sac_config("Pendulum-v1") is SAC_PRESETS["Pendulum-v1"]
    assert sac_config("MountainCarContinuous-v0") == SACConfig()
    assert threshold("sac", "Pendulum-v1") == THRESHOLDS[("ddpg", "Pendulum-v1")] == -200.0
    assert threshold("sac", "MountainCarContinuous-v0") is None
    assert all(algo != "sac" for algo, _ in THRESHOLDS)


# -- acting -----------------------------------------------------------------------------------------


def test_actions_scale_to_the_box_bounds_on_any_box_env() -> None:
    agent = SAC(BOX_ENV, TINY, seed=0)
    space = agent.env.action_space
    assert isinstance(space, gym.spaces.Box)
    low, high = space.low, space.high
    np.testing.assert_allclose(agent.scale_action(np.full(3, -1.0)), low)
    np.testing.assert_allclose(agent.scale_action(np.full(3, 1.0)), high)
    np.testing.assert_allclose(agent.scale_action(np.zeros(3)), (low + high) / 2)
    observations = np.random.default_rng(0).uniform(-1, 1, (64, 2)).astype(np.float32)
    for deterministic in (True, False):
        actions, _ = agent.predict(observations, deterministic=deterministic)
        assert actions.shape == (64, 3)
        assert np.all(actions >= low) and np.all(actions <= high)
    agent.learn(120)
    assert agent.num_updates > 0
    assert agent.evaluate(2)[0] < 0


def test_deterministic_actions_are_the_squashed_mean_and_sampled_ones_vary() -> None:
    agent = SAC("Pendulum-v1", TINY, seed=0)
    observation = np.array([0.5, -0.5, 0.1], np.float32)
    with torch.no_grad():
        mean, _ = agent.actor(torch.from_numpy(observation).unsqueeze(0))
    expected = agent.scale_action(torch.tanh(mean)[0].numpy())
    np.testing.assert_array_equal(agent.predict(observation)[0], expected)
    sampled = {float(agent.predict(observation, deterministic=False)[0][0]) for _ in range(20)}
    assert len(sampled) > 1


# -- the update goes through rlverify.torch -----------------------------------------------------


@pytest.fixture
def spy(monkeypatch: pytest.MonkeyPatch) -> Callable[..., Counter[str]]:
    """Wrap rlverify.torch functions: count calls, optionally transform what they return."""
    calls: Counter[str] = Counter()

    def install(
        *names: str, transform: dict[str, Callable[[Any], Any]] | None = None
    ) -> Counter[str]:
        for name in names:
            original = getattr(rlt, name)
            change = (transform or {}).get(name)

            def wrapper(
                *args: Any, _o: Any = original, _n: str = name, _c: Any = change, **kw: Any
            ) -> Any:
                calls[_n] += 1
                result = _o(*args, **kw)
                return _c(result) if _c is not None else result

            monkeypatch.setattr(rlt, name, wrapper)
        return calls

    return install


_SAC_FUNCTIONS = ("squashed_gaussian", "sac_critic_target", "sac_actor_loss",
                  "sac_temperature_loss", "critic_loss", "soft_update", "hard_update",
                  "clip_grad_norm", "ddpg_critic_target", "actor_loss")  # fmt: skip


def test_the_update_calls_the_verified_functions(spy: Callable[..., Counter[str]]) -> None:
    calls = spy(*_SAC_FUNCTIONS)
    agent = SAC("Pendulum-v1", dataclasses.replace(TINY, max_grad_norm=1.0), seed=0).learn(200)
    updates = agent.num_updates
    assert updates == 200 - 50
    assert calls["sac_critic_target"] == updates
    assert calls["critic_loss"] == 2 * updates  # one per critic, summed
    assert calls["sac_actor_loss"] == updates
    assert calls["sac_temperature_loss"] == updates
    # Acting after the warm-up, and the temperature's log-densities in each update.
    assert calls["squashed_gaussian"] == (200 - 50) + updates
    assert calls["clip_grad_norm"] == 2 * updates  # the critics' gradients, then the actor's
    assert calls["soft_update"] == 2 * updates  # both target critics after every gradient step
    assert calls["hard_update"] == 2  # the targets start as copies
    assert calls["ddpg_critic_target"] == calls["actor_loss"] == 0


def test_a_fixed_temperature_never_calls_the_temperature_loss(
    spy: Callable[..., Counter[str]],
) -> None:
    calls = spy("sac_temperature_loss", "sac_critic_target", "sac_actor_loss", "clip_grad_norm")
    agent = SAC("Pendulum-v1", FIXED, seed=0).learn(120)
    assert calls["sac_critic_target"] == calls["sac_actor_loss"] == agent.num_updates > 0
    assert calls["sac_temperature_loss"] == 0
    assert calls["clip_grad_norm"] == 0  # max_grad_norm=None clips nothing
    assert set(agent.episode_log["alpha"]) <= {0.2}


def test_alpha_is_the_one_before_the_steps_temperature_update(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The critic target and the actor loss of one step see the same α, the value before that
    step's temperature update, which then moves it."""
    seen: list[tuple[str, float, float]] = []
    agent = SAC("Pendulum-v1", TINY, seed=0)
    assert agent.temperature is not None
    log_alpha = agent.temperature.log_alpha
    for name in ("sac_critic_target", "sac_actor_loss"):
        original = getattr(rlt, name)

        def wrapper(*args: Any, _o: Any = original, _n: str = name, **kw: Any) -> Any:
            seen.append((_n, kw["alpha"], float(log_alpha.detach().exp())))
            return _o(*args, **kw)

        monkeypatch.setattr(rlt, name, wrapper)
    agent.learn(60)
    assert [name for name, _, _ in seen] == ["sac_critic_target", "sac_actor_loss"] * 10
    for (_, target_alpha, now), (_, actor_alpha, _) in zip(seen[::2], seen[1::2], strict=True):
        assert target_alpha == actor_alpha
        assert target_alpha != now  # the temperature stepped before the critics
    assert seen[0][1] == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("zeroed", "frozen"),
    [
        ("critic_loss", "critic_1"),
        ("critic_loss", "critic_2"),
        ("sac_actor_loss", "actor"),
        ("sac_temperature_loss", "temperature"),
    ],
)
def test_each_network_trains_on_its_verified_loss(
    spy: Callable[..., Counter[str]], zeroed: str, frozen: str
) -> None:
    """With one function's value multiplied by zero, the network it trains cannot move (Adam with
    zero gradients leaves weights as they are): the gradient is that of what the function returns,
    nothing computed beside it; the other networks still move."""
    spy(zeroed, transform={zeroed: lambda loss: loss * 0.0})
    agent = SAC("Pendulum-v1", TINY, seed=0)
    networks = {
        name: getattr(agent, name) for name in ("critic_1", "critic_2", "actor", "temperature")
    }
    before = {name: copy.deepcopy(net.state_dict()) for name, net in networks.items()}
    agent.learn(120)
    assert agent.num_updates > 0
    for name, net in networks.items():
        unchanged = state_equal(before[name], net.state_dict())
        moved_with_it = zeroed == "critic_loss" and name.startswith("critic")
        assert unchanged == (name == frozen or moved_with_it), name


def test_the_target_critics_move_only_through_soft_update(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rlt, "soft_update", lambda target, online, *, tau: None)
    agent = SAC("Pendulum-v1", TINY, seed=0)
    before = [copy.deepcopy(t.state_dict()) for t in (agent.critic_1_target, agent.critic_2_target)]
    agent.learn(120)
    for old, target in zip(before, (agent.critic_1_target, agent.critic_2_target), strict=True):
        assert state_equal(old, target.state_dict())
    assert not state_equal(before[0], agent.critic_1.state_dict())


def test_a_non_finite_loss_stops_and_names_the_step() -> None:
    """A NaN reward (from step 120) makes the target and the critics' loss NaN: training stops
    before the optimisers step, naming the environment step, and every weight is still finite."""
    agent = SAC(NAN_REWARD_BOX_ENV, TINY, seed=0)
    with pytest.raises(TrainingDiverged, match=r"SAC critic loss became nan at step \d+ \(update"):
        agent.learn(240)
    assert 120 <= agent.num_timesteps < 240
    for network in (agent.actor, agent.critic_1, agent.critic_2, agent.temperature):
        assert network is not None
        assert all(torch.isfinite(p).all() for p in network.parameters())


# -- seeding, checkpoints, exact resume ---------------------------------------------------------


def test_same_seed_same_run_bit_for_bit() -> None:
    first = SAC("Pendulum-v1", TINY, seed=5).learn(110)
    second = SAC("Pendulum-v1", TINY, seed=5).learn(110)
    assert state_equal(agent_state(first), agent_state(second))
    other = SAC("Pendulum-v1", TINY, seed=6).learn(110)
    assert not state_equal(agent_state(first), agent_state(other))


def test_the_agent_leaves_torch_global_generator_alone() -> None:
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    SAC("Pendulum-v1", TINY, seed=0).learn(80)
    torch.testing.assert_close(torch.rand(3), expected, rtol=0, atol=0)


@pytest.mark.parametrize(
    "config",
    [
        pytest.param(TINY, id="learnt-alpha"),
        pytest.param(FIXED, id="fixed-alpha", marks=pytest.mark.slow),
    ],
)
def test_resume_equals_uninterrupted(tmp_path: Path, config: SACConfig) -> None:
    """Stopped inside a Pendulum episode after the updates began, saved, loaded and finished: the
    same run bit for bit as the uninterrupted one (networks, the three optimisers, log α, buffer,
    every generator, the log)."""
    whole = SAC("Pendulum-v1", config, seed=2).learn(240)
    part = SAC("Pendulum-v1", config, seed=2).learn(240, callback=_stop_at(133))
    assert part.num_timesteps == 133
    assert part.episode.length > 0
    part.save(tmp_path / "run.pt")
    resumed = SAC.load(tmp_path / "run.pt")
    assert state_equal(agent_state(resumed), agent_state(part))
    resumed.learn(240)
    assert state_equal(agent_state(resumed), agent_state(whole))
    assert resumed.alpha == whole.alpha


class _Boom(Exception):
    """Raised by a patched function at its k-th call."""


@pytest.mark.parametrize(
    "where",
    [
        # Fails once the temperature and the critics have stepped: the one the fast tier runs.
        "sac_actor_loss",
        pytest.param("sac_temperature_loss", marks=pytest.mark.slow),
        pytest.param("sac_critic_target", marks=pytest.mark.slow),
        pytest.param("soft_update", marks=pytest.mark.slow),
    ],
)
def test_a_step_that_fails_inside_the_update_is_taken_back_whole(
    where: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A step that fails once the temperature (or the critics) already stepped is taken back
    whole: the agent is the uninterrupted run stopped one step earlier, and training on from
    there ends where the uninterrupted run ends."""
    whole = SAC("Pendulum-v1", TINY, seed=3).learn(160)
    before = SAC("Pendulum-v1", TINY, seed=3).learn(160, callback=_stop_at(99))
    agent = SAC("Pendulum-v1", TINY, seed=3)
    original = getattr(rlt, where)
    count = [0]

    def failing(*args: Any, **kwargs: Any) -> Any:
        result = original(*args, **kwargs)
        count[0] += 1
        # the 50th update is at step 100; soft_update runs twice an update, after the optimisers
        if count[0] == (99 if where == "soft_update" else 50):
            raise _Boom
        return result

    monkeypatch.setattr(rlt, where, failing)
    with pytest.raises(_Boom):
        agent.learn(160)
    assert agent.num_timesteps == 99
    assert state_equal(agent_state(agent), agent_state(before))
    monkeypatch.undo()
    agent.learn(160)
    assert state_equal(agent_state(agent), agent_state(whole))


def test_save_load_keeps_the_policy_and_the_temperature(tmp_path: Path) -> None:
    agent = SAC("Pendulum-v1", TINY, seed=0).learn(120)
    agent.save(tmp_path / "p.pt")
    loaded = SAC.load(tmp_path / "p.pt")
    observations = np.random.default_rng(0).normal(size=(10, 3)).astype(np.float32)
    np.testing.assert_array_equal(agent.predict(observations)[0], loaded.predict(observations)[0])
    assert loaded.config == agent.config
    assert loaded.alpha == agent.alpha != 1.0
    assert loaded.evaluate(2, seed=1) == agent.evaluate(2, seed=1)
    assert isinstance(load_agent(tmp_path / "p.pt"), SAC)


def test_a_fresh_fixed_temperature_agent_round_trips(tmp_path: Path) -> None:
    agent = SAC(BOX_ENV, FIXED, seed=3)
    agent.save(tmp_path / "fresh.pt")
    loaded = SAC.load(tmp_path / "fresh.pt")
    assert state_equal(agent_state(loaded), agent_state(agent))
    assert "temperature" not in loaded._modules_state()


def test_another_algorithms_checkpoint_is_refused(tmp_path: Path) -> None:
    SAC("Pendulum-v1", TINY, seed=0).save(tmp_path / "sac.pt")
    with pytest.raises(CheckpointError, match="is a SAC checkpoint, not a DDPG one"):
        DDPG.load(tmp_path / "sac.pt")
    DDPG("Pendulum-v1", seed=0).save(tmp_path / "ddpg.pt")
    with pytest.raises(CheckpointError, match="is a DDPG checkpoint, not a SAC one"):
        SAC.load(tmp_path / "ddpg.pt")


def test_a_checkpoint_of_the_other_temperature_form_is_refused(tmp_path: Path) -> None:
    """A learnt-temperature file edited to say alpha=0.2 no longer matches the agent that config
    builds (no temperature parameter, no optimiser for it): one line, no traceback."""
    SAC("Pendulum-v1", TINY, seed=0).save(tmp_path / "learnt.pt")
    document = torch.load(tmp_path / "learnt.pt", weights_only=True)
    document["config"]["alpha"] = 0.2
    torch.save(document, tmp_path / "edited.pt")
    with pytest.raises(CheckpointError, match=r"modules"):
        SAC.load(tmp_path / "edited.pt")


# -- the command line -------------------------------------------------------------------------------


def test_rlverify_presets_sac(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["presets"]) == 0
    assert ["sac", "Pendulum-v1", "-200", "15000"] in [
        line.split() for line in capsys.readouterr().out.splitlines()
    ]
    assert main(["presets", "sac", "Pendulum-v1"]) == 0
    out = capsys.readouterr().out
    assert "SAC preset for Pendulum-v1 (threshold -200)" in out.splitlines()[0]
    assert main(["presets", "sac", "MountainCarContinuous-v0"]) == 0
    out = capsys.readouterr().out
    assert "SAC defaults (no preset for MountainCarContinuous-v0; presets: Pendulum-v1)" in out


@pytest.mark.slow
def test_rlverify_train_sac(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``rlverify train sac Pendulum-v1`` trains the preset (made tiny here), reports the final
    evaluation against the -200 threshold and writes a run folder that evaluates again."""
    out = tmp_path / "run"
    tiny = ["--set", "actor_hidden_sizes=8", "--set", "critic_hidden_sizes=8",
            "--set", "batch_size=8", "--set", "learning_starts=50"]  # fmt: skip
    code = main(["train", "sac", "Pendulum-v1", "--steps", "100", "--out", str(out),
                 "--no-progress", *tiny])  # fmt: skip
    assert code == 0
    assert "SAC Pendulum-v1 seed 0: 100 steps" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algo"] == "sac"
    assert summary["threshold"] == -200.0
    assert summary["reached_threshold"] is False
    assert summary["overrides"]["batch_size"] == 8
    assert main(["evaluate", str(out), "--episodes", "1"]) == 0
    assert "SAC Pendulum-v1 (seed 0, 100 steps)" in capsys.readouterr().out


# -- the whole step, checked by rlverify.testing.check_update ----------------------------------


class _OneBatch:
    """A replay buffer that returns the kit's batch, as the agent's buffer would (NumPy)."""

    def __init__(self, batch: Any) -> None:
        self.batch = AgentBatch(*(getattr(batch, name).numpy() for name in AgentBatch._fields))

    def sample(self, batch_size: int, rng: np.random.Generator) -> AgentBatch:
        assert batch_size == len(self.batch.rewards)
        return self.batch


class _ValuesOfB(nn.Module):
    """The agent's critics return ``[B]``; the kit's return ``[B, 1]``."""

    def __init__(self, critic: nn.Module) -> None:
        super().__init__()
        self.critic = critic

    def forward(self, states: Tensor, actions: Tensor) -> Tensor:
        out: Tensor = self.critic(states, actions)
        return out.squeeze(1)


def _hand_over(agent: SAC, batch: Any, noise: Tensor, next_noise: Tensor, **kit: Any) -> None:
    """Give the agent the kit's networks and optimisers under the attributes its ``_update``
    reads, the batch as its buffer's sample and the kit's noise as its two draws, then take one
    gradient step and the soft update that the loop makes after it."""
    critics = [kit["critic_1"], kit["critic_2"]]
    targets = [kit["critic_1_target"], kit["critic_2_target"]]
    draws = iter([noise, next_noise])
    for name, value in {
        "actor": kit["actor"],
        "critic_1": _ValuesOfB(critics[0]),
        "critic_2": _ValuesOfB(critics[1]),
        "critic_1_target": _ValuesOfB(targets[0]),
        "critic_2_target": _ValuesOfB(targets[1]),
        "actor_optimizer": kit["actor_optimizer"],
        "critic_optimizer": kit["critic_optimizer"],
        "_actor_parameters": list(kit["actor"].parameters()),
        "_critic_parameters": [p for critic in critics for p in critic.parameters()],
        "_target_pairs": [
            (list(target.parameters()), list(critic.parameters()))
            for target, critic in zip(targets, critics, strict=True)
        ],
        "buffer": _OneBatch(batch),
        "_noise": lambda rows: next(draws),
    }.items():
        setattr(agent, name, value)
    agent._update(0)
    agent._update_targets()


def _learnt_temperature_step(agent: SAC) -> Callable[..., None]:
    def step(
        batch: Any,
        *,
        actor: nn.Module,
        critic_1: nn.Module,
        critic_2: nn.Module,
        critic_1_target: nn.Module,
        critic_2_target: nn.Module,
        log_alpha: Tensor,
        actor_optimizer: torch.optim.Optimizer,
        alpha_optimizer: torch.optim.Optimizer,
        critic_optimizer: torch.optim.Optimizer,
        gamma: float,
        tau: float,
        target_entropy: float,
        noise: Tensor,
        next_noise: Tensor,
    ) -> None:
        agent.config = dataclasses.replace(
            agent.config, gamma=gamma, tau=tau, batch_size=len(batch), target_entropy=target_entropy
        )
        temperature = SimpleNamespace(
            log_alpha=log_alpha, alpha=lambda: float(log_alpha.detach().exp())
        )
        agent.temperature = temperature  # type: ignore[assignment]
        agent.alpha_optimizer = alpha_optimizer  # type: ignore[assignment]
        _hand_over(
            agent, batch, noise, next_noise, actor=actor, critic_1=critic_1, critic_2=critic_2,
            critic_1_target=critic_1_target, critic_2_target=critic_2_target,
            actor_optimizer=actor_optimizer, critic_optimizer=critic_optimizer,
        )  # fmt: skip

    return step


def _fixed_temperature_step(agent: SAC) -> Callable[..., None]:
    def step(
        batch: Any,
        *,
        actor: nn.Module,
        critic_1: nn.Module,
        critic_2: nn.Module,
        critic_1_target: nn.Module,
        critic_2_target: nn.Module,
        alpha: float,
        actor_optimizer: torch.optim.Optimizer,
        critic_optimizer: torch.optim.Optimizer,
        gamma: float,
        tau: float,
        noise: Tensor,
        next_noise: Tensor,
    ) -> None:
        agent.config = dataclasses.replace(
            agent.config, gamma=gamma, tau=tau, batch_size=len(batch), alpha=alpha
        )
        _hand_over(
            agent, batch, noise, next_noise, actor=actor, critic_1=critic_1, critic_2=critic_2,
            critic_1_target=critic_1_target, critic_2_target=critic_2_target,
            actor_optimizer=actor_optimizer, critic_optimizer=critic_optimizer,
        )  # fmt: skip

    return step


@pytest.mark.slow
def test_the_agents_update_step_passes_check_update() -> None:
    """The agent's own ``_update`` (and the soft update after it), handed the kit's networks,
    optimisers, batch and noise, is a correct SAC step: Stable-Baselines3's order, learnt
    temperature on ``-log α (log π + H̄)``."""
    agent = SAC("Pendulum-v1", seed=0)
    check_update("sac", _learnt_temperature_step(agent), max_examples=30)


@pytest.mark.slow
def test_the_agents_fixed_temperature_step_passes_check_update() -> None:
    agent = SAC("Pendulum-v1", dataclasses.replace(SAC.default_config("Pendulum-v1"), alpha=0.1))
    check_update("sac", _fixed_temperature_step(agent), max_examples=30)


@pytest.mark.slow
def test_the_adapter_is_not_vacuous_alpha_after_the_temperature_step_is_caught(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """An agent that read α after its temperature step (a plausible slip in this order) fails."""
    from rlverify.testing import UpdateMismatch

    agent = SAC("Pendulum-v1", seed=0)
    original = rlt.sac_critic_target

    def late_alpha(*args: Any, **kwargs: Any) -> Any:
        assert agent.temperature is not None
        return original(*args, **{**kwargs, "alpha": agent.temperature.alpha()})

    monkeypatch.setattr(rlt, "sac_critic_target", late_alpha)
    with pytest.raises(UpdateMismatch):
        check_update("sac", _learnt_temperature_step(agent), max_examples=30)
