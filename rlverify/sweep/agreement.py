"""Whether a finished run folder is the run its sweep planned: its ``summary.json``, its
``checkpoint.pt`` and the sweep's plan must agree on the algorithm, the env id, the seed, the steps
and the config (the preset with the plan's ``--set`` overrides).

``rlverify report`` leaves out, and names, every run that does not; ``rlverify sweep --resume``
refuses to start while one is there. A summary edited by hand (``total_timesteps=999999`` in a
1,500-step plan), a run of another env copied in, or a folder trained with other settings would
otherwise count as one of the sweep's seeds.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from rlverify.agents import checkpoint
from rlverify.agents.commands import CHECKPOINT, default_out
from rlverify.agents.config import DDPGConfig, DQNConfig, SACConfig, config_to_dict
from rlverify.agents.overrides import apply_overrides
from rlverify.agents.presets import ddpg_config, dqn_config, sac_config
from rlverify.agents.runfolder import not_a_file
from rlverify.errors import RlverifyError
from rlverify.sweep.plan import Plan

__all__ = ["planned", "refusal"]


def planned(document: object) -> Plan | None:
    """The plan a ``sweep.json`` holds, or ``None`` where it holds no whole one (a report of
    run folders gathered by hand checks each run against itself only)."""
    if not isinstance(document, dict):
        return None
    try:
        return Plan.from_dict(document)
    except (KeyError, TypeError, RlverifyError):
        return None


_PRESETS: dict[str, Callable[[str], DQNConfig | DDPGConfig | SACConfig]] = {
    "dqn": dqn_config,
    "ddpg": ddpg_config,
    "sac": sac_config,
}


def _preset(algo: str, env_id: str) -> DQNConfig | DDPGConfig | SACConfig:
    return _PRESETS[algo](env_id)


def _first_difference(found: dict[str, Any], expected: dict[str, Any], source: str) -> str | None:
    missing = "(missing)"
    for name in sorted(set(found) | set(expected)):
        if found.get(name, missing) != expected.get(name, missing):
            return f"{name}={found.get(name, missing)!r}, {source} {expected.get(name, missing)!r}"
    return None


def refusal(folder: Path, summary: dict[str, Any], plan: Plan | None) -> str | None:
    """Why the finished run in ``folder`` (its ``summary.json`` read as ``summary``, already
    checked for types) is not a run of ``plan``; ``None`` when it is.

    The folder's name must be the run's (``<algo>-<env>-seed<k>``); with a plan, the run must be
    one of its trials, trained for its steps with its config; a checkpoint in the folder must be
    of the same run, at the same step, with the same config.
    """
    algo, env_id, seed = summary["algo"], summary["env_id"], summary["seed"]
    if algo not in _PRESETS:
        return f"summary.json names the algorithm {algo!r}, not dqn, ddpg or sac"
    name = default_out(algo, env_id, seed).name
    if folder.name != name:
        return f"summary.json is of {algo} on {env_id} with seed {seed}, whose folder is {name!r}"
    config = summary.get("config")
    if plan is not None:
        if (algo, env_id) not in plan.pairs or seed not in plan.seeds:
            return f"the sweep's plan has no run of {algo} on {env_id} with seed {seed}"
        try:
            expected, _ = apply_overrides(_preset(algo, env_id), plan.overrides)
        except RlverifyError as error:
            return f"the plan's --set values do not apply: {error}"
        steps = plan.steps if plan.steps is not None else expected.total_timesteps
        if summary["total_timesteps"] != steps:
            return f"summary.json says {summary['total_timesteps']} steps, the plan {steps}"
        if config is not None:
            if not isinstance(config, dict):
                return "summary.json's config is not an object"
            difference = _first_difference(config, config_to_dict(expected), "the plan gives")
            if difference is not None:
                return f"summary.json's config has {difference}"
    kind = not_a_file(folder / CHECKPOINT)
    if kind not in (None, "nothing"):  # never opened: a pipe would block, /dev/zero never end
        return f"checkpoint.pt is {kind}, not a checkpoint file"
    if kind is None:
        try:
            document = checkpoint.read(folder / CHECKPOINT, algo=algo)
        except RlverifyError as error:
            return str(error)
        saved = (document.get("env_id"), document.get("seed"))
        if saved != (env_id, seed):
            return f"checkpoint.pt is of {saved[0]!r} with seed {saved[1]!r}"
        counters = document.get("counters")
        trained = counters.get("num_timesteps") if isinstance(counters, dict) else None
        if trained != summary["total_timesteps"]:
            return (
                f"checkpoint.pt was saved at step {trained!r}, summary.json says "
                f"{summary['total_timesteps']} steps"
            )
        saved_config = document.get("config")
        if config is not None and saved_config != config:
            found = saved_config if isinstance(saved_config, dict) else {}
            difference = _first_difference(found, config, "summary.json has")
            return f"checkpoint.pt's config has {difference}"
    return None
