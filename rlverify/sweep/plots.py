"""The sweep report's figures: ``curves.png`` (learning curves, the IQM with its bootstrap band),
``returns.png`` (each run's final score) and ``profile.png`` (the fraction of runs at or above each
score), written into the sweep folder by :func:`rlverify.sweep.report.write_report`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rlverify.agents.commands import EVALUATIONS, METRICS, read_evaluations
from rlverify.agents.outputs import read_csv
from rlverify.agents.runfolder import write_figure
from rlverify.errors import ConfigError
from rlverify.sweep import stats

CURVES = "curves.png"
RETURNS = "returns.png"
PROFILE = "profile.png"
CURVE_POINTS = 40
"""Points of an aggregated learning curve built from training episodes (no ``--eval-every``)."""
WINDOW = 10
"""Training episodes averaged into one point of such a curve (the learning_curve.png mean)."""


def _episode_curve(folder: Path, grid: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The mean of the last WINDOW training returns finished by each grid step (NaN before any)."""
    rows = read_csv(folder / METRICS, ("step", "return"))
    steps = np.array([r["step"] for r in rows])
    returns = np.array([r["return"] for r in rows])
    values = np.full(grid.shape, np.nan)
    for index, point in enumerate(grid):
        done = np.searchsorted(steps, point, side="right")
        if done:
            values[index] = returns[max(0, done - WINDOW) : done].mean()
    return values


def learning_curves(
    directory: Path, runs: Sequence[dict[str, Any]]
) -> dict[tuple[str, str], tuple[str, npt.NDArray[np.float64], npt.NDArray[np.float64]]]:
    """Per (algo, env): (what is plotted, steps, curves[run, point]).

    The periodic greedy evaluations when every run has the same ones (``--eval-every``), else the
    training episodes' returns (mean of the last 10) on a common grid of steps.
    """
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for run in runs:
        groups.setdefault((run["algo"], run["env_id"]), []).append(run)
    curves = {}
    for key, members in groups.items():
        folders = [directory / "runs" / m["run"] for m in members]
        evaluations = [read_evaluations(f / EVALUATIONS) for f in folders]
        step_lists = [[row["step"] for row in rows] for rows in evaluations]
        if len(step_lists[0]) >= 3 and all(s == step_lists[0] for s in step_lists):
            steps = np.array(step_lists[0])
            values = np.array([[row["mean_return"] for row in rows] for rows in evaluations])
            curves[key] = ("greedy evaluation return", steps, values)
        else:
            last = max(m["total_timesteps"] for m in members)
            grid = np.linspace(last / CURVE_POINTS, last, CURVE_POINTS)
            values = np.array([_episode_curve(f, grid) for f in folders])
            keep = ~np.isnan(values).any(axis=0)
            curves[key] = (f"training return (mean of last {WINDOW})", grid[keep], values[:, keep])
    return curves


def _subplots(count: int) -> tuple[Any, list[Any]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = min(count, 2)
    rows = math.ceil(count / columns)
    figure, axes = plt.subplots(rows, columns, figsize=(6.5 * columns, 3.8 * rows), dpi=100)
    flat = list(np.atleast_1d(axes).ravel())
    for extra in flat[count:]:
        extra.set_visible(False)
    return figure, flat[:count]


def _save(figure: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    figure.tight_layout()
    try:
        write_figure(figure, path)  # a new file renamed over the old: never through a link
    finally:
        plt.close(figure)


def write_plots(
    directory: Path,
    report: dict[str, Any],
    curves: dict[tuple[str, str], tuple[str, Any, Any]] | None = None,
) -> None:
    """``curves.png``, ``returns.png`` and ``profile.png`` (nothing when no run has finished);
    ``curves`` are :func:`learning_curves` of the report's runs, read here if not given."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:  # pragma: no cover - the sweep extra installs it
        raise ConfigError(
            "the report's plots need matplotlib: pip install 'rlverify[sweep]'"
        ) from None
    aggregates = report["aggregates"]
    if not aggregates:
        return
    if curves is None:
        curves = learning_curves(directory, report["runs"])
    titles = {(a["algo"], a["env_id"]): f"{a['algo'].upper()} {a['env_id']}" for a in aggregates}

    figure, axes = _subplots(len(aggregates))
    for ax, agg in zip(axes, aggregates):
        key = (agg["algo"], agg["env_id"])
        label, steps, values = curves[key]
        centre, low, high = stats.iqm_band(values)
        ax.fill_between(steps, low, high, color="C0", alpha=0.25, label="95% bootstrap band")
        ax.plot(steps, centre, color="C0", linewidth=1.6, label=f"IQM of {len(values)} runs")
        if agg["threshold"] is not None:
            ax.axhline(agg["threshold"], color="C3", linestyle="--", linewidth=1, label="threshold")
        ax.set_title(titles[key])
        ax.set_xlabel("environment step")
        ax.set_ylabel(label)
        ax.legend(loc="best", fontsize="small")
    _save(figure, directory / CURVES)

    figure, axes = _subplots(len(aggregates))
    for ax, agg in zip(axes, aggregates):
        key = (agg["algo"], agg["env_id"])
        members = [r for r in report["runs"] if (r["algo"], r["env_id"]) == key]
        scores = [r["eval_mean_return"] for r in members]
        jitter = np.random.default_rng(0).uniform(-0.15, 0.15, len(scores))
        box = ax.boxplot(scores, positions=[0], widths=0.5, showfliers=False)
        box["medians"][0].set_label("median (box: quartiles)")
        ax.scatter(jitter, scores, color="C0", zorder=3, s=18, label="one run (seed)")
        ax.axhline(agg["iqm"], color="C0", linewidth=1, label="IQM")
        if agg["threshold"] is not None:
            ax.axhline(agg["threshold"], color="C3", linestyle="--", linewidth=1, label="threshold")
        ax.set_xticks([])
        ax.set_title(f"{titles[key]}: final evaluation of {len(scores)} runs")
        ax.set_ylabel("mean return of 20 greedy episodes")
        ax.legend(loc="best", fontsize="small")
    _save(figure, directory / RETURNS)

    figure, axes = _subplots(len(aggregates))
    for ax, agg in zip(axes, aggregates):
        key = (agg["algo"], agg["env_id"])
        ordered = np.sort(
            [r["eval_mean_return"] for r in report["runs"] if (r["algo"], r["env_id"]) == key]
        )
        spread = max(float(ordered[-1] - ordered[0]), 1.0)
        xs = np.linspace(ordered[0] - 0.1 * spread, ordered[-1] + 0.1 * spread, 200)
        fraction = [(ordered >= x).mean() for x in xs]
        ax.step(xs, fraction, where="post", color="C0")
        if agg["threshold"] is not None:
            ax.axvline(agg["threshold"], color="C3", linestyle="--", linewidth=1, label="threshold")
            ax.legend(loc="best", fontsize="small")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{titles[key]}: performance profile")
        ax.set_xlabel("score x (final evaluation)")
        ax.set_ylabel("fraction of runs scoring ≥ x")
    _save(figure, directory / PROFILE)
