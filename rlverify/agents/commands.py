"""``rlverify train``, ``presets`` and ``evaluate``: train a preset to a directory, evaluate it later.

A run directory holds ``checkpoint.pt`` (complete, resumable), ``metrics.csv`` (one row per
episode), ``evaluations.csv`` (the greedy evaluations, ``--eval-every``), ``learning_curve.png`` and
``summary.json``. Ctrl-C, SIGTERM or SIGHUP (a closed terminal) saves the checkpoint and prints
how to resume (a shell command, quoted); ``--resume`` continues the run, ending exactly as if it had
never stopped.
"""

from __future__ import annotations

import json
import shlex
import signal
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType
from typing import Any

import torch

from rlverify._version import __version__
from rlverify.agents import _signals, checkpoint
from rlverify.agents._env import make_env
from rlverify.agents.base import OffPolicyAgent, check_seed, check_steps
from rlverify.agents.config import AgentConfig, config_to_dict
from rlverify.agents.ddpg import DDPG
from rlverify.agents.dqn import DQN
from rlverify.agents.keep_best import KEEP_BEST_SEED
from rlverify.agents.outputs import (
    CHECKPOINT,
    CURVE,
    EVALUATION_COLUMNS,
    EVALUATIONS,
    METRICS,
    SUMMARY,
    read_evaluations,
    time_to_threshold,
    write_curve,
    write_evaluations,
    write_metrics,
)
from rlverify.agents.overrides import (
    apply_overrides,
    check_matches,
    field_docs,
    field_type,
    parse_overrides,
)
from rlverify.agents.presets import SAC_THRESHOLDS, THRESHOLDS
from rlverify.agents.presets import threshold as threshold_of
from rlverify.agents.runfolder import (
    RunFolder,
    checkpoint_bytes,
    not_a_file,
    say,
    signal_name,
    write_text,
)
from rlverify.agents.sac import SAC
from rlverify.errors import CheckpointError, ConfigError, TrainingDiverged

__all__ = [
    "CHECKPOINT",
    "CHECKPOINT_EVERY",
    "CURVE",
    "EVALUATIONS",
    "EVALUATION_COLUMNS",
    "METRICS",
    "SUMMARY",
    "default_out",
    "evaluate_command",
    "load_agent",
    "presets_command",
    "read_evaluations",
    "time_to_threshold",
    "train_command",
    "write_curve",
    "write_metrics",
]  # fmt: skip

EVAL_EPISODES = 20
EVAL_SEED = 10_000
CHECKPOINT_EVERY = 10_000
"""Environment steps between two periodic checkpoints (the last good one survives a divergence)."""

Agent = DQN | DDPG | SAC
_AGENTS: dict[str, type[Agent]] = {"dqn": DQN, "ddpg": DDPG, "sac": SAC}


def _agent_class(algo: str) -> type[Agent]:
    cls = _AGENTS.get(algo.lower() if isinstance(algo, str) else "")
    if cls is None:
        raise ConfigError(f"algo must be one of dqn, ddpg, sac; got {algo!r}")
    return cls


def _short(value: object) -> str:
    text = value if isinstance(value, str) and value.isprintable() else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def default_out(algo: str, env_id: str, seed: int) -> Path:
    """``runs/<algo>-<env id>-seed<seed>``, relative to the working directory."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in env_id)
    return Path("runs") / f"{algo}-{safe}-seed{seed}"


class _StopOnSignal:
    """Turn SIGINT, SIGTERM and SIGHUP into a stop request between two steps, then restore the
    handlers.

    A second signal before the run has stopped raises KeyboardInterrupt at once (an env step that
    never returns): learn takes the unfinished step back, and the run is saved at the one before.
    """

    def __init__(self, agent: OffPolicyAgent[Any]) -> None:
        self.agent = agent
        self.received: int | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        del frame
        if self.received is not None:
            raise KeyboardInterrupt
        self.received = signum
        self.agent.request_stop()

    def __enter__(self) -> _StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for signum in _signals.SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def _differences(config: AgentConfig, preset: AgentConfig) -> dict[str, Any]:
    """The fields where ``config`` differs from ``preset`` (the ``--set`` overrides), JSON-able."""
    mine, theirs = config_to_dict(config), config_to_dict(preset)
    return {name: value for name, value in mine.items() if theirs[name] != value}


def train_command(
    algo: str,
    env_id: str,
    *,
    seed: int,
    steps: int | None,
    out: str | None,
    resume: bool,
    progress: bool,
    overrides: Sequence[str] = (),
    eval_every: int | None = None,
    checkpoint_every: int | None = None,
    on_checkpoint: Callable[[OffPolicyAgent[Any], Path], None] | None = None,
) -> int:
    """Train ``algo`` on ``env_id`` and write the run directory; returns the exit code.

    ``overrides`` are ``FIELD=VALUE`` strings applied to the preset (:mod:`rlverify.agents.overrides`);
    with ``resume`` they must agree with the checkpoint's config. ``eval_every`` adds a greedy
    evaluation every that many steps to ``evaluations.csv`` (its time is not training time); the
    final evaluation is always its last row. ``on_checkpoint`` is called after every save with the
    agent and the run directory; ``checkpoint_every`` defaults to :data:`CHECKPOINT_EVERY` (``rlverify sweep`` reports the checkpoint to Ray Tune there).

    Exit codes: 0 done; 130, 143 or 129 stopped by SIGINT, SIGTERM or SIGHUP with a checkpoint
    saved. User errors raise :class:`~rlverify.errors.RlverifyError` subclasses, which the CLI
    prints as one line.
    """
    cls = _agent_class(algo)
    algo = cls.algo
    seed = check_seed(seed)
    if steps is not None:
        steps = check_steps("--steps", steps)
    if eval_every is not None:
        eval_every = check_steps("--eval-every", eval_every)
    every = check_steps(
        "checkpoint_every", CHECKPOINT_EVERY if checkpoint_every is None else checkpoint_every
    )
    directory = Path(out) if out is not None else default_out(algo, env_id, seed)
    # Small networks gain nothing from more threads, and a fixed count keeps runs bit-for-bit equal.
    torch.set_num_threads(1)
    fresh: Agent | None = None
    if resume:
        _check_resumable(directory)
    if not resume:  # bad overrides or env ids are refused before the folder is made
        _, values = apply_overrides(cls.default_config(env_id), overrides)
        fresh = cls.from_preset(env_id, seed=seed, **values)
    # The folder is this run's alone until it returns: made, checked, locked and cleaned first.
    with RunFolder(directory) as folder:
        return _train_in(
            folder, cls, env_id, seed, steps, fresh, progress, overrides, eval_every, every,
            on_checkpoint,
        )  # fmt: skip


def _check_resumable(directory: Path) -> None:
    """Refuse ``--resume`` in one line unless ``directory`` holds a checkpoint file: a directory,
    a pipe, a device or a dangling link at its name is named as what it is (reading a pipe or
    ``/dev/zero`` would never end)."""
    path = directory / CHECKPOINT
    kind = not_a_file(path)
    if kind == "nothing":
        raise CheckpointError(f"nothing to resume: no {CHECKPOINT} in {str(directory)!r}")
    if kind is not None:
        raise CheckpointError(
            f"{str(path)!r} is {kind}, not a checkpoint file; nothing to resume from it"
        )


def _train_in(
    folder: RunFolder,
    cls: type[Agent],
    env_id: str,
    seed: int,
    steps: int | None,
    fresh: Agent | None,
    progress: bool,
    overrides: Sequence[str],
    eval_every: int | None,
    every: int,
    on_checkpoint: Callable[[OffPolicyAgent[Any], Path], None] | None,
) -> int:
    """:func:`train_command` in the run folder it holds; ``fresh`` is the new agent, or ``None``
    to resume the folder's run."""
    algo = cls.algo
    directory = folder.path
    path = directory / CHECKPOINT
    agent: Agent
    evaluations: list[dict[str, float]] = []
    if fresh is None:
        _check_resumable(directory)
        document = checkpoint.read(path, algo=algo)
        # Compared before anything is built from the file: the env is the one named here.
        saved_env, saved_seed = document.get("env_id"), document.get("seed")
        if saved_env != env_id or saved_seed != seed:
            raise ConfigError(
                f"{str(path)!r} is a run of {_short(saved_env)} with seed {_short(saved_seed)}, "
                f"not {env_id} with seed {seed}"
            )
        agent = cls.restore(document, make_env(env_id), str(path))
        check_matches(agent.config, parse_overrides(cls.config_class, overrides), str(path))
        total = steps if steps is not None else agent.schedule_total
        if total < agent.num_timesteps:
            raise ConfigError(
                f"--steps {total} is fewer than the {agent.num_timesteps} steps already trained"
            )
        # Evaluations after the checkpoint are taken again, with the same outcome.
        evaluations = [
            row
            for row in read_evaluations(directory / EVALUATIONS)
            if row["step"] <= agent.num_timesteps
        ]
    else:
        if path.exists():
            raise ConfigError(
                f"{str(directory)!r} already holds a run; pass --resume to continue it "
                f"or choose another --out"
            )
        agent = fresh
        total = steps if steps is not None else agent.config.total_timesteps
    # The checkpoint is written to a temporary file beside the last one: room for two.
    folder.check_space(2 * checkpoint_bytes(agent), "its checkpoints")
    write_evaluations(directory / EVALUATIONS, evaluations)

    last_saved = agent.num_timesteps if fresh is None else None
    stopper = _StopOnSignal(agent)

    said: list[object] = []

    def held(signum: int) -> None:
        """A signal during a save: said once a save, and it stops the run once the save is done."""
        if stopper.received is None:
            stopper.received = signum
        agent.request_stop()
        if agent.num_timesteps not in said:
            said.append(agent.num_timesteps)
            say(f"rlverify train: {signal_name(signum)} during a save; finishing it first")

    def save() -> None:
        nonlocal last_saved
        with folder.uninterrupted(held):
            agent.save(path)
        last_saved = agent.num_timesteps
        if on_checkpoint is not None:
            on_checkpoint(agent, directory)

    def evaluate_now() -> tuple[float, float]:
        with agent.paused_clock():
            mean, std = agent.evaluate(EVAL_EPISODES, EVAL_SEED)
        evaluations.append(
            {
                "step": float(agent.num_timesteps),
                "train_seconds": agent.elapsed_seconds(),
                "train_cpu_seconds": agent.elapsed_cpu_seconds(),
                "mean_return": mean,
                "std_return": std,
            }
        )
        write_evaluations(directory / EVALUATIONS, evaluations)
        return mean, std

    def periodic(current: OffPolicyAgent[Any]) -> None:
        if current.num_timesteps >= total:
            return
        if eval_every is not None and current.num_timesteps % eval_every == 0:
            evaluate_now()
        if current.num_timesteps % every == 0:
            save()

    try:
        with stopper:
            print(
                f"training {algo.upper()} on {env_id} (seed {seed}) to step {total} in {directory}",
                flush=True,
            )
            agent.learn(total, progress_bar=progress, callback=periodic)
    except KeyboardInterrupt:
        pass  # a second signal: learn took the unfinished step back; saved below
    except TrainingDiverged as error:
        write_metrics(agent, directory / METRICS)
        kept = (
            f"the checkpoint of step {last_saved} in {str(directory)!r} is kept"
            if last_saved is not None
            else "no checkpoint had been written yet"
        )
        raise TrainingDiverged(f"{error}; {kept}") from None

    if stopper.received is not None and agent.num_timesteps < total:
        with folder.uninterrupted(held):
            agent.save(path)
            write_metrics(agent, directory / METRICS)
        name = signal_name(stopper.received)
        resume_with = shlex.join(
            ["rlverify", "train", algo, env_id, "--seed", str(seed), "--out", str(directory),
             "--resume"]
        )  # fmt: skip
        say(
            f"rlverify train: {name} at step {agent.num_timesteps} of {total}; checkpoint saved; "
            f"resume with: {resume_with}"
        )
        return 128 + stopper.received

    with folder.uninterrupted(held):
        agent.save(path)
        write_metrics(agent, directory / METRICS)
    threshold = threshold_of(algo, env_id)
    mean: float | None = None
    std: float | None = None
    stopped: str | None = None
    if stopper.received is not None:  # a signal during the last save: no evaluation after it
        stopped = f"{signal_name(stopper.received)} at the end of the run"
    else:
        try:
            write_curve(agent, directory / CURVE, threshold)
            mean, std = evaluate_now()
        except KeyboardInterrupt:
            stopped = "interrupted during the final evaluation"
    # Without evaluations during the run, the last one says whether the run ended at its
    # threshold, not when it got there.
    reached_steps, reached_seconds, reached_cpu = time_to_threshold(
        evaluations if eval_every is not None else [], threshold
    )
    summary: dict[str, Any] = {
        "algo": algo,
        "env_id": env_id,
        "seed": seed,
        "total_timesteps": agent.num_timesteps,
        "eval_mean_return": mean,
        "eval_std_return": std,
        "eval_episodes": EVAL_EPISODES,
        "eval_seed": EVAL_SEED,
        "eval_every": eval_every,
        "eval_interrupted": stopped is not None,
        "train_seconds": agent.elapsed_seconds(),
        "train_cpu_seconds": agent.elapsed_cpu_seconds(),
        "episodes": agent.num_episodes,
        "gradient_steps": agent.num_updates,
        "threshold": threshold,
        "reached_threshold": None if threshold is None or mean is None else mean >= threshold,
        "time_to_threshold_steps": reached_steps,
        "time_to_threshold_seconds": reached_seconds,
        "time_to_threshold_cpu_seconds": reached_cpu,
        "keep_best": None
        if agent.keep_best is None
        else {
            "step": agent.keep_best.step,
            "mean_return": agent.keep_best.mean_return,
            "episodes": agent.config.keep_best_episodes,
            "seed": KEEP_BEST_SEED,
        },
        "overrides": _differences(agent.config, cls.default_config(env_id)),
        "config": config_to_dict(agent.config),
        "rlverify_version": __version__,
    }
    if stopped is not None or mean is None or std is None:
        # The run is trained and saved; only its evaluation is missing (null in summary.json).
        with folder.uninterrupted(held):
            write_text(directory / SUMMARY, json.dumps(summary, indent=2) + "\n")
        say(
            f"rlverify train: {stopped}; the checkpoint of step {agent.num_timesteps} is saved; "
            f"summary.json is written without the evaluation; evaluate with: "
            f"{shlex.join(['rlverify', 'evaluate', str(directory)])}"
        )
        return 128 + (stopper.received or signal.SIGINT)
    with folder.uninterrupted(held):
        write_text(directory / SUMMARY, json.dumps(summary, indent=2) + "\n")
    if on_checkpoint is not None:
        on_checkpoint(agent, directory)
    print(
        f"{algo.upper()} {env_id} seed {seed}: {agent.num_timesteps} steps in "
        f"{agent.elapsed_seconds():.1f} s; evaluation over {EVAL_EPISODES} episodes: "
        f"{mean:.2f} ± {std:.2f}; wrote {directory}"
    )
    if agent.keep_best is not None:
        print(
            f"  (keep_best_every={agent.config.keep_best_every}: the networks of step "
            f"{agent.keep_best.step}, which scored {agent.keep_best.mean_return:.2f} over "
            f"{agent.config.keep_best_episodes} episodes from reset seed {KEEP_BEST_SEED})"
        )
    return 0


def load_agent(path: str | Path) -> Agent:
    """Load a checkpoint file, or the ``checkpoint.pt`` in a run directory, whichever algorithm."""
    source = Path(path)
    if not source.exists():
        raise CheckpointError(
            f"{str(source)!r} does not exist (expected a run folder or a checkpoint file)"
        )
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


def presets_command(algo: str | None, env_id: str | None) -> int:
    """Print the presets (no arguments), or one config's fields with values and one-line docs."""
    if algo is None:
        print(f"{'algo':<6} {'environment':<26} {'threshold':>9} {'steps':>8}")
        for (name, env), value in {**THRESHOLDS, **SAC_THRESHOLDS}.items():
            config = _agent_class(name).default_config(env)
            print(f"{name:<6} {env:<26} {value:>9g} {config.total_timesteps:>8}")
        print("fields of one: rlverify presets ALGO ENV_ID; change one: --set FIELD=VALUE")
        return 0
    cls = _agent_class(algo)
    config = cls.default_config(env_id)
    preset_threshold = None if env_id is None else threshold_of(cls.algo, env_id)
    if env_id is not None and preset_threshold is not None:
        title = f"{cls.algo.upper()} preset for {env_id} (threshold {preset_threshold:g})"
    else:
        named = ", ".join(env for name, env in {**THRESHOLDS, **SAC_THRESHOLDS} if name == cls.algo)
        where = f"no preset for {env_id}; " if env_id is not None else ""
        title = f"{cls.algo.upper()} defaults ({where}presets: {named})"
    print(f"{title}; change a field with --set FIELD=VALUE")
    docs = field_docs(cls.config_class)
    rows = [
        (name, field_type(cls.config_class, name), _show(value), docs.get(name, ""))
        for name, value in config_to_dict(config).items()
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    for row in rows:
        print("  ".join(cell.ljust(width) for cell, width in zip(row, widths)) + "  " + row[3])
    return 0


def _show(value: object) -> str:
    if isinstance(value, list):
        return ",".join(str(v) for v in value)
    return str(value)
