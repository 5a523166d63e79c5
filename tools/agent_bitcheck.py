"""Whether two trees' agents train bit for bit alike: run each preset a few thousand steps, save
every network and optimiser tensor, every loss, the log (but ``time_s``), the counters, the
generators and a 5-episode evaluation, then compare two such files exactly (``torch.equal``).

    PYTHONPATH=/tmp/base python tools/agent_bitcheck.py /tmp/base.pt
    PYTHONPATH=$PWD python tools/agent_bitcheck.py /tmp/mine.pt
    python tools/agent_bitcheck.py --compare /tmp/base.pt /tmp/mine.pt

``BITCHECK_ONLY=<env id>`` runs one preset; ``BITCHECK_PERTURB=1`` moves ``tau`` by one part in a
million, a negative control that the comparison must report as a mismatch.
"""

from __future__ import annotations

import math
import os
import sys
from typing import Any

import numpy as np
import torch

RUNS: list[tuple[str, str, int, dict[str, Any]]] = [
    ("ddpg", "MountainCarContinuous-v0", 4000, {}),
    ("ddpg", "Pendulum-v1", 3000, {}),
    ("dqn", "Acrobot-v1", 6000, {}),
    ("dqn", "CartPole-v1", 6000, {"keep_best_every": 2000}),  # keep-best scores three times
]


def run(path: str) -> None:
    import rlverify
    from rlverify.agents import DDPG, DQN

    torch.set_num_threads(1)
    print("rlverify from", rlverify.__file__, file=sys.stderr)
    only = os.environ.get("BITCHECK_ONLY")
    out: dict[str, Any] = {}
    for algo, env_id, steps, extra in RUNS:
        if only and env_id != only:
            continue
        if os.environ.get("BITCHECK_PERTURB"):
            extra = {**extra, "tau": (0.005 if algo == "ddpg" else 1.0) * (1 - 1e-6)}
        cls: Any = DDPG if algo == "ddpg" else DQN
        agent = cls.from_preset(env_id, seed=3, total_timesteps=steps, **extra)
        losses: list[tuple[float, ...]] = []
        real = agent._record_losses

        def record(values: tuple[float, ...], real: Any = real, losses: Any = losses) -> None:
            losses.append(tuple(values))
            real(values)

        agent._record_losses = record
        agent.learn(steps)
        del agent._record_losses
        log = agent.episode_log.state_dict()
        out[f"{algo}:{env_id}"] = {
            "modules": agent._trained_modules.state_dict(),
            "losses": losses,
            "log": {name: column for name, column in log.items() if name != "time_s"},
            "counters": (agent.num_timesteps, agent.num_episodes, agent.num_updates),
            "keep_best": None if agent.keep_best is None else vars(agent.keep_best),
            "evaluate": agent.evaluate(5),
            "rng_torch": agent._torch_rng.get_state(),
            "rng_numpy": agent._np_rng.bit_generator.state,
        }
        print(algo, env_id, agent.num_updates, "updates", file=sys.stderr)
    torch.save(out, path)


def _differences(a: Any, b: Any, where: str, found: list[str]) -> int:
    """Append to ``found`` where ``b`` differs from ``a``; the number of tensors compared."""
    if isinstance(a, torch.Tensor):
        same = isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape
        if not (same and torch.equal(a, b)):
            found.append(where)
        return 1
    if isinstance(a, dict):
        if not isinstance(b, dict) or set(a) != set(b):
            found.append(f"{where} (keys)")
            return 0
        return sum(_differences(a[k], b[k], f"{where}.{k}", found) for k in a)
    if isinstance(a, (list, tuple)):
        if not isinstance(b, (list, tuple)) or len(a) != len(b):
            found.append(f"{where} (length)")
            return 0
        return sum(_differences(x, y, f"{where}[{i}]", found) for i, (x, y) in enumerate(zip(a, b)))
    if isinstance(a, np.ndarray):
        if not np.array_equal(a, b):
            found.append(where)
        return 0
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return 0
    if type(a) is not type(b) or a != b:
        found.append(where)
    return 0


def compare(path_a: str, path_b: str) -> bool:
    a, b = torch.load(path_a, weights_only=False), torch.load(path_b, weights_only=False)
    identical = True
    for key in a:
        if key not in b:
            continue
        found: list[str] = []
        tensors = _differences(a[key], b[key], key, found)
        verdict = "IDENTICAL" if not found else f"DIFFER at {len(found)} places: {found[:5]}"
        print(f"{key}: {tensors} tensors, {len(a[key]['losses'])} updates' losses, "
              f"evaluation {a[key]['evaluate']} vs {b[key]['evaluate']}: {verdict}")  # fmt: skip
        identical = identical and not found
    print("ALL IDENTICAL" if identical else "MISMATCH")
    return identical


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        sys.exit(0 if compare(sys.argv[2], sys.argv[3]) else 1)
    run(sys.argv[1])
