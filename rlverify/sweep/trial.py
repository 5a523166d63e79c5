"""One trial of a sweep, run on a Ray worker: ``rlverify train`` for one (algo, env, seed) into its
run folder, each checkpoint it saves handed to Tune, and a start from Tune's copy after the worker
died (the later of Tune's and the folder's checkpoint wins)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rlverify.agents import checkpoint
from rlverify.agents.commands import CHECKPOINT, CURVE, EVALUATIONS, METRICS, SUMMARY, train_command
from rlverify.agents.runfolder import replacing, write_text
from rlverify.errors import RlverifyError
from rlverify.sweep.plan import TRIAL_FILE, Trial, run_folder


def _final_metrics(summary: dict[str, Any]) -> dict[str, Any]:
    keys = (
        "eval_mean_return",
        "eval_std_return",
        "reached_threshold",
        "time_to_threshold_steps",
        "time_to_threshold_seconds",
        "time_to_threshold_cpu_seconds",
        "train_seconds",
        "train_cpu_seconds",
        "threshold",
    )
    return {"step": summary["total_timesteps"], "done": True, **{k: summary[k] for k in keys}}


def _copy(names: Sequence[str], source: Path, target: Path) -> None:
    """Copy the files ``names`` from ``source`` to ``target``, each by a new file renamed over the
    old one (a link at a name in ``target`` is replaced, not written through)."""
    target.mkdir(parents=True, exist_ok=True)
    for name in names:
        if (source / name).is_file():
            with replacing(target / name) as handle, (source / name).open("rb") as original:
                shutil.copyfileobj(original, handle)


def _steps(folder: Path) -> int:
    """Steps trained in ``folder``'s checkpoint; -1 without one."""
    if not (folder / CHECKPOINT).is_file():
        return -1
    return int(checkpoint.read(folder / CHECKPOINT, algo=None)["counters"]["num_timesteps"])


def _record_start(folder: Path) -> None:
    import ray

    info: dict[str, Any] = {}
    if (folder / TRIAL_FILE).is_file():
        info = json.loads((folder / TRIAL_FILE).read_text())
    context = ray.get_runtime_context()
    step = max(_steps(folder), 0)
    info.update(
        node_id=context.get_node_id(),
        node_ip=ray.util.get_node_ip_address(),
        pid=os.getpid(),
        starts=int(info.get("starts", 0)) + 1,
        started_at_steps=[*info.get("started_at_steps", []), step],
    )
    folder.mkdir(parents=True, exist_ok=True)
    write_text(folder / TRIAL_FILE, json.dumps(info, indent=2) + "\n")


def run_trial(config: dict[str, Any]) -> None:
    """The Tune trainable: train one (algo, env, seed) into its run folder, reporting checkpoints."""
    from ray import tune

    trial = Trial(config["algo"], config["env_id"], int(config["seed"]))
    folder = run_folder(Path(config["out"]), trial)
    steps = config["steps"]
    if (folder / SUMMARY).is_file():  # finished in an earlier start of the sweep
        summary = json.loads((folder / SUMMARY).read_text())
        evaluated = summary.get("eval_mean_return") is not None  # null: evaluation interrupted
        if evaluated and (steps is None or summary["total_timesteps"] == steps):
            tune.report(_final_metrics(summary))
            return
    restored = tune.get_checkpoint()
    if restored is not None:
        # Tune's copy, from its storage: the run folder may be on a node that is gone, or hold a
        # later checkpoint than the one Tune had registered when the worker died. The later wins.
        with restored.as_directory() as source:
            if _steps(Path(source)) > _steps(folder):
                _copy((CHECKPOINT, EVALUATIONS), Path(source), folder)
    _record_start(folder)

    def on_checkpoint(agent: Any, directory: Path) -> None:
        done = (directory / SUMMARY).is_file()
        metrics: dict[str, Any] = {"step": agent.num_timesteps, "done": done, "pid": os.getpid()}
        names = [CHECKPOINT, EVALUATIONS]
        if done:
            metrics.update(_final_metrics(json.loads((directory / SUMMARY).read_text())))
            names += [SUMMARY, METRICS, CURVE, TRIAL_FILE]
        with tempfile.TemporaryDirectory() as staging:
            _copy(names, directory, Path(staging))
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(staging))

    try:
        code = train_command(
            trial.algo,
            trial.env_id,
            seed=trial.seed,
            steps=steps,
            out=str(folder),
            resume=(folder / CHECKPOINT).is_file(),
            progress=False,
            overrides=tuple(config["overrides"]),
            eval_every=config["eval_every"],
            checkpoint_every=config["checkpoint_every"],
            on_checkpoint=on_checkpoint,
        )
    except RlverifyError as error:
        # A user error (a bad --set value, a diverged loss) happens again on every retry: the
        # trial ends and says why, and the sweep reports it unfinished.
        tune.report({"done": True, "error": str(error), "step": -1})
        return
    if code != 0:
        tune.report({"done": True, "error": f"rlverify train exited {code}", "step": -1})
