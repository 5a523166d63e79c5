"""rlverify's agents against a lean hand-written loop of the same algorithm, in the same process.

The lean loops below are DQN and DDPG written the way CleanRL writes them: one function, top to
bottom, public torch only, no input checks, no all-or-nothing step, no checkpoints. They run the SB3
zoo hyperparameters of ``test_agents_throughput.py`` (DQN on CartPole-v1, DDPG on Pendulum-v1), with
the same networks, optimiser, loss, batch, schedule of gradient steps and target updates as the
rlverify agent given that config, so the difference in time is what the agent's structure costs.
Each loop runs twice: as CleanRL writes it (``lean``: torch's default Adam; DDPG's actor loss
differentiated into the critic's weights too, which are then discarded), and with the two choices
of the agent's that CleanRL does not make (``lean-fused``: Adam's fused kernel, and the actor's
backward pass into the actor's parameters alone, both public torch), so that the agent is compared
with a loop doing the same arithmetic. Stable-Baselines3 runs the same config beside them.

Each test runs the four one after another, in a rotating order, ``ROUNDS`` times, with one torch
thread, and reports each one's median CPU time (the process's, which other jobs on a shared machine
move less than wall time) and spread ((max - min) / median), and each one's ratio to both lean
loops (of the medians, and the median of the per-round ratios). No time is asserted:
the figures are for reading. ``RLVERIFY_BENCH_QUICK=1`` shortens every run; ``RLVERIFY_LEAN_ROUNDS``
sets the number of rounds.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")
gym = pytest.importorskip("gymnasium")
pytest.importorskip("stable_baselines3")

from torch import nn  # noqa: E402
from torch.nn import functional  # noqa: E402

from benchmarks.test_agents_throughput import (  # noqa: E402
    RLV_ZOO_DDPG,
    RLV_ZOO_DQN,
    ZOO_DDPG,
    ZOO_DDPG_SIGMA,
    ZOO_DDPG_STEPS,
    ZOO_DQN,
    ZOO_DQN_STEPS,
    _sb3_ddpg,
    _sb3_dqn,
)
from rlverify.agents import DDPG, DQN  # noqa: E402

ROUNDS = int(os.environ.get("RLVERIFY_LEAN_ROUNDS", "3"))
BASELINES = ("lean", "lean-fused")


def _mlp(sizes: list[int], output_activation: nn.Module | None = None) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[k], sizes[k + 1]))
        if k < len(sizes) - 2:
            layers.append(nn.ReLU())
    if output_activation is not None:
        layers.append(output_activation)
    return nn.Sequential(*layers)


def lean_dqn(total_steps: int, seed: int, *, fused: bool) -> int:
    """DQN on CartPole-v1 at the zoo config; returns the number of gradient steps taken.
    ``fused``: Adam's fused kernel, as the agent has, instead of torch's default."""
    hp = ZOO_DQN
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    env = gym.make("CartPole-v1")
    n_obs, n_actions = env.observation_space.shape[0], int(env.action_space.n)
    hidden = hp["policy_kwargs"]["net_arch"]
    q_network = _mlp([n_obs, *hidden, n_actions])
    target_network = _mlp([n_obs, *hidden, n_actions])
    target_network.load_state_dict(q_network.state_dict())
    optimizer = torch.optim.Adam(q_network.parameters(), lr=hp["learning_rate"], fused=fused)

    size = min(hp["buffer_size"], total_steps)
    observations = np.zeros((size, n_obs), dtype=np.float32)
    next_observations = np.zeros((size, n_obs), dtype=np.float32)
    actions = np.zeros(size, dtype=np.int64)
    rewards = np.zeros(size, dtype=np.float32)
    terminations = np.zeros(size, dtype=bool)

    exploration_steps = round(hp["exploration_fraction"] * total_steps)
    final_eps = hp["exploration_final_eps"]
    gradient_steps = 0
    obs, _ = env.reset(seed=seed)
    for step in range(total_steps):
        if step < hp["learning_starts"]:
            action = int(rng.integers(n_actions))
        else:
            epsilon = max(final_eps, 1.0 + (final_eps - 1.0) * step / exploration_steps)
            if rng.random() < epsilon:
                action = int(rng.integers(n_actions))
            else:
                with torch.no_grad():
                    action = int(q_network(torch.from_numpy(obs).unsqueeze(0)).argmax())
        next_obs, reward, terminated, truncated, _ = env.step(action)
        slot = step % size
        observations[slot], next_observations[slot] = obs, next_obs
        actions[slot], rewards[slot], terminations[slot] = action, reward, terminated
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()

        done = step + 1
        if done % hp["target_update_interval"] == 0:
            with torch.no_grad():
                for t, o in zip(target_network.parameters(), q_network.parameters()):
                    t.copy_(o)
        if done > hp["learning_starts"] and done % hp["train_freq"] == 0:
            for _ in range(hp["gradient_steps"]):
                index = rng.integers(0, min(done, size), size=hp["batch_size"])
                with torch.no_grad():
                    next_q = target_network(torch.from_numpy(next_observations[index]))
                    not_done = torch.from_numpy(~terminations[index])
                    target = torch.from_numpy(rewards[index]) + hp["gamma"] * not_done * (
                        next_q.max(dim=1).values
                    )
                q_values = q_network(torch.from_numpy(observations[index]))
                taken = q_values.gather(1, torch.from_numpy(actions[index]).unsqueeze(1))
                loss = functional.smooth_l1_loss(taken.squeeze(1), target)
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(q_network.parameters(), 10.0)
                optimizer.step()
                gradient_steps += 1
    env.close()
    return gradient_steps


class _Critic(nn.Module):
    def __init__(self, n_obs: int, n_actions: int, hidden: list[int]) -> None:
        super().__init__()
        self.net = _mlp([n_obs + n_actions, *hidden, 1])

    def forward(self, observations: Any, actions: Any) -> Any:
        return self.net(torch.cat([observations, actions], dim=1))


def lean_ddpg(total_steps: int, seed: int, *, fused: bool) -> int:
    """DDPG on Pendulum-v1 at the zoo config; returns the number of gradient steps taken.
    ``fused``: Adam's fused kernel and the actor's backward pass into the actor alone, as the agent
    has, instead of torch's default Adam and a backward pass into the critic too (CleanRL's)."""
    hp = ZOO_DDPG
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    env = gym.make("Pendulum-v1")
    n_obs, n_actions = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high
    hidden = hp["policy_kwargs"]["net_arch"]
    actor = _mlp([n_obs, *hidden, n_actions], nn.Tanh())
    actor_target = _mlp([n_obs, *hidden, n_actions], nn.Tanh())
    critic, critic_target = _Critic(n_obs, n_actions, hidden), _Critic(n_obs, n_actions, hidden)
    actor_target.load_state_dict(actor.state_dict())
    critic_target.load_state_dict(critic.state_dict())
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=hp["learning_rate"], fused=fused)
    critic_optimizer = torch.optim.Adam(critic.parameters(), lr=hp["learning_rate"], fused=fused)
    actor_parameters = list(actor.parameters())
    pairs = [
        *zip(actor_target.parameters(), actor.parameters()),
        *zip(critic_target.parameters(), critic.parameters()),
    ]

    size = min(hp["buffer_size"], total_steps)
    observations = np.zeros((size, n_obs), dtype=np.float32)
    next_observations = np.zeros((size, n_obs), dtype=np.float32)
    actions = np.zeros((size, n_actions), dtype=np.float32)
    rewards = np.zeros(size, dtype=np.float32)
    terminations = np.zeros(size, dtype=bool)

    gradient_steps = 0
    obs, _ = env.reset(seed=seed)
    for step in range(total_steps):
        # Actions in [-1, 1], scaled to the environment's bounds when applied.
        if step < hp["learning_starts"]:
            action = rng.uniform(-1.0, 1.0, size=n_actions)
        else:
            with torch.no_grad():
                action = actor(torch.from_numpy(obs).unsqueeze(0))[0].numpy()
            action = np.clip(action + rng.normal(0.0, ZOO_DDPG_SIGMA, n_actions), -1.0, 1.0)
        env_action = low + (action + 1.0) * 0.5 * (high - low)
        next_obs, reward, terminated, truncated, _ = env.step(env_action)
        slot = step % size
        observations[slot], next_observations[slot] = obs, next_obs
        actions[slot], rewards[slot], terminations[slot] = action, reward, terminated
        obs = next_obs.astype(np.float32)
        if terminated or truncated:
            obs, _ = env.reset()

        done = step + 1
        if done > hp["learning_starts"] and done % hp["train_freq"] == 0:
            for _ in range(hp["gradient_steps"]):
                index = rng.integers(0, min(done, size), size=hp["batch_size"])
                batch_obs = torch.from_numpy(observations[index])
                batch_actions = torch.from_numpy(actions[index])
                batch_next = torch.from_numpy(next_observations[index])
                with torch.no_grad():
                    next_q = critic_target(batch_next, actor_target(batch_next)).squeeze(1)
                    not_done = torch.from_numpy(~terminations[index])
                    target = torch.from_numpy(rewards[index]) + hp["gamma"] * not_done * next_q
                critic_loss = functional.mse_loss(
                    critic(batch_obs, batch_actions).squeeze(1), target
                )
                critic_optimizer.zero_grad()
                critic_loss.backward()
                critic_optimizer.step()

                actor_loss = -critic(batch_obs, actor(batch_obs)).mean()
                actor_optimizer.zero_grad()
                actor_loss.backward(inputs=actor_parameters if fused else None)
                actor_optimizer.step()

                with torch.no_grad():
                    for t, o in pairs:
                        t.lerp_(o, hp["tau"])
                gradient_steps += 1
    env.close()
    return gradient_steps


@pytest.fixture
def one_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _cpu_seconds(run: Callable[[], object]) -> tuple[float, object]:
    started = time.process_time()
    result = run()
    return time.process_time() - started, result


def _interleaved(
    benchmark: Any,
    capsys: pytest.CaptureFixture[str],
    group: str,
    runs: Mapping[str, Callable[[], object]],
) -> None:
    names = list(runs)
    seconds: dict[str, list[float]] = {name: [] for name in names}
    gradient_steps: dict[str, object] = {}
    rounds = iter(range(ROUNDS))

    def one_round() -> None:
        k = next(rounds)
        for name in names[k % len(names) :] + names[: k % len(names)]:  # rotate the order
            cpu, result = _cpu_seconds(runs[name])
            seconds[name].append(cpu)
            gradient_steps[name] = result

    benchmark.group = group
    benchmark.pedantic(one_round, rounds=ROUNDS, iterations=1)
    median = {name: statistics.median(values) for name, values in seconds.items()}
    spread = {name: (max(v) - min(v)) / median[name] for name, v in seconds.items()}
    ratios: dict[str, dict[str, tuple[float, float]]] = {}
    """``ratios[baseline][name]``: the ratio of the medians, and the median of the round ratios."""
    for baseline in BASELINES:
        ratios[baseline] = {
            name: (
                median[name] / median[baseline],
                statistics.median(a / b for a, b in zip(seconds[name], seconds[baseline])),
            )
            for name in names
            if name != baseline
        }
    benchmark.extra_info.update(
        {"cpu_seconds": seconds, "gradient_steps": gradient_steps, "spread": spread,
         "ratios": ratios}
    )  # fmt: skip
    lines = [f"{group}, {ROUNDS} rounds, one thread: CPU seconds (median [each round])"]
    for name in names:
        values = ", ".join(f"{v:.2f}" for v in seconds[name])
        steps = gradient_steps[name]
        counted = "" if steps is None else f", {steps} gradient steps"
        lines.append(
            f"  {name}: {median[name]:.2f} s [{values}], spread {spread[name]:.0%}{counted}"
        )
    for baseline, against in ratios.items():
        lines.append(
            f"  / {baseline}: "
            + "; ".join(f"{n} {m:.3f}x (by round {r:.3f}x)" for n, (m, r) in against.items())
        )
    with capsys.disabled():
        print("\n" + "\n".join(lines), flush=True)


@pytest.mark.usefixtures("one_thread")
def test_dqn_cartpole_agent_against_lean_loop(
    benchmark: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    def agent() -> int:
        model = DQN("CartPole-v1", RLV_ZOO_DQN, 0)
        model.learn(ZOO_DQN_STEPS)
        return int(model.num_updates)

    def sb3() -> None:
        _sb3_dqn(0).learn(ZOO_DQN_STEPS)  # counts no gradient steps for us

    runs = {
        "agent": agent,
        "lean": lambda: lean_dqn(ZOO_DQN_STEPS, 0, fused=False),
        "lean-fused": lambda: lean_dqn(ZOO_DQN_STEPS, 0, fused=True),
        "sb3": sb3,
    }
    _interleaved(benchmark, capsys, "lean loop: DQN CartPole-v1, zoo config", runs)


@pytest.mark.usefixtures("one_thread")
def test_ddpg_pendulum_agent_against_lean_loop(
    benchmark: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    def agent() -> int:
        model = DDPG("Pendulum-v1", RLV_ZOO_DDPG, 0)
        model.learn(ZOO_DDPG_STEPS)
        return int(model.num_updates)

    def sb3() -> None:
        _sb3_ddpg(0).learn(ZOO_DDPG_STEPS)

    runs = {
        "agent": agent,
        "lean": lambda: lean_ddpg(ZOO_DDPG_STEPS, 0, fused=False),
        "lean-fused": lambda: lean_ddpg(ZOO_DDPG_STEPS, 0, fused=True),
        "sb3": sb3,
    }
    _interleaved(benchmark, capsys, "lean loop: DDPG Pendulum-v1, zoo config", runs)
