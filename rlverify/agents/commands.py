"""``rlverify train`` and ``rlverify evaluate``: train a preset to a directory, evaluate it later.

A run directory holds ``checkpoint.pt`` (complete, resumable), ``metrics.csv`` (one row per
episode), ``learning_curve.png`` and ``summary.json``. Ctrl-C or SIGTERM saves the checkpoint and
prints how to resume; ``--resume`` continues the run, ending exactly as if it had never stopped.
"""

from __future__ import annotations

import csv
import json
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

import torch

from rlverify._version import __version__
from rlverify.agents import checkpoint
from rlverify.agents.base import OffPolicyAgent, check_seed, check_steps
from rlverify.agents.config import config_to_dict
from rlverify.agents.ddpg import DDPG
from rlverify.agents.dqn import DQN
from rlverify.agents.presets import THRESHOLDS
from rlverify.errors import CheckpointError, ConfigError, TrainingDiverged

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.csv"
CURVE = "learning_curve.png"
SUMMARY = "summary.json"
EVAL_EPISODES = 20
EVAL_SEED = 10_000
CHECKPOINT_EVERY = 10_000
"""Environment steps between two periodic checkpoints (the last good one survives a divergence)."""

_AGENTS: dict[str, type[DQN] | type[DDPG]] = {"dqn": DQN, "ddpg": DDPG}


def _agent_class(algo: str) -> type[DQN] | type[DDPG]:
    cls = _AGENTS.get(algo.lower() if isinstance(algo, str) else "")
    if cls is None:
        raise ConfigError(f"algo must be one of dqn, ddpg; got {algo!r}")
    return cls


def default_out(algo: str, env_id: str, seed: int) -> Path:
    """``runs/<algo>-<env id>-seed<seed>``, relative to the working directory."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in env_id)
    return Path("runs") / f"{algo}-{safe}-seed{seed}"


class _StopOnSignal:
    """Turn SIGINT and SIGTERM into a stop request between two steps, then restore the handlers."""

    def __init__(self, agent: OffPolicyAgent[Any]) -> None:
        self.agent = agent
        self.received: int | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        del frame
        self.received = signum
        self.agent.request_stop()

    def __enter__(self) -> _StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def write_metrics(agent: OffPolicyAgent[Any], path: Path) -> None:
    """One row per finished episode; floats written with ``repr`` so the file is exact."""
    columns = list(agent.episode_log)
    rows = zip(*(agent.episode_log[name] for name in columns), strict=True)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([repr(v) for v in row])


def write_curve(agent: OffPolicyAgent[Any], path: Path, threshold: float | None) -> None:
    """Episode returns against environment steps, with a 10-episode moving mean."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - the train extra installs it
        raise ConfigError(
            "learning_curve.png needs matplotlib: pip install 'rlverify[train]'"
        ) from None
    steps = agent.episode_log["step"]
    returns = agent.episode_log["return"]
    window = 10
    smooth = [
        sum(returns[max(0, i - window + 1) : i + 1]) / (i + 1 - max(0, i - window + 1))
        for i in range(len(returns))
    ]
    figure, axes = plt.subplots(figsize=(7, 4), dpi=100)
    axes.plot(steps, returns, color="0.7", linewidth=0.8, label="episode return")
    axes.plot(steps, smooth, color="C0", linewidth=1.6, label=f"mean of last {window}")
    if threshold is not None:
        axes.axhline(threshold, color="C3", linestyle="--", linewidth=1, label="threshold")
    axes.set_xlabel("environment step")
    axes.set_ylabel("return")
    axes.set_title(f"{agent.algo.upper()} on {agent.env_id} (seed {agent.seed})")
    axes.legend(loc="best", fontsize="small")
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


def train_command(
    algo: str,
    env_id: str,
    *,
    seed: int,
    steps: int | None,
    out: str | None,
    resume: bool,
    progress: bool,
) -> int:
    """Train ``algo`` on ``env_id`` and write the run directory; returns the exit code.

    Exit codes: 0 done; 130 or 143 stopped by SIGINT or SIGTERM with a checkpoint saved. User errors
    raise :class:`~rlverify.errors.RlverifyError` subclasses, which the CLI prints as one line.
    """
    cls = _agent_class(algo)
    algo = cls.algo
    seed = check_seed(seed)
    if steps is not None:
        steps = check_steps("--steps", steps)
    directory = Path(out) if out is not None else default_out(algo, env_id, seed)
    path = directory / CHECKPOINT
    # Small networks gain nothing from more threads, and a fixed count keeps runs bit-for-bit equal.
    torch.set_num_threads(1)

    agent: DQN | DDPG
    if resume:
        if not path.is_file():
            raise CheckpointError(f"nothing to resume: no {CHECKPOINT} in {str(directory)!r}")
        agent = cls.load(path)
        if agent.env_id != env_id or agent.seed != seed:
            raise ConfigError(
                f"{str(path)!r} is a run of {agent.env_id} with seed {agent.seed}, "
                f"not {env_id} with seed {seed}"
            )
        total = steps if steps is not None else agent.schedule_total
        if total < agent.num_timesteps:
            raise ConfigError(
                f"--steps {total} is fewer than the {agent.num_timesteps} steps already trained"
            )
    else:
        if path.exists():
            raise ConfigError(
                f"{str(directory)!r} already holds a run; pass --resume to continue it "
                f"or choose another --out"
            )
        agent = cls.from_preset(env_id, seed=seed)
        total = steps if steps is not None else agent.config.total_timesteps
    directory.mkdir(parents=True, exist_ok=True)

    last_saved = agent.num_timesteps if resume else None

    def periodic(current: OffPolicyAgent[Any]) -> None:
        nonlocal last_saved
        if current.num_timesteps % CHECKPOINT_EVERY == 0 and current.num_timesteps < total:
            current.save(path)
            last_saved = current.num_timesteps

    print(
        f"training {algo.upper()} on {env_id} (seed {seed}) to step {total} in {directory}",
        flush=True,
    )
    try:
        with _StopOnSignal(agent) as stopper:
            agent.learn(total, progress_bar=progress, callback=periodic)
    except TrainingDiverged as error:
        write_metrics(agent, directory / METRICS)
        kept = (
            f"the checkpoint of step {last_saved} in {str(directory)!r} is kept"
            if last_saved is not None
            else "no checkpoint had been written yet"
        )
        raise TrainingDiverged(f"{error}; {kept}") from None

    if stopper.received is not None and agent.num_timesteps < total:
        agent.save(path)
        write_metrics(agent, directory / METRICS)
        name = signal.Signals(stopper.received).name
        print(
            f"rlverify train: {name} at step {agent.num_timesteps} of {total}; checkpoint saved; "
            f"resume with: rlverify train {algo} {env_id} --seed {seed} --out {directory} --resume",
            file=sys.stderr,
            flush=True,
        )
        return 128 + stopper.received

    agent.save(path)
    write_metrics(agent, directory / METRICS)
    threshold = THRESHOLDS.get((algo, env_id))
    write_curve(agent, directory / CURVE, threshold)
    mean, std = agent.evaluate(EVAL_EPISODES, EVAL_SEED)
    summary: dict[str, Any] = {
        "algo": algo,
        "env_id": env_id,
        "seed": seed,
        "total_timesteps": agent.num_timesteps,
        "eval_mean_return": mean,
        "eval_std_return": std,
        "eval_episodes": EVAL_EPISODES,
        "eval_seed": EVAL_SEED,
        "train_seconds": agent.elapsed_seconds(),
        "episodes": agent.num_episodes,
        "gradient_steps": agent.num_updates,
        "threshold": threshold,
        "reached_threshold": None if threshold is None else mean >= threshold,
        "config": config_to_dict(agent.config),
        "rlverify_version": __version__,
    }
    (directory / SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")
    print(
        f"{algo.upper()} {env_id} seed {seed}: {agent.num_timesteps} steps in "
        f"{agent.elapsed_seconds():.1f} s; evaluation over {EVAL_EPISODES} episodes: "
        f"{mean:.2f} ± {std:.2f}; wrote {directory}"
    )
    return 0


def load_agent(path: str | Path) -> DQN | DDPG:
    """Load a checkpoint file, or the ``checkpoint.pt`` in a run directory, whichever algorithm."""
    source = Path(path)
    if source.is_dir():
        source = source / CHECKPOINT
    document = checkpoint.read(source, algo=None)
    return _AGENTS[document["algo"]].restore(document, None, str(source))


def evaluate_command(directory: str, *, episodes: int, seed: int) -> int:
    """Print the mean ± std return of ``episodes`` deterministic episodes of a saved run."""
    episodes = check_steps("--episodes", episodes)
    seed = check_seed(seed)
    torch.set_num_threads(1)
    agent = load_agent(directory)
    mean, std = agent.evaluate(episodes, seed)
    print(
        f"{agent.algo.upper()} {agent.env_id} (seed {agent.seed}, {agent.num_timesteps} steps): "
        f"{mean:.2f} ± {std:.2f} over {episodes} episodes"
    )
    return 0
