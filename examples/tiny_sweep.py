"""A tiny multi-seed run: DQN on CartPole-v1 on a few seeds, each evaluated, with an IQM.

One seed says little about the next, so results are reported over seeds: here the per-seed final
evaluation (mean return of greedy episodes) and the interquartile mean (IQM, the mean of the
middle half of the runs, as ``scipy.stats.trim_mean(x, 0.25)``), which one lucky or unlucky seed
moves less than the mean.

The runs are short and the settings shrunk from the preset so that it finishes in seconds: the
numbers show the mechanics, not what DQN reaches. For real sweeps, with parallel runs on Ray,
bootstrap intervals, success rates and run folders, use the sweep command
(``pip install -e ".[sweep]"``)::

    rlverify sweep dqn CartPole-v1 --seeds 0-9 --eval-every 2500 --out sweeps/cartpole

Run this one (after ``pip install -e ".[train]"``)::

    python examples/tiny_sweep.py                      # seeds 0-3, 1,500 steps each
    python examples/tiny_sweep.py --steps 300 --episodes 3

Look at the spread of the per-seed returns, and at the IQM line at the end.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from rlverify.agents import DQN


def interquartile_mean(values: list[float]) -> float:
    """The mean after cutting a quarter of the runs (rounded down) from each end."""
    ordered = np.sort(np.asarray(values, dtype=np.float64))
    cut = len(ordered) // 4
    return float(ordered[cut : len(ordered) - cut].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_500, help="environment steps per seed")
    parser.add_argument("--seeds", type=int, default=4, help="run seeds 0 .. N-1")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes per seed")
    args = parser.parse_args()

    torch.set_num_threads(1)  # small networks: one thread is much faster on a shared CPU
    finals = []
    for seed in range(args.seeds):
        # The CartPole-v1 preset, shortened: it starts learning early, on small batches, and
        # skips the preset's keep-best scoring, which needs a longer run.
        agent = DQN.from_preset(
            "CartPole-v1",
            seed=seed,
            total_timesteps=args.steps,
            learning_starts=100,
            batch_size=64,
            buffer_size=args.steps,
            hidden_sizes=(64, 64),
            keep_best_every=None,
        )
        agent.learn(args.steps)
        mean, std = agent.evaluate(n_episodes=args.episodes)
        finals.append(mean)
        print(
            f"seed {seed}: final evaluation {mean:6.1f} ± {std:5.1f} over {args.episodes} episodes"
        )

    print(f"IQM over {len(finals)} seeds: {interquartile_mean(finals):.1f}")
    print(f"mean {np.mean(finals):.1f}, min {min(finals):.1f}, max {max(finals):.1f}")


if __name__ == "__main__":
    main()
