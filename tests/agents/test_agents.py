"""DQN and DDPG: supported spaces, seeding, the SB3-style API, and updates made of rlverify.torch."""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import rlverify.torch as rlt
from rlverify.agents import DDPG, DQN, DDPGConfig, DQNConfig
from rlverify.errors import ConfigError, TrainingDiverged
from tests.agents.conftest import NAN_REWARD_ENV, agent_state, state_equal

# -- spaces and bad input ------------------------------------------------------------------------


def test_dqn_refuses_a_box_action_space() -> None:
    with pytest.raises(
        ConfigError, match=r"DQN needs a Discrete action space; Pendulum-v1 .*use DDPG"
    ):
        DQN("Pendulum-v1")


def test_ddpg_refuses_a_discrete_action_space() -> None:
    with pytest.raises(ConfigError, match=r"DDPG needs a Box action space; CartPole-v1 .*use DQN"):
        DDPG("CartPole-v1")


def test_discrete_observations_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"DQN needs a Box observation space; FrozenLake-v1"):
        DQN("FrozenLake-v1")


def test_unbounded_actions_are_refused() -> None:
    env = gym.make("Pendulum-v1")
    env.action_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
    with pytest.raises(ConfigError, match="DDPG needs finite action bounds"):
        DDPG(env)


def test_unknown_env_id_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"cannot make environment 'NoSuchEnv-v9'"):
        DQN.from_preset("NoSuchEnv-v9")


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_bad_seed_is_named(seed: Any) -> None:
    with pytest.raises(ConfigError, match=r"seed must be a non-negative integer"):
        DQN("CartPole-v1", seed=seed)


@pytest.mark.parametrize("steps", [0, -5, 2.0])
def test_bad_step_count_is_named(steps: Any, tiny_dqn: DQNConfig) -> None:
    with pytest.raises(ConfigError, match=r"total_timesteps must be a positive"):
        DQN("CartPole-v1", tiny_dqn).learn(steps)


def test_wrong_config_type_is_refused(tiny_ddpg: DDPGConfig) -> None:
    with pytest.raises(ConfigError, match="config must be a DQNConfig, got DDPGConfig"):
        DQN("CartPole-v1", tiny_ddpg)  # type: ignore[arg-type]


def test_non_finite_loss_stops_and_names_the_step(tiny_dqn: DQNConfig) -> None:
    """A NaN reward makes the TD target and the loss NaN; training stops before the optimiser
    steps, naming the environment step, and the weights are still finite."""
    agent = DQN(NAN_REWARD_ENV, tiny_dqn, seed=0)
    with pytest.raises(TrainingDiverged, match=r"DQN loss became nan at step \d+ \(update \d+\)"):
        agent.learn(5_000)
    assert 300 <= agent.num_timesteps < 5_000
    assert all(torch.isfinite(p).all() for p in agent.q_network.parameters())


# -- seeding --------------------------------------------------------------------------------------


@pytest.mark.slow
def test_same_seed_same_run_bit_for_bit(tiny_dqn: DQNConfig) -> None:
    """Two agents with one seed produce identical weights, optimiser state, buffer and log."""
    first = DQN("CartPole-v1", tiny_dqn, seed=7).learn(600)
    second = DQN("CartPole-v1", tiny_dqn, seed=7).learn(600)
    assert state_equal(agent_state(first), agent_state(second))


def test_different_seeds_differ(tiny_dqn: DQNConfig) -> None:
    first = DQN("CartPole-v1", tiny_dqn, seed=1).learn(300)
    second = DQN("CartPole-v1", tiny_dqn, seed=2).learn(300)
    assert not state_equal(agent_state(first), agent_state(second))


def test_ddpg_same_seed_same_run(tiny_ddpg: DDPGConfig) -> None:
    first = DDPG("Pendulum-v1", tiny_ddpg, seed=5).learn(300)
    second = DDPG("Pendulum-v1", tiny_ddpg, seed=5).learn(300)
    assert state_equal(agent_state(first), agent_state(second))


def test_agent_leaves_torch_global_generator_alone(tiny_dqn: DQNConfig) -> None:
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    DQN("CartPole-v1", tiny_dqn, seed=0).learn(300)
    torch.testing.assert_close(torch.rand(3), expected, rtol=0, atol=0)


# -- API --------------------------------------------------------------------------------------------


def test_predict_single_and_batched(tiny_dqn: DQNConfig) -> None:
    agent = DQN("CartPole-v1", tiny_dqn, seed=0)
    obs, _ = agent.env.reset(seed=0)
    action, state = agent.predict(obs, deterministic=True)
    assert state is None
    assert action.shape == ()
    assert agent.env.action_space.contains(int(action))
    actions, _ = agent.predict(np.stack([obs] * 5))
    assert actions.shape == (5,)
    with pytest.raises(ValueError, match=r"observation must have shape \(4,\)"):
        agent.predict(np.zeros(3))


def test_evaluate_returns_mean_and_std(tiny_dqn: DQNConfig) -> None:
    agent = DQN("CartPole-v1", tiny_dqn, seed=0)
    mean, std = agent.evaluate(n_episodes=3, seed=5)
    assert isinstance(mean, float)
    assert std >= 0.0
    assert (mean, std) == agent.evaluate(n_episodes=3, seed=5)


def test_ddpg_actions_scale_to_the_box_bounds(tiny_ddpg: DDPGConfig) -> None:
    """Normalised −1 and 1 land on Pendulum's bounds ±2, and training actions stay within them."""
    agent = DDPG("Pendulum-v1", tiny_ddpg, seed=0)
    np.testing.assert_allclose(agent.scale_action(np.array([-1.0])), [-2.0])
    np.testing.assert_allclose(agent.scale_action(np.array([1.0])), [2.0])
    np.testing.assert_allclose(agent.scale_action(np.array([0.0])), [0.0])
    np.testing.assert_allclose(agent.scale_action(np.array([5.0])), [2.0])
    obs, _ = agent.env.reset(seed=0)
    action, _ = agent.predict(obs)
    assert action.shape == (1,)
    assert -2.0 <= float(action[0]) <= 2.0


def test_ddpg_warm_up_is_uniform_random(tiny_ddpg: DDPGConfig) -> None:
    """During the warm-up the stored (normalised) actions cover [-1, 1] roughly uniformly."""
    config = DDPGConfig(**{**tiny_ddpg.__dict__, "learning_starts": 2_000, "buffer_size": 2_000})
    agent = DDPG("Pendulum-v1", config, seed=0).learn(2_000)
    actions = agent.buffer.actions[: len(agent.buffer), 0]
    assert actions.min() >= -1.0
    assert actions.max() <= 1.0
    histogram, _ = np.histogram(actions, bins=4, range=(-1, 1))
    assert np.min(histogram) > 400


def test_ou_noise_explores_and_resets_each_episode(tiny_ddpg: DDPGConfig) -> None:
    agent = DDPG("Pendulum-v1", tiny_ddpg, seed=0)
    draws = np.array([agent.noise.sample() for _ in range(500)])
    assert draws.std() > 0.05
    assert abs(np.corrcoef(draws[:-1, 0], draws[1:, 0])[0, 1]) > 0.9  # correlated in time
    agent.noise.reset()
    state: Any = agent.noise.state_dict()["state"]
    assert np.array_equal(state, np.zeros(1))


# -- the updates go through rlverify.torch --------------------------------------------------------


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


def test_dqn_update_calls_the_verified_functions(
    spy: Callable[..., Counter[str]], tiny_dqn: DQNConfig
) -> None:
    names = ("dqn_td_target", "double_dqn_td_target", "dqn_loss", "huber_td_loss",
             "clip_grad_norm", "hard_update", "soft_update", "epsilon_greedy",
             "linear_schedule")  # fmt: skip
    calls = spy(*names)
    config = DQNConfig(**{**tiny_dqn.__dict__, "double_q": False})
    assert config.max_grad_norm is not None
    agent = DQN("CartPole-v1", config, seed=0).learn(600)
    updates = agent.num_updates
    assert updates == (600 - 100) // 2
    assert calls["dqn_td_target"] == updates
    assert calls["double_dqn_td_target"] == 0
    assert calls["dqn_loss"] == updates
    assert calls["huber_td_loss"] == 0
    assert calls["clip_grad_norm"] == updates
    assert calls["hard_update"] == 1 + 600 // 50  # the initial copy, then every 50 steps
    assert calls["epsilon_greedy"] == 500
    assert calls["linear_schedule"] >= 500


def test_dqn_huber_option_and_no_clipping(
    spy: Callable[..., Counter[str]], tiny_dqn: DQNConfig
) -> None:
    """loss="huber" trains on huber_td_loss alone; max_grad_norm=None clips nothing."""
    calls = spy("dqn_loss", "huber_td_loss", "clip_grad_norm")
    config = dataclasses.replace(tiny_dqn, loss="huber", max_grad_norm=None)
    agent = DQN("CartPole-v1", config, seed=0).learn(300)
    assert calls["huber_td_loss"] == agent.num_updates > 0
    assert calls["dqn_loss"] == 0
    assert calls["clip_grad_norm"] == 0


def test_double_and_soft_variants(spy: Callable[..., Counter[str]], tiny_dqn: DQNConfig) -> None:
    calls = spy("dqn_td_target", "double_dqn_td_target", "soft_update", "hard_update")
    config = DQNConfig(**{**tiny_dqn.__dict__, "double_q": True, "tau": 0.1})
    agent = DQN("CartPole-v1", config, seed=0).learn(400)
    assert calls["double_dqn_td_target"] == agent.num_updates > 0
    assert calls["dqn_td_target"] == 0
    assert calls["soft_update"] == 400 // 50
    assert calls["hard_update"] == 1


@pytest.mark.parametrize("loss", ["mse", "huber"])
def test_dqn_trains_on_the_loss_the_verified_function_returns(
    spy: Callable[..., Counter[str]], tiny_dqn: DQNConfig, loss: str
) -> None:
    """With the loss function's value multiplied by zero the Q-network cannot move: the gradient
    that trains it is the gradient of what dqn_loss (or huber_td_loss) returns, nothing computed
    beside it."""
    name = {"mse": "dqn_loss", "huber": "huber_td_loss"}[loss]
    spy(name, transform={name: lambda value: value * 0.0})
    agent = DQN("CartPole-v1", DQNConfig(**{**tiny_dqn.__dict__, "loss": loss}), seed=0)
    before = {k: v.clone() for k, v in agent.q_network.state_dict().items()}
    agent.learn(400)
    assert agent.num_updates > 0
    assert state_equal(before, agent.q_network.state_dict())


def _zeroing_clip(gradients: Any, *, max_norm: float) -> Any:
    """A stand-in for clip_grad_norm that scales every gradient it is handed to zero, in place."""
    for gradient in gradients:
        gradient.zero_()
    return torch.tensor(0.0)


def test_optimisers_step_on_the_gradients_clip_grad_norm_scales(
    monkeypatch: pytest.MonkeyPatch, tiny_dqn: DQNConfig, tiny_ddpg: DDPGConfig
) -> None:
    """clip_grad_norm is handed the very gradient tensors each optimiser then reads: when it scales
    them to zero, no network moves (Adam with zero gradients leaves the weights as they are)."""
    monkeypatch.setattr(rlt, "clip_grad_norm", _zeroing_clip)
    dqn = DQN("CartPole-v1", tiny_dqn, seed=0)
    ddpg = DDPG("Pendulum-v1", dataclasses.replace(tiny_ddpg, max_grad_norm=1.0), seed=0)
    networks = [dqn.q_network, ddpg.actor, ddpg.critic]
    before = [{k: v.clone() for k, v in net.state_dict().items()} for net in networks]
    dqn.learn(300)
    ddpg.learn(150)
    assert dqn.num_updates > 0
    assert ddpg.num_updates > 0
    for old, net in zip(before, networks, strict=True):
        assert state_equal(old, net.state_dict())


def test_ddpg_update_calls_the_verified_functions(
    spy: Callable[..., Counter[str]], tiny_ddpg: DDPGConfig
) -> None:
    calls = spy("ddpg_critic_target", "critic_loss", "actor_loss", "soft_update", "hard_update",
                "clip_grad_norm")  # fmt: skip
    config = dataclasses.replace(tiny_ddpg, max_grad_norm=1.0)
    agent = DDPG("Pendulum-v1", config, seed=0).learn(300)
    updates = agent.num_updates
    assert updates == 300 - 100
    assert calls["clip_grad_norm"] == 2 * updates  # the critic's gradients, then the actor's
    assert calls["ddpg_critic_target"] == updates
    assert calls["critic_loss"] == updates
    assert calls["actor_loss"] == updates
    assert calls["soft_update"] == 2 * updates
    assert calls["hard_update"] == 2


@pytest.mark.parametrize(("zeroed", "frozen"), [("critic_loss", "critic"), ("actor_loss", "actor")])
def test_ddpg_trains_on_the_verified_losses(
    spy: Callable[..., Counter[str]], tiny_ddpg: DDPGConfig, zeroed: str, frozen: str
) -> None:
    spy(zeroed, transform={zeroed: lambda loss: loss * 0.0})
    agent = DDPG("Pendulum-v1", tiny_ddpg, seed=0)
    network = getattr(agent, frozen)
    before = {k: v.clone() for k, v in network.state_dict().items()}
    agent.learn(250)
    assert agent.num_updates > 0
    assert state_equal(before, network.state_dict())


def test_ddpg_targets_move_only_through_soft_update(
    monkeypatch: pytest.MonkeyPatch, tiny_ddpg: DDPGConfig
) -> None:
    monkeypatch.setattr(rlt, "soft_update", lambda target, online, *, tau: None)
    agent = DDPG("Pendulum-v1", tiny_ddpg, seed=0)
    before = {k: v.clone() for k, v in agent.actor_target.state_dict().items()}
    agent.learn(250)
    assert state_equal(before, agent.actor_target.state_dict())
    assert not state_equal(before, agent.actor.state_dict())


def test_truncated_transitions_still_bootstrap(
    monkeypatch: pytest.MonkeyPatch, tiny_dqn: DQNConfig
) -> None:
    """The target is handed the sampled ``terminated`` flags alone: a time-limit cut
    (``truncated``) must not zero the bootstrap."""
    handed: list[torch.Tensor] = []
    original = rlt.double_dqn_td_target

    def spy_target(reward: Any, online: Any, target: Any, terminated: Any, **kw: Any) -> Any:
        handed.append(terminated.clone())
        return original(reward, online, target, terminated, **kw)

    monkeypatch.setattr(rlt, "double_dqn_td_target", spy_target)
    env = gym.make("CartPole-v1", max_episode_steps=10)
    config = DQNConfig(**{**tiny_dqn.__dict__, "buffer_size": 300, "batch_size": 64})
    agent = DQN(env, config, seed=0)
    sampled: list[Any] = []
    sample = agent.buffer.sample

    def spy_sample(batch_size: int, rng: np.random.Generator) -> Any:
        batch = sample(batch_size, rng)
        sampled.append(batch)
        return batch

    monkeypatch.setattr(agent.buffer, "sample", spy_sample)
    agent.learn(300)
    assert len(handed) == len(sampled) > 0
    cut_only = 0
    for flags, batch in zip(handed, sampled, strict=True):
        np.testing.assert_array_equal(flags.numpy(), batch.terminated)
        cut_only += int((batch.truncated & ~batch.terminated).sum())
    assert cut_only > 0


def test_top_level_names_are_the_agents() -> None:
    import rlverify
    import rlverify.agents

    assert rlverify.DQN is rlverify.agents.DQN
    assert rlverify.DDPG is rlverify.agents.DDPG
    assert rlverify.SAC is rlverify.agents.SAC


def test_exploratory_predict(tiny_dqn: DQNConfig, tiny_ddpg: DDPGConfig) -> None:
    """deterministic=False explores: over many calls it picks more than one action."""
    dqn = DQN("CartPole-v1", DQNConfig(**{**tiny_dqn.__dict__, "exploration_final_eps": 0.5}))
    obs, _ = dqn.env.reset(seed=0)
    assert len({int(dqn.predict(obs, deterministic=False)[0]) for _ in range(50)}) == 2
    ddpg = DDPG("Pendulum-v1", tiny_ddpg)
    obs, _ = ddpg.env.reset(seed=0)
    noisy = {float(ddpg.predict(obs, deterministic=False)[0][0]) for _ in range(5)}
    assert len(noisy) == 5
    assert all(-2.0 <= a <= 2.0 for a in noisy)


def test_schedules_anneal_over_the_run(tiny_dqn: DQNConfig, tiny_ddpg: DDPGConfig) -> None:
    """ε, the DQN learning rate, the DDPG noise scale and learning rates follow their linear
    schedules over the run length given to learn."""
    dqn = DQN("CartPole-v1", DQNConfig(**{**tiny_dqn.__dict__, "learning_rate_end": 1e-4}))
    dqn.learn(400)
    assert dqn.exploration_rate(0) == 1.0
    assert dqn.exploration_rate(80) == dqn.config.exploration_final_eps  # 20% of 400 steps
    assert dqn.learning_rate_at(200) == pytest.approx((1e-3 + 1e-4) / 2)
    assert dqn.optimizer.param_groups[0]["lr"] == pytest.approx(dqn.learning_rate_at(400), abs=1e-6)
    overrides = {"noise_sigma_end": 0.1, "learning_rate_end_fraction": 0.2}
    ddpg = DDPG("Pendulum-v1", DDPGConfig(**{**tiny_ddpg.__dict__, **overrides})).learn(500)
    assert ddpg.noise_scale(0) == 0.5
    assert ddpg.noise_scale(500) == pytest.approx(0.1)
    assert ddpg.episode_log["exploration"][-1] == ddpg.noise_scale(
        399
    )  # the last step of an episode
    assert ddpg.actor_optimizer.param_groups[0]["lr"] == pytest.approx(0.2e-3, rel=1e-2)


def test_optimiser_steps_run_the_optimisers_hooks(
    tiny_dqn: DQNConfig, tiny_ddpg: DDPGConfig
) -> None:
    """Every gradient step goes through ``optimizer.step()``: a step hook registered on each
    optimiser (the public way to watch one) runs once per update, and a global one for each."""
    from torch.optim.optimizer import register_optimizer_step_post_hook

    calls: Counter[str] = Counter()
    handle = register_optimizer_step_post_hook(lambda *_: calls.update(["global"]))
    try:
        dqn = DQN("CartPole-v1", tiny_dqn, seed=0)
        dqn.optimizer.register_step_post_hook(lambda *_: calls.update(["dqn"]))
        dqn.learn(300)
        ddpg = DDPG("Pendulum-v1", tiny_ddpg, seed=0)
        ddpg.critic_optimizer.register_step_post_hook(lambda *_: calls.update(["critic"]))
        ddpg.actor_optimizer.register_step_post_hook(lambda *_: calls.update(["actor"]))
        ddpg.learn(150)
    finally:
        handle.remove()
    assert calls["dqn"] == dqn.num_updates > 0
    assert calls["critic"] == calls["actor"] == ddpg.num_updates > 0
    assert calls["global"] == dqn.num_updates + 2 * ddpg.num_updates


def test_ddpg_actor_step_computes_no_critic_gradient(tiny_ddpg: DDPGConfig) -> None:
    """The actor step differentiates through the critic into the actor's parameters only: each
    critic parameter receives one gradient per update (its own step's), each actor parameter one.
    A backward pass into every parameter would give the critic two and cost a third more."""
    agent = DDPG("Pendulum-v1", tiny_ddpg, seed=0)
    received: Counter[str] = Counter()
    for name, network in (("critic", agent.critic), ("actor", agent.actor)):
        for parameter in network.parameters():
            parameter.register_post_accumulate_grad_hook(
                lambda _, name=name: received.update([name])
            )
    agent.learn(150)
    critic_size = len(list(agent.critic.parameters()))
    actor_size = len(list(agent.actor.parameters()))
    assert received["critic"] == critic_size * agent.num_updates > 0
    assert received["actor"] == actor_size * agent.num_updates


# -- bfloat16 hidden layers ------------------------------------------------------------------------


def _mlp_pair(hidden: tuple[int, ...]) -> tuple[Any, Any]:
    """A float32 MLP and a bfloat16-hidden MLP with the same weights."""
    from rlverify.agents.networks import MLP

    torch.manual_seed(11)
    exact = MLP(5, hidden, 3)
    mixed = MLP(5, hidden, 3, hidden_dtype=torch.bfloat16)
    mixed.load_state_dict(exact.state_dict())
    return exact, mixed


def test_bfloat16_runs_only_the_hidden_to_hidden_layers_in_bfloat16() -> None:
    exact, mixed = _mlp_pair((32, 24, 16))
    x = torch.randn(64, 5, generator=torch.Generator().manual_seed(3)) * 3.0
    w = [(layer.weight, layer.bias) for layer in exact.layers]
    bf = torch.bfloat16
    # By hand: the first and last layer in float32, the two between hidden layers in bfloat16.
    h = torch.relu(x @ w[0][0].T + w[0][1])
    h = torch.relu(torch.nn.functional.linear(h.to(bf), w[1][0].to(bf), w[1][1].to(bf)))
    h = torch.relu(torch.nn.functional.linear(h, w[2][0].to(bf), w[2][1].to(bf)))
    expected = torch.nn.functional.linear(h.float(), w[3][0], w[3][1])
    out = mixed(x)
    assert out.dtype == torch.float32
    assert torch.equal(out, expected)
    reference = exact(x)
    assert not torch.equal(out, reference)  # the setting does change the arithmetic ...
    torch.testing.assert_close(out, reference, rtol=0.05, atol=0.05)  # ... by bfloat16's rounding


def test_bfloat16_gradients_are_float32_and_close_to_exact() -> None:
    exact, mixed = _mlp_pair((48, 40))
    x = torch.randn(128, 5, generator=torch.Generator().manual_seed(4))
    exact(x).square().mean().backward()
    mixed(x).square().mean().backward()
    for a, b in zip(exact.parameters(), mixed.parameters(), strict=True):
        assert b.grad is not None and a.grad is not None
        assert b.dtype == b.grad.dtype == torch.float32
        cosine = torch.nn.functional.cosine_similarity(a.grad.flatten(), b.grad.flatten(), dim=0)
        assert cosine > 0.99


def test_one_hidden_layer_has_nothing_to_run_in_bfloat16() -> None:
    exact, mixed = _mlp_pair((16,))
    x = torch.randn(8, 5)
    assert torch.equal(exact(x), mixed(x))


def test_mlp_refuses_other_hidden_dtypes() -> None:
    from rlverify.agents.networks import MLP, precision_dtype

    with pytest.raises(ValueError, match=r"hidden_dtype must be torch.float32 or torch.bfloat16"):
        MLP(2, (4, 4), 1, hidden_dtype=torch.float16)
    with pytest.raises(ValueError, match=r"precision must be one of float32, bfloat16, got 'x'"):
        precision_dtype("x")


def test_hidden_precision_reaches_every_network_and_the_checkpoint(
    tiny_dqn: DQNConfig, tiny_ddpg: DDPGConfig, tmp_path: Any
) -> None:
    dqn_config = dataclasses.replace(tiny_dqn, hidden_sizes=(16, 16), hidden_precision="bfloat16")
    ddpg_config = dataclasses.replace(
        tiny_ddpg,
        actor_hidden_sizes=(16, 16),
        critic_hidden_sizes=(16, 16),
        hidden_precision="bfloat16",
    )
    dqn = DQN("CartPole-v1", dqn_config, seed=2).learn(300)
    ddpg = DDPG("Pendulum-v1", ddpg_config, seed=2).learn(300)
    networks = [dqn.q_network, dqn.target_network, ddpg.actor, ddpg.critic]
    networks += [ddpg.actor_target, ddpg.critic_target]
    assert all(network.net.hidden_dtype is torch.bfloat16 for network in networks)  # type: ignore[union-attr]
    # Reproducible like float32 runs, and different from them.
    again = DDPG("Pendulum-v1", ddpg_config, seed=2).learn(300)
    assert state_equal(agent_state(ddpg), agent_state(again))
    exact = DDPG("Pendulum-v1", dataclasses.replace(ddpg_config, hidden_precision="float32"), 2)
    assert not state_equal(agent_state(ddpg), agent_state(exact.learn(300)))
    # A checkpoint brings the setting back with it.
    for agent, cls in ((dqn, DQN), (ddpg, DDPG)):
        path = tmp_path / f"{cls.__name__}.pt"
        agent.save(path)
        loaded = cls.load(path)
        assert loaded.config.hidden_precision == "bfloat16"
        obs = np.stack([agent.env.observation_space.sample() for _ in range(4)])
        assert np.array_equal(agent.predict(obs)[0], loaded.predict(obs)[0])
