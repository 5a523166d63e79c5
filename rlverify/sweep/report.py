"""A sweep's report, built from its finished run folders alone (``rlverify report DIR``, no Ray).

``DIR/report.json`` (the numbers), ``DIR/report.md`` (the same as tables) and three plots:
``curves.png`` (IQM over seeds of the learning curve, with a 95 % bootstrap band, per environment),
``returns.png`` (each run's final evaluation, with the threshold) and ``profile.png`` (the
performance profile: the fraction of runs scoring at least x).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rlverify._version import __version__
from rlverify.agents.commands import SUMMARY
from rlverify.agents.runfolder import not_a_file, write_text
from rlverify.errors import ConfigError
from rlverify.sweep import stats
from rlverify.sweep.agreement import planned, refusal
from rlverify.sweep.plan import SWEEP_FILE, TRIAL_FILE, Plan
from rlverify.sweep.plots import CURVES, PROFILE, RETURNS, learning_curves, write_plots

REPORT_JSON = "report.json"
REPORT_MD = "report.md"
CITATION = (
    "Agarwal, Schwarzer, Castro, Courville, Bellemare: Deep Reinforcement Learning at the Edge of "
    "the Statistical Precipice. NeurIPS 2021."
)


def _not_json(constant: str) -> None:
    raise ValueError(f"{constant} is not a number JSON allows")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """An object whose keys are each given once: readers differ on which of two values counts
    (Python's the last, others the first), so a file that says both is not read at all."""
    value = dict(pairs)
    if len(value) != len(pairs):
        seen: set[str] = set()
        twice = next(key for key, _ in pairs if key in seen or seen.add(key))  # type: ignore[func-returns-value]
        raise ValueError(f"the key {twice!r} is given twice")
    return value


def read_json(path: Path) -> dict[str, Any]:
    """The JSON object in ``path``; anything else (unreadable, truncated, ``NaN``, nested too deep
    to read, not an object) is a one-line ConfigError naming the file."""
    kind = not_a_file(path)
    if kind is not None:  # a pipe would block the read forever, a device never end it
        raise ConfigError(f"cannot read {str(path)!r}: it is {kind}, not a file")
    try:
        value = json.loads(
            path.read_text(encoding="utf-8"),
            parse_constant=_not_json,
            object_pairs_hook=_unique_keys,
        )
    except RecursionError:
        raise ConfigError(f"cannot read {str(path)!r}: nested too deep") from None
    except (OSError, ValueError) as error:
        raise ConfigError(f"cannot read {str(path)!r}: {error}") from None
    if not isinstance(value, dict):
        raise ConfigError(f"{str(path)!r} does not hold a JSON object")
    return value


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_count(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


_SUMMARY_FIELDS: dict[str, tuple[str, Any, bool]] = {
    # key: (what it must be, check, required)
    "algo": ("a string", lambda v: isinstance(v, str), True),
    "env_id": ("a string", lambda v: isinstance(v, str), True),
    "seed": ("a non-negative integer", _is_count, True),
    "total_timesteps": ("a non-negative integer", _is_count, True),
    "eval_mean_return": ("a finite number", _is_number, True),
    "eval_std_return": ("a finite number", _is_number, True),
    "threshold": ("a finite number or null", lambda v: v is None or _is_number(v), True),
    "reached_threshold": ("true, false or null", lambda v: v is None or isinstance(v, bool), True),
    "train_seconds": ("a finite number", _is_number, True),
    "train_cpu_seconds": ("a finite number or null", lambda v: v is None or _is_number(v), False),
    "time_to_threshold_steps": ("an integer or null", lambda v: v is None or _is_count(v), False),
    "time_to_threshold_seconds": (
        "a finite number or null", lambda v: v is None or _is_number(v), False,
    ),
    "time_to_threshold_cpu_seconds": (
        "a finite number or null", lambda v: v is None or _is_number(v), False,
    ),
    "keep_best": (
        "null or an object whose step is an integer",
        lambda v: v is None or (isinstance(v, dict) and (v.get("step") is None or _is_count(v["step"]))),
        False,
    ),
}  # fmt: skip
"""What a finished run's ``summary.json`` must hold for the report to count it."""

_TRIAL_FIELDS: dict[str, tuple[str, Any, bool]] = {
    "node_id": ("a string or null", lambda v: v is None or isinstance(v, str), False),
    "node_ip": ("a string or null", lambda v: v is None or isinstance(v, str), False),
    "starts": ("a non-negative integer or null", lambda v: v is None or _is_count(v), False),
}


def _checked(
    path: Path, document: dict[str, Any], fields: dict[str, tuple[str, Any, bool]]
) -> None:
    for key, (what, check, required) in fields.items():
        if key not in document:
            if required:
                raise ConfigError(f"{str(path)!r} has no {key!r}")
            continue
        if not check(document[key]):
            raise ConfigError(f"{str(path)!r}: {key} must be {what}, got {_short(document[key])}")


_PLAN_KEYS = ("pairs", "seeds", "steps", "eval_every", "overrides")


def _plan(path: Path, sweep: dict[str, Any]) -> Plan | None:
    """The plan in ``sweep.json`` to check each run against; None where it holds no whole plan (a
    report of run folders gathered by hand). A plan with every key, one of them of the wrong type,
    is a one-line ConfigError: read as no plan, it would let every run through unchecked."""
    document = sweep.get("plan")
    if isinstance(document, dict) and all(key in document for key in _PLAN_KEYS):
        try:
            return Plan.from_dict(document)
        except (TypeError, ConfigError) as error:
            raise ConfigError(f"{str(path)!r}: {error}; no run can be checked against it") from None
    return planned(document)


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _engine(path: Path, sweep: dict[str, Any]) -> dict[str, Any]:
    """``sweep.json``'s engine record, checked: an object whose nodes are objects with a string
    ``node_id``."""
    engine = sweep.get("engine")
    if engine is None:
        return {"name": None, "version": None, "address": None}
    if not isinstance(engine, dict):
        raise ConfigError(f"{str(path)!r}: engine must be an object, got {_short(engine)}")
    for key in ("name", "version", "address"):
        if not (engine.get(key) is None or isinstance(engine[key], str)):
            raise ConfigError(
                f"{str(path)!r}: engine.{key} must be a string or null, got {_short(engine[key])}"
            )
    nodes = engine.get("nodes")
    if not (
        nodes is None
        or (
            isinstance(nodes, list)
            and all(
                isinstance(n, dict)
                and isinstance(n.get("node_id"), str)
                and (n.get("node_ip") is None or isinstance(n["node_ip"], str))
                for n in nodes
            )
        )
    ):
        raise ConfigError(
            f"{str(path)!r}: engine.nodes must be a list of nodes with a string node_id, "
            f"got {_short(nodes)}"
        )
    if not (sweep.get("plan") is None or isinstance(sweep["plan"], dict)):
        raise ConfigError(f"{str(path)!r}: plan must be an object, got {_short(sweep['plan'])}")
    return {**engine, "nodes": [dict(n) for n in nodes or []]}


def collect_runs(
    directory: Path, plan: Plan | None = None
) -> tuple[list[dict[str, Any]], list[str], list[dict[str, str]]]:
    """The finished runs under ``directory/runs`` (one record each), the unfinished ones' names,
    and the runs refused (``{"run": name, "why": reason}``): those whose summary, checkpoint and
    ``plan`` disagree (:func:`rlverify.sweep.agreement.refusal`).

    A ``summary.json`` or ``trial.json`` that does not hold what ``rlverify train`` writes (a key
    missing, a value of the wrong type, a figure that is not finite) is a one-line ConfigError
    naming it; an entry of ``runs`` that is not a folder is unfinished.
    """
    runs_dir = directory / "runs"
    if not runs_dir.is_dir():
        raise ConfigError(f"{str(directory)!r} holds no sweep: there is no {str(runs_dir)!r}")
    runs: list[dict[str, Any]] = []
    unfinished: list[str] = []
    refused: list[dict[str, str]] = []
    for folder in sorted(p for p in runs_dir.iterdir() if not p.name.startswith(".")):
        if not folder.is_dir() or not_a_file(folder / SUMMARY) == "nothing":
            unfinished.append(folder.name)
            continue
        summary = read_json(folder / SUMMARY)
        if summary.get("eval_mean_return", 0.0) is None:  # trained, its evaluation interrupted
            unfinished.append(folder.name)
            continue
        _checked(folder / SUMMARY, summary, _SUMMARY_FIELDS)
        trial = (
            read_json(folder / TRIAL_FILE) if not_a_file(folder / TRIAL_FILE) != "nothing" else {}
        )
        _checked(folder / TRIAL_FILE, trial, _TRIAL_FIELDS)
        why = refusal(folder, summary, plan)
        if why is not None:
            # A reason quotes the file's values: a 10 MB string there is not printed whole.
            short = why if len(why) <= 300 else why[:297] + "..."
            refused.append({"run": folder.name, "why": short})
            continue
        runs.append(
            {
                "run": folder.name,
                "algo": summary["algo"],
                "env_id": summary["env_id"],
                "seed": summary["seed"],
                "total_timesteps": summary["total_timesteps"],
                "eval_mean_return": summary["eval_mean_return"],
                "eval_std_return": summary["eval_std_return"],
                "threshold": summary["threshold"],
                "reached_threshold": summary["reached_threshold"],
                "time_to_threshold_steps": summary.get("time_to_threshold_steps"),
                "time_to_threshold_seconds": summary.get("time_to_threshold_seconds"),
                "time_to_threshold_cpu_seconds": summary.get("time_to_threshold_cpu_seconds"),
                "train_seconds": summary["train_seconds"],
                "train_cpu_seconds": summary.get("train_cpu_seconds"),
                # The step whose networks a keep-best run ended with (null without keep-best).
                "keep_best_step": (summary.get("keep_best") or {}).get("step"),
                "node_id": trial.get("node_id"),
                "node_ip": trial.get("node_ip"),
                "starts": trial.get("starts"),
            }
        )
    runs.sort(key=lambda r: (r["algo"], r["env_id"], r["seed"]))
    return runs, unfinished, refused


def _interval(values: tuple[float, float]) -> list[float]:
    return [values[0], values[1]]


def _median_or_none(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.median(known)) if len(known) == len(values) and known else None


def aggregate(runs: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per (algo, env_id): final-return statistics, success rate, time to threshold."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in runs:
        groups.setdefault((run["algo"], run["env_id"]), []).append(run)
    out = []
    for (algo, env_id), members in groups.items():
        scores = np.array([m["eval_mean_return"] for m in members], dtype=np.float64)
        threshold = members[0]["threshold"]
        record: dict[str, Any] = {
            "algo": algo,
            "env_id": env_id,
            "n_runs": len(members),
            "seeds": [m["seed"] for m in members],
            "threshold": threshold,
            "mean": float(np.mean(scores)),
            "median": float(np.median(scores)),
            "iqm": stats.iqm(scores),
            "iqm_ci95": _interval(stats.iqm_ci(scores)),
            "min": float(np.min(scores)),
            "max": float(np.max(scores)),
            "success_rate": None,
            "success_ci95": None,
            "time_to_threshold_seconds": None,
            "train_seconds_median": float(np.median([m["train_seconds"] for m in members])),
            "train_seconds_total": float(sum(m["train_seconds"] for m in members)),
            "train_cpu_seconds_median": _median_or_none([m["train_cpu_seconds"] for m in members]),
        }
        if threshold is not None:
            successes = sum(bool(m["reached_threshold"]) for m in members)
            record["success_rate"] = successes / len(members)
            record["success_ci95"] = _interval(stats.success_ci(successes, len(members)))
            times = np.array(
                [
                    math.inf if m["time_to_threshold_seconds"] is None
                    else m["time_to_threshold_seconds"]
                    for m in members
                ],
                dtype=np.float64,
            )  # fmt: skip
            cpu = np.array(
                [
                    math.inf if m.get("time_to_threshold_cpu_seconds") is None
                    else m["time_to_threshold_cpu_seconds"]
                    for m in members
                ],
                dtype=np.float64,
            )  # fmt: skip
            reached = int(np.isfinite(times).sum())
            timing: dict[str, Any] = {
                "reached": reached,
                "median": stats.finite_or_none(float(np.median(times))),
                "iqm": None,
                "iqm_ci95": None,
                "cpu_median": stats.finite_or_none(float(np.median(cpu))),
            }
            if reached == len(members):
                timing["iqm"] = stats.iqm(times)
                timing["iqm_ci95"] = _interval(stats.iqm_ci(times))
            record["time_to_threshold_seconds"] = timing
        out.append(record)
    return out


def build_report(directory: str | Path) -> dict[str, Any]:
    """The report of the sweep in ``directory``, from its run folders and ``sweep.json``."""
    root = Path(directory)
    if not root.is_dir():
        raise ConfigError(f"{str(root)!r} does not exist or is not a folder")
    sweep = read_json(root / SWEEP_FILE) if not_a_file(root / SWEEP_FILE) != "nothing" else {}
    engine = _engine(root / SWEEP_FILE, sweep)
    runs, unfinished, refused = collect_runs(root, _plan(root / SWEEP_FILE, sweep))
    nodes = list(engine.get("nodes") or [])
    known = {node.get("node_id") for node in nodes}
    for run in runs:  # a node that joined after the sweep started still ran trials
        if run["node_id"] is not None and run["node_id"] not in known:
            nodes.append({"node_id": run["node_id"], "node_ip": run["node_ip"]})
            known.add(run["node_id"])
    for node in nodes:
        node["runs"] = sum(run["node_id"] == node.get("node_id") for run in runs)
    engine["nodes"] = nodes
    return {
        "rlverify_version": __version__,
        "engine": engine,
        "plan": sweep.get("plan"),
        "statistics": {
            "iqm": "scipy.stats.trim_mean(x, 0.25) over the runs of one (algo, env_id)",
            "iqm_ci95": "percentile bootstrap over runs (scipy.stats.bootstrap)",
            "bootstrap_resamples": stats.BOOTSTRAP_RESAMPLES,
            "bootstrap_seed": stats.BOOTSTRAP_SEED,
            "success_ci95": "Clopper-Pearson exact interval "
            "(scipy.stats.binomtest(k, n).proportion_ci(method='exact'))",
            "time_to_threshold": "training seconds (wall clock; cpu_median: CPU seconds of the "
            "trial's process) at the first evaluation at or above the threshold; the median "
            "counts runs that never got there as infinitely slow",
            "reference": CITATION,
        },
        "runs": runs,
        "unfinished": unfinished,
        "refused": refused,
        "aggregates": aggregate(runs),
    }


def _fmt(value: float | None, digits: int = 2) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _ci(values: list[float] | None, digits: int = 2) -> str:
    return "—" if values is None else f"[{values[0]:.{digits}f}, {values[1]:.{digits}f}]"


def summary_table(report: dict[str, Any]) -> str:
    """The aggregates as a Markdown table: what ``rlverify sweep`` prints at the end."""
    lines = [
        "| agent | environment | runs | IQM [95% CI] | median | mean | success [95% CI] | "
        "time to threshold (training s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for agg in report["aggregates"]:
        success = "—"
        timing = "—"
        if agg["threshold"] is not None:
            hits = round(agg["success_rate"] * agg["n_runs"])
            success = f"{hits}/{agg['n_runs']} ≥ {agg['threshold']:g} {_ci(agg['success_ci95'])}"
            t = agg["time_to_threshold_seconds"]
            timing = f"{t['reached']}/{agg['n_runs']} reached"
            if t["median"] is not None:
                timing += f"; median {t['median']:.1f} s"
                if t["cpu_median"] is not None:
                    timing += f" (CPU {t['cpu_median']:.1f} s)"
            if t["iqm"] is not None:
                timing += f", IQM {t['iqm']:.1f} s {_ci(t['iqm_ci95'], 1)}"
        lines.append(
            f"| {agg['algo'].upper()} | {agg['env_id']} | {agg['n_runs']} | "
            f"{agg['iqm']:.2f} {_ci(agg['iqm_ci95'])} | {agg['median']:.2f} | {agg['mean']:.2f} | "
            f"{success} | {timing} |"
        )
    return "\n".join(lines)


def render_markdown(report: dict[str, Any]) -> str:
    engine = report["engine"]
    nodes = engine.get("nodes") or []
    node_text = ", ".join(
        f"{n.get('node_id', '?')[:12]} ({n.get('node_ip')}, {n.get('runs', 0)} runs)" for n in nodes
    )
    st = report["statistics"]
    parts = [
        "# Sweep report",
        "",
        f"Engine: {engine.get('name')} {engine.get('version')} at "
        f"{engine.get('address') or 'a local instance'}; nodes: {node_text or 'unknown'}.",
        "",
        summary_table(report),
        "",
        f"Scores are the mean return of each run's final greedy evaluation (20 episodes). IQM: "
        f"interquartile mean; intervals: 95 % percentile bootstrap over runs "
        f"({st['bootstrap_resamples']} resamples, seed {st['bootstrap_seed']}); success: "
        f"Clopper-Pearson exact interval. Time to threshold: training seconds (evaluation time "
        f"excluded) at the first evaluation at or above the threshold. After {st['reference']}",
        "",
        "## Runs",
        "",
        "| run | score | threshold reached | at step | after s | train s (wall) | train s (CPU) | node |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for run in report["runs"]:
        reached = {True: "yes", False: "no", None: "—"}[run["reached_threshold"]]
        node = (run["node_id"] or "—")[:12]
        parts.append(
            f"| {run['run']} | {run['eval_mean_return']:.2f} ± {run['eval_std_return']:.2f} | "
            f"{reached} | {run['time_to_threshold_steps'] or '—'} | "
            f"{_fmt(run['time_to_threshold_seconds'], 1)} | {run['train_seconds']:.1f} | "
            f"{_fmt(run['train_cpu_seconds'], 1)} | {node} |"
        )
    if report["unfinished"]:
        parts += ["", f"Unfinished: {', '.join(report['unfinished'])}."]
    for run in report["refused"]:
        parts += ["", f"Refused (not a run of this sweep's plan): {run['run']}: {run['why']}."]
    parts += [
        "",
        f"![learning curves]({CURVES})",
        "",
        f"![final returns]({RETURNS})",
        "",
        f"![performance profile]({PROFILE})",
        "",
    ]
    return "\n".join(parts)


def _finite(value: Any) -> Any:
    """``value`` with every float that is not finite replaced by None: report.json is strict
    JSON (``NaN`` is not JSON), a figure that is not a number is null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(item) for item in value]
    return value


def write_report(directory: str | Path) -> dict[str, Any]:
    """Build the report of ``directory`` and write report.json, report.md and the plots."""
    root = Path(directory)
    report = build_report(root)
    # Every run's CSV files are read before anything is written: a malformed one is refused in
    # one line, and the previous report stays whole.
    curves = learning_curves(root, report["runs"]) if report["aggregates"] else {}
    write_text(root / REPORT_JSON, json.dumps(_finite(report), indent=2, allow_nan=False) + "\n")
    write_text(root / REPORT_MD, render_markdown(report))
    write_plots(root, report, curves)
    return report


def report_command(directory: str) -> int:
    """``rlverify report DIR``: rebuild the report from the finished run folders; print its table."""
    report = write_report(directory)
    print(summary_table(report))
    if report["unfinished"]:
        print(f"unfinished runs (not in the report): {', '.join(report['unfinished'])}")
    for run in report["refused"]:
        print(f"refused (not in the report): {run['run']}: {run['why']}")
    print(f"wrote {Path(directory) / REPORT_JSON}, {REPORT_MD} and the plots")
    return 0
