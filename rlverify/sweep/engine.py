"""Running a sweep on Ray Tune: one trial per (algo, env, seed), each ``rlverify train`` itself.

Each trial trains into its run folder, ``DIR/runs/<algo>-<env>-seed<k>``, through
:func:`rlverify.agents.commands.train_command`, and after every checkpoint it saves it hands the run
folder's checkpoint to Tune (``tune.report(..., checkpoint=...)``), which keeps it in the storage
path. A trial whose worker dies is started again by Tune (``FailureConfig(max_failures)``) from that
checkpoint, and ``rlverify train``'s resume ends it bit for bit where an uninterrupted run ends. A
sweep whose driver was killed continues with ``--resume``: finished trials (a ``summary.json``) are
not run again, the others resume from their run folders' checkpoints.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from rlverify.agents.base import check_steps
from rlverify.agents.commands import (
    SUMMARY,
)
from rlverify.agents.runfolder import RunFolder, not_a_file, write_text
from rlverify.errors import ConfigError
from rlverify.sweep import leftovers
from rlverify.sweep.plan import PRESETS, SWEEP_FILE, Plan, run_folder
from rlverify.sweep.progress import progress_callback
from rlverify.sweep.trial import run_trial

MAX_FAILURES = 3
"""Times Tune starts a trial again after its worker died, each from its last checkpoint."""

INSTALL_HINT = "rlverify sweep needs Ray Tune: pip install 'rlverify[sweep]'"


def require_ray(*, local: bool = False) -> Any:
    """Import Ray (and Tune) or fail with the one-line install hint.

    ``local``: the sweep starts its own Ray on this machine, which serves this machine alone, so
    Ray is kept on the loopback interface (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, read when Ray is
    first imported) and its workers at the normal priority. Tune's console tables are turned off: the sweep prints its own lines.
    """
    if local and "ray" not in sys.modules:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    if local:
        # Ray starts workers at niceness 15; a trial is the work itself, and at 15 it gets a
        # fraction of a core on a machine that does anything else (measured: wall-clock time 14x
        # the CPU time with other jobs running). The local instance's workers run at 0.
        os.environ.setdefault("RAY_worker_niceness", "0")
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    try:
        import ray
        import ray.tune
    except ImportError:
        raise ConfigError(INSTALL_HINT) from None
    return ray


def _nodes(ray: Any) -> list[dict[str, Any]]:
    return [
        {
            "node_id": node["NodeID"],
            "node_ip": node["NodeManagerAddress"],
            "cpus": node["Resources"].get("CPU", 0.0),
        }
        for node in ray.nodes()
        if node["Alive"]
    ]


def run_sweep(
    plan: Plan,
    out: str | Path,
    *,
    address: str | None = None,
    resume: bool = False,
    max_concurrent: int | None = None,
    cpus: int | None = None,
    storage: str | None = None,
    max_failures: int = MAX_FAILURES,
    checkpoint_every: int | None = None,
    progress: bool = True,
    callbacks: Sequence[Any] = (),
) -> dict[str, Any]:
    """Run ``plan``'s trials on Ray Tune into ``out``; return the report (also written to ``out``).

    ``address`` joins a running cluster (``ray start --head``); without one a new local Ray
    instance starts on this machine (``cpus`` CPUs, default all). ``storage`` is Tune's storage
    path (default ``out``): on a cluster whose nodes share no disk, a location every node reaches.
    ``callbacks`` are extra ``ray.tune.Callback`` objects.
    """
    check_plan(plan)
    if checkpoint_every is not None:
        check_steps("--checkpoint-every", checkpoint_every)
    ray = require_ray(local=address is None)
    root = Path(out).resolve()
    if resume and not_a_file(root / SWEEP_FILE) == "nothing":
        raise ConfigError(f"nothing to resume: no {SWEEP_FILE} in {str(root)!r}")
    # The folder is this sweep's alone until it returns, Ray's run included: a second sweep (or
    # train) into it is refused, naming this one's PID, before it reads or writes anything.
    with RunFolder(root, kind="sweep"):
        return _sweep_in(
            ray, plan, root, address=address, resume=resume, max_concurrent=max_concurrent,
            cpus=cpus, storage=storage, max_failures=max_failures,
            checkpoint_every=checkpoint_every, progress=progress, callbacks=callbacks,
        )  # fmt: skip


def check_plan(plan: Plan) -> None:
    """Refuse a plan that a trial would refuse, before any folder is made or Ray starts: each
    (algo, env) pair's preset with the ``--set`` values applied and checked, its env made and an
    agent built from it, as ``rlverify train`` does before it makes its run folder.

    Raises:
        ConfigError: naming the ``--set`` item, the env id or the field.
    """
    from rlverify.agents.commands import _agent_class
    from rlverify.agents.overrides import apply_overrides

    # Every pair's values first (no env is made for them): a bad --set is refused at once.
    built = []
    for algo, env_id in plan.pairs:
        cls = _agent_class(algo)
        built.append((cls, env_id, apply_overrides(cls.default_config(env_id), plan.overrides)[1]))
    for cls, env_id, values in built:
        agent = cls.from_preset(env_id, seed=plan.seeds[0], **values)
        agent.env.close()


def _read_sweep_file(path: Path) -> dict[str, Any]:
    """``sweep.json`` of a sweep to resume: its plan and its engine's nodes, checked."""
    from rlverify.sweep.report import read_json

    previous = read_json(path)
    try:
        if not isinstance(previous.get("plan"), dict):
            raise TypeError("plan must be an object")
        plan = Plan.from_dict(previous["plan"])
        engine = previous.get("engine") or {}
        if not isinstance(engine, dict):
            raise TypeError("engine must be an object")
        nodes = engine.get("nodes") or []
        starts = previous.get("starts", 0)
        if not isinstance(nodes, list) or not all(
            isinstance(n, dict) and isinstance(n.get("node_id"), str) for n in nodes
        ):
            raise TypeError("engine.nodes is not a list of nodes")
        if not isinstance(starts, int) or isinstance(starts, bool) or starts < 0:
            raise TypeError(f"starts is {starts!r}")
    except (KeyError, TypeError, ConfigError) as error:
        what = f"no {error}" if isinstance(error, KeyError) else str(error)
        raise ConfigError(
            f"{str(path)!r} is not a sweep record ({what}); it cannot be resumed"
        ) from None
    return {"plan": plan, "nodes": nodes, "starts": starts}


def _sweep_in(
    ray: Any,
    plan: Plan,
    root: Path,
    *,
    address: str | None,
    resume: bool,
    max_concurrent: int | None,
    cpus: int | None,
    storage: str | None,
    max_failures: int,
    checkpoint_every: int | None,
    progress: bool,
    callbacks: Sequence[Any],
) -> dict[str, Any]:
    """:func:`run_sweep` in the sweep folder it holds."""
    from ray import tune

    from rlverify.sweep.report import collect_runs, write_report

    sweep_file = root / SWEEP_FILE
    nodes: dict[str, dict[str, Any]] = {}
    starts = 1
    if resume:
        previous = _read_sweep_file(sweep_file)
        saved = previous["plan"]
        if saved != plan:
            raise ConfigError(
                f"{str(root)!r} holds a sweep of {saved.to_dict()}; --resume continues it with the "
                f"same ALGO, ENV_IDs, --seeds, --steps, --eval-every and --set"
            )
        nodes = {n["node_id"]: n for n in previous["nodes"]}
        starts = previous["starts"] + 1
    elif (root / SWEEP_FILE).exists() or (root / "runs").exists():
        raise ConfigError(
            f"{str(root)!r} already holds a sweep; pass --resume to continue it or choose "
            f"another --out"
        )
    pending = list(plan.trials)
    if resume and (root / "runs").is_dir():
        # A finished run counts only where its summary, checkpoint and the plan agree; one whose
        # final evaluation was interrupted is pending (its trial only evaluates it, as
        # ``train --resume`` does).
        finished, _, refused = collect_runs(root, plan)
        if refused:
            reasons = "; ".join(f"{r['run']}: {r['why']}" for r in refused)
            raise ConfigError(
                f"{str(root / 'runs')!r} holds runs that are not this sweep's ({reasons}); move "
                f"them out of the folder and run again"
            )
        done = {run["run"] for run in finished}
        pending = [t for t in plan.trials if t.name not in done]

    def record() -> None:
        document = {
            "plan": plan.to_dict(),
            "starts": starts,
            "engine": {
                "name": "ray",
                "version": ray.__version__,
                "address": address,
                "nodes": list(nodes.values()),
            },
        }
        write_text(sweep_file, json.dumps(document, indent=2) + "\n")

    record()  # first, before Ray starts: the folder says whose sweep it is from the start
    if not pending:  # resumed after the last trial finished: only the report is left
        return write_report(root)
    options: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "logging_level": logging.ERROR,
    }
    if address is None:
        # A previous driver of this folder killed together with its watchdog may have left Ray's
        # processes running; the lock says that driver is gone, so they are stopped now.
        stopped = leftovers.stop_recorded(root)
        if stopped:
            print(
                f"rlverify sweep: stopped what a killed driver of {str(root)!r} had left of its "
                f"Ray (PIDs {', '.join(map(str, stopped))})",
                file=sys.stderr,
            )
    with leftovers.watched(root) if address is None else _no_watchdog() as remember:
        if address is None:
            ray.init(address="local", num_cpus=cpus or os.cpu_count(), **options)
        else:
            ray.init(address=address, **options)
        remember()
        return _tune(
            ray, tune, plan, root, pending, nodes, record, starts, storage=storage,
            max_concurrent=max_concurrent, max_failures=max_failures,
            checkpoint_every=checkpoint_every, progress=progress, callbacks=callbacks,
            remember=remember,
        )  # fmt: skip


@contextlib.contextmanager
def _no_watchdog() -> Iterator[Callable[[], None]]:
    """On a cluster Ray's processes are the cluster's, not this driver's: nothing is recorded."""
    yield lambda: None


def _tune(
    ray: Any,
    tune: Any,
    plan: Plan,
    root: Path,
    pending: list[Any],
    nodes: dict[str, dict[str, Any]],
    record: Callable[[], None],
    starts: int,
    *,
    storage: str | None,
    max_concurrent: int | None,
    max_failures: int,
    checkpoint_every: int | None,
    progress: bool,
    callbacks: Sequence[Any],
    remember: Callable[[], None],
) -> dict[str, Any]:
    """The Tune run of :func:`_sweep_in`, with Ray started; Ray is shut down when it returns."""
    from rlverify.sweep.report import write_report

    try:
        nodes.update({n["node_id"]: n for n in _nodes(ray)})
        record()
        if pending:
            space = {
                "trial": tune.grid_search(
                    [
                        {"algo": t.algo, "env_id": t.env_id, "seed": t.seed, "name": t.name}
                        for t in pending
                    ]
                ),
            }
            shared = {
                "out": str(root),
                "steps": plan.steps,
                "eval_every": plan.eval_every,
                "overrides": list(plan.overrides),
                "checkpoint_every": checkpoint_every,
            }

            def trainable(config: dict[str, Any]) -> None:
                run_trial({**config["trial"], **shared})

            tuner = tune.Tuner(
                tune.with_resources(trainable, {"cpu": 1}),
                param_space=space,
                tune_config=tune.TuneConfig(
                    max_concurrent_trials=max_concurrent,
                    # A worker that finished a trial runs the next: starting one (importing torch,
                    # the agents and Ray's worker) took about as long as a short trial's training.
                    reuse_actors=True,
                    trial_name_creator=lambda trial: trial.config["trial"]["name"],
                    trial_dirname_creator=lambda trial: trial.config["trial"]["name"],
                ),
                run_config=tune.RunConfig(
                    name=f"tune-{starts}",
                    storage_path=storage or str(root / "tune"),
                    failure_config=tune.FailureConfig(max_failures=max_failures),
                    checkpoint_config=tune.CheckpointConfig(num_to_keep=2),
                    verbose=0,
                    callbacks=[
                        progress_callback(
                            len(plan.trials),
                            len(plan.trials) - len(pending),
                            quiet=not progress,
                            on_start=remember,
                            max_failures=max_failures,
                        ),
                        *callbacks,
                    ],
                ),
            )
            results = tuner.fit()
            for index in range(len(results)):
                result = results[index]
                name = result.config["trial"]["name"] if result.config else None
                folder = root / "runs" / name if name else None
                # Nodes without a shared disk: the finished run folder comes from Tune's storage,
                # unpacked beside it and moved in file by file (a link there is replaced).
                if (
                    folder is not None
                    and result.checkpoint is not None
                    and not (folder / SUMMARY).is_file()
                ):
                    folder.mkdir(parents=True, exist_ok=True)
                    with tempfile.TemporaryDirectory(dir=root, prefix=".tune-copy-") as staging:
                        result.checkpoint.to_directory(staging)
                        for item in Path(staging).iterdir():
                            if item.is_file() and not item.is_symlink():
                                os.replace(item, folder / item.name)
    finally:
        ray.shutdown()
    return write_report(root)


def default_sweep_out(algo: str, pairs: Sequence[tuple[str, str]]) -> Path:
    """``sweeps/<algo>-<env>[-<env>...]`` (``sweeps/presets``), relative to the working directory."""
    if algo.lower() == PRESETS:
        return Path("sweeps") / PRESETS
    envs = "-".join("".join(c if c.isalnum() or c in "-_." else "_" for c in e) for _, e in pairs)
    return Path("sweeps") / f"{algo.lower()}-{envs}"


def sweep_command(
    algo: str,
    env_ids: Sequence[str],
    *,
    seeds: str,
    steps: int | None,
    out: str | None,
    address: str | None,
    resume: bool,
    overrides: Sequence[str],
    eval_every: int | None,
    max_concurrent: int | None,
    storage: str | None,
    require_threshold: bool,
    progress: bool,
    checkpoint_every: int | None = None,
) -> int:
    """``rlverify sweep``: run the sweep, print the report's table; exit 1 if a trial failed (or,
    with ``require_threshold``, if a run missed its threshold)."""
    from rlverify.sweep.plan import pairs_for, parse_seeds

    pairs = pairs_for(algo, list(env_ids))
    if steps is not None:
        steps = check_steps("--steps", steps)
    if eval_every is not None:
        eval_every = check_steps("--eval-every", eval_every)
    plan = Plan(
        pairs=pairs,
        seeds=tuple(parse_seeds(seeds)),
        steps=steps,
        eval_every=eval_every,
        overrides=tuple(overrides),
    )
    directory = Path(out) if out is not None else default_sweep_out(algo, pairs)
    # run_sweep checks the plan (--set values, env ids) before it imports Ray, makes the folder
    # or starts anything: a refused sweep leaves nothing behind.
    report = run_sweep(
        plan,
        directory,
        address=address,
        resume=resume,
        max_concurrent=max_concurrent,
        storage=storage,
        progress=progress,
        checkpoint_every=checkpoint_every,
    )
    # Imported here, not at the top: the report (and SciPy under it) takes a second to import,
    # and a sweep refused up front is refused at once.
    from rlverify.sweep.report import summary_table

    print(summary_table(report))
    print(
        f"report: {directory / 'report.md'} (and report.json, curves.png, returns.png, profile.png)"
    )
    code = 0
    if report["unfinished"]:
        print(
            f"rlverify sweep: unfinished runs: {', '.join(report['unfinished'])}", file=sys.stderr
        )
        code = 1
    for run in report["refused"]:
        print(f"rlverify sweep: refused {run['run']}: {run['why']}", file=sys.stderr)
        code = 1
    missing = [t.name for t in plan.trials if not (run_folder(directory, t) / SUMMARY).is_file()]
    if missing and not report["unfinished"]:
        print(f"rlverify sweep: runs that never started: {', '.join(missing)}", file=sys.stderr)
        code = 1
    if require_threshold:
        below = [r for r in report["runs"] if r["reached_threshold"] is False]
        for run in below:
            print(
                f"rlverify sweep: {run['run']} scored {run['eval_mean_return']:.2f}, below its "
                f"threshold {run['threshold']:g}",
                file=sys.stderr,
            )
        if below:
            code = 1
    return code
