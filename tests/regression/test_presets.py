"""Every preset reaches its DESIGN.md threshold on each named seed (``nox -s regression``).

Each run trains the preset for its full length, single-threaded, then scores the final policy by the
mean return of 20 deterministic evaluation episodes. Nothing looks at an evaluation while training.
Designed for ``pytest -m regression tests/regression -n 2``: the longest runs come first so two
workers finish together.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("gymnasium")

import torch

from rlverify.agents import DDPG, DQN
from rlverify.agents.presets import THRESHOLDS

pytestmark = pytest.mark.regression

SEEDS = (0, 1, 2)
EVAL_EPISODES = 20
EVAL_SEED = 10_000
# Longest first, for xdist's load balancing.
PRESETS = [
    ("ddpg", "MountainCarContinuous-v0"),
    ("dqn", "CartPole-v1"),
    ("dqn", "Acrobot-v1"),
    ("ddpg", "Pendulum-v1"),
]


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize(("algo", "env_id"), PRESETS)
def test_preset_reaches_its_threshold(algo: str, env_id: str, seed: int) -> None:
    torch.set_num_threads(1)
    cls = DQN if algo == "dqn" else DDPG
    agent = cls.from_preset(env_id, seed=seed)
    started = time.perf_counter()
    agent.learn(agent.config.total_timesteps)
    seconds = time.perf_counter() - started
    mean, std = agent.evaluate(EVAL_EPISODES, seed=EVAL_SEED)
    threshold = THRESHOLDS[(algo, env_id)]
    record = {"algo": algo, "env_id": env_id, "seed": seed, "eval_mean_return": mean,
              "eval_std_return": std, "train_seconds": round(seconds, 1), "threshold": threshold}  # fmt: skip
    log = os.environ.get("RLVERIFY_REGRESSION_LOG")
    if log:
        with Path(log).open("a") as handle:
            handle.write(json.dumps(record) + "\n")
    assert mean >= threshold, (
        f"{algo.upper()} {env_id} seed {seed}: mean return {mean:.1f} ± {std:.1f} over "
        f"{EVAL_EPISODES} episodes after {agent.num_timesteps} steps ({seconds:.0f} s), "
        f"below the threshold {threshold}"
    )
