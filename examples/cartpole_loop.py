"""A DQN training loop on CartPole-v1, written on the verified functions of ``rlverify.torch``.

The loop is yours: the environment, the replay buffer and the network are plain Gymnasium, NumPy
and torch. rlverify supplies the equations: ``linear_schedule`` and ``epsilon_greedy`` to act,
``dqn_td_target`` and ``dqn_loss`` for the gradient step, ``soft_update`` for the target network.

This example shows how the pieces compose; it is not a tuned result. A few thousand steps move
CartPole's returns up from ~20, but the settings that solve it on every seed are the preset's
(``rlverify train dqn CartPole-v1``, 60,000 steps; ``rlverify presets dqn CartPole-v1``).

Run it (after ``pip install -e ".[train]"``)::

    python examples/cartpole_loop.py              # 5,000 steps
    python examples/cartpole_loop.py --steps 800  # a quick look

Look at the episode returns it prints: they should trend upwards once training starts.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

from rlverify.torch import dqn_loss, dqn_td_target, epsilon_greedy, linear_schedule, soft_update

GAMMA = 0.99
BATCH_SIZE = 64
LEARNING_STARTS = 500  # steps of random-ish play before the first gradient step
TAU = 0.01  # the online network's weight in each soft target update


def q_network(observation_dim: int, actions: int) -> torch.nn.Module:
    return torch.nn.Sequential(
        torch.nn.Linear(observation_dim, 64),
        torch.nn.ReLU(),
        torch.nn.Linear(64, 64),
        torch.nn.ReLU(),
        torch.nn.Linear(64, actions),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5_000, help="environment steps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    # Small networks on a CPU: torch's thread pool costs more than it saves (20x on 2 cores).
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    rng = torch.Generator().manual_seed(args.seed)  # epsilon_greedy draws from it
    sampler = np.random.default_rng(args.seed)  # draws the replay batches

    env = gym.make("CartPole-v1")
    observation_dim = env.observation_space.shape[0]  # type: ignore[index]
    actions = int(env.action_space.n)  # type: ignore[attr-defined]
    online = q_network(observation_dim, actions)
    target = q_network(observation_dim, actions)
    target.load_state_dict(online.state_dict())  # hard_update(target, online) does the same
    optimizer = torch.optim.Adam(online.parameters(), lr=1e-3)

    # A plain ring buffer; `terminated` is stored apart from `truncated`, so that an episode cut
    # by the time limit still bootstraps from its last state.
    size = args.steps
    observations = np.zeros((size, observation_dim), dtype=np.float32)
    next_observations = np.zeros_like(observations)
    taken = np.zeros(size, dtype=np.int64)
    rewards = np.zeros(size, dtype=np.float32)
    terminals = np.zeros(size, dtype=bool)

    observation, _ = env.reset(seed=args.seed)
    episode_return, episodes = 0.0, 0
    for step in range(args.steps):
        epsilon = linear_schedule(1.0, 0.05, args.steps // 2, step)
        with torch.no_grad():
            q_values = online(torch.as_tensor(observation)[None])
        action = int(epsilon_greedy(q_values, epsilon=epsilon, rng=rng)[0])

        next_observation, reward, terminated, truncated, _ = env.step(action)
        observations[step], next_observations[step] = observation, next_observation
        taken[step], rewards[step], terminals[step] = action, float(reward), terminated
        episode_return += float(reward)
        observation = next_observation
        if terminated or truncated:
            episodes += 1
            print(f"step {step + 1:6d}  episode {episodes:4d}  return {episode_return:6.1f}")
            observation, _ = env.reset()
            episode_return = 0.0

        if step < LEARNING_STARTS:
            continue
        index = torch.as_tensor(sampler.integers(0, step + 1, BATCH_SIZE))
        obs = torch.as_tensor(observations)[index]
        with torch.no_grad():
            next_q = target(torch.as_tensor(next_observations)[index])
        # y = r + γ(1 − terminated) max_a' Q(s', a'; θ⁻), computed without gradient
        y = dqn_td_target(
            torch.as_tensor(rewards)[index],
            next_q,
            torch.as_tensor(terminals)[index],
            gamma=GAMMA,
        )
        loss = dqn_loss(online(obs), torch.as_tensor(taken)[index], y)  # mean squared TD error
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        soft_update(target, online, tau=TAU)  # θ⁻ ← τθ + (1 − τ)θ⁻, in place

    env.close()
    print(f"done: {args.steps} steps, {episodes} episodes finished")


if __name__ == "__main__":
    main()
