"""What a sweep runs: the seed list (``--seeds 0-9``, ``0,3,7``), the (algo, env) pairs, the folders."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rlverify.agents.base import MAX_SEED
from rlverify.agents.commands import default_out
from rlverify.agents.presets import THRESHOLDS
from rlverify.errors import ConfigError

PRESETS = "presets"
"""``rlverify sweep presets``: the four tuned presets, each with its own algorithm."""

PRESET_ORDER = (
    ("ddpg", "MountainCarContinuous-v0"),
    ("dqn", "CartPole-v1"),
    ("dqn", "Acrobot-v1"),
    ("ddpg", "Pendulum-v1"),
)
"""The presets' trials in the order Tune starts them: the longest first, so the last to finish
are short and the cores stay busy to the end."""

SWEEP_FILE = "sweep.json"
"""``DIR/sweep.json``: the plan and the engine (Ray version, address, nodes) of a sweep."""

TRIAL_FILE = "trial.json"
"""``DIR/runs/<run>/trial.json``: where the trial ran (node) and how often it was started."""


MAX_TRIALS = 100_000
"""The most seeds one ``--seeds`` may name (a range of billions would not fit in memory)."""


def _short(spec: str) -> str:
    """``spec`` quoted, cut to its first 40 characters where longer (a message stays one line)."""
    return repr(spec) if len(spec) <= 40 else f"{spec[:40]!r}... ({len(spec)} characters)"


def parse_seeds(spec: str) -> list[int]:
    """``"0-9"`` → 0..9, ``"0,3,7"`` → [0, 3, 7], ``"0-2,10"`` → [0, 1, 2, 10]; no repeats.

    Raises:
        ConfigError: anything else, naming ``--seeds`` and the value.
    """
    seeds: list[int] = []
    for part in spec.split(","):
        match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if match is None:
            raise ConfigError(
                f"--seeds takes seeds like 0-9 or 0,3,7 (non-negative integers), got {spec!r}"
            )
        digits = max(len(match.group(1)), len(match.group(2) or ""))
        if digits > 100:  # said by its length: int() refuses more than 4300 digits itself
            raise ConfigError(
                f"--seeds: a seed must be at most 2**32 - 1 = {MAX_SEED} (torch keeps 32 bits of a "
                f"seed), got a {digits}-digit number in {_short(spec)}"
            )
        first = int(match.group(1))
        last = int(match.group(2)) if match.group(2) is not None else first
        if last < first:
            raise ConfigError(f"--seeds range {part.strip()!r} runs backwards in {spec!r}")
        if last > MAX_SEED:
            raise ConfigError(
                f"--seeds: a seed must be at most 2**32 - 1 = {MAX_SEED} (torch keeps 32 bits of a "
                f"seed), got {last} in {spec!r}"
            )
        if len(seeds) + last - first + 1 > MAX_TRIALS:
            raise ConfigError(f"--seeds names more than {MAX_TRIALS} seeds in {spec!r}")
        seeds.extend(range(first, last + 1))
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds names a seed twice in {spec!r}")
    return seeds


@dataclass(frozen=True)
class Trial:
    """One run of a sweep: ``rlverify train ALGO ENV_ID --seed SEED`` into its run folder."""

    algo: str
    env_id: str
    seed: int

    @property
    def name(self) -> str:
        """``<algo>-<env>-seed<k>``, the run folder's name."""
        return default_out(self.algo, self.env_id, self.seed).name


@dataclass(frozen=True)
class Plan:
    """The trials of a sweep and the settings every one of them shares."""

    pairs: tuple[tuple[str, str], ...]
    seeds: tuple[int, ...]
    steps: int | None = None
    eval_every: int | None = None
    overrides: tuple[str, ...] = ()
    trials: tuple[Trial, ...] = field(init=False)

    def __post_init__(self) -> None:
        if not self.pairs:
            raise ConfigError("a sweep needs at least one environment")
        if not self.seeds:
            raise ConfigError("a sweep needs at least one seed")
        trials = tuple(Trial(a, e, s) for a, e in self.pairs for s in self.seeds)
        object.__setattr__(self, "trials", trials)

    def to_dict(self) -> dict[str, Any]:
        return {
            "pairs": [list(pair) for pair in self.pairs],
            "seeds": list(self.seeds),
            "steps": self.steps,
            "eval_every": self.eval_every,
            "overrides": list(self.overrides),
        }

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Plan:
        """The plan :meth:`to_dict` wrote.

        Raises:
            KeyError: a key is missing.
            TypeError: a value is not of the type :meth:`to_dict` writes (named in the message).
        """
        pairs, seeds, overrides = values["pairs"], values["seeds"], values["overrides"]
        steps, eval_every = values["steps"], values["eval_every"]
        if not isinstance(pairs, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p)
            for p in pairs
        ):
            raise TypeError("plan.pairs must be a list of [algo, env_id] strings")
        if not isinstance(seeds, list) or not all(_is_count(x) for x in seeds):
            raise TypeError("plan.seeds must be a list of non-negative integers")
        for name, value in (("steps", steps), ("eval_every", eval_every)):
            if value is not None and not _is_count(value):
                raise TypeError(f"plan.{name} must be a non-negative integer or null")
        if not isinstance(overrides, list) or not all(isinstance(x, str) for x in overrides):
            raise TypeError("plan.overrides must be a list of FIELD=VALUE strings")
        return cls(
            pairs=tuple((a, e) for a, e in pairs),
            seeds=tuple(seeds),
            steps=steps,
            eval_every=eval_every,
            overrides=tuple(overrides),
        )


def _is_count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def pairs_for(algo: str, env_ids: list[str]) -> tuple[tuple[str, str], ...]:
    """The (algo, env) pairs of ``rlverify sweep ALGO ENV_ID ...`` (``presets``: all four)."""
    algo = algo.lower()
    if algo == PRESETS:
        if env_ids:
            raise ConfigError(
                f"'rlverify sweep presets' runs the four presets and takes no ENV_ID, got {env_ids}"
            )
        assert set(PRESET_ORDER) == set(THRESHOLDS)
        return PRESET_ORDER
    if algo not in ("dqn", "ddpg", "sac"):
        raise ConfigError(f"algo must be one of dqn, ddpg, sac, presets; got {algo!r}")
    if not env_ids:
        raise ConfigError(f"'rlverify sweep {algo}' needs at least one ENV_ID")
    if len(set(env_ids)) != len(env_ids):
        raise ConfigError(f"an ENV_ID is named twice: {env_ids}")
    return tuple((algo, env_id) for env_id in env_ids)


def run_folder(out: Path, trial: Trial) -> Path:
    """``DIR/runs/<algo>-<env>-seed<k>``: the folder ``rlverify train --out`` writes for it."""
    return out / "runs" / trial.name
