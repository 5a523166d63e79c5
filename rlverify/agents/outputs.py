"""What a run folder holds besides its checkpoint: the episode log as ``metrics.csv``, the greedy
evaluations as ``evaluations.csv``, the learning curve, and the files' names."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rlverify.agents.runfolder import write_figure, write_text
from rlverify.errors import ConfigError

if TYPE_CHECKING:
    from rlverify.agents.base import OffPolicyAgent

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.csv"
CURVE = "learning_curve.png"
SUMMARY = "summary.json"
EVALUATIONS = "evaluations.csv"
EVALUATION_COLUMNS = ("step", "train_seconds", "train_cpu_seconds", "mean_return", "std_return")
"""Columns of ``evaluations.csv``: one row per greedy evaluation (``--eval-every``), the final one last."""


def write_metrics(agent: OffPolicyAgent[Any], path: Path) -> None:
    """One row per finished episode; floats written with ``repr`` so the file is exact."""
    columns = list(agent.episode_log)
    rows = zip(*(agent.episode_log[name] for name in columns), strict=True)
    handle = io.StringIO()
    writer = csv.writer(handle)
    writer.writerow(columns)
    for row in rows:
        writer.writerow([repr(v) for v in row])
    write_text(path, handle.getvalue())  # atomic: a kill leaves the previous file whole


def write_curve(agent: OffPolicyAgent[Any], path: Path, threshold: float | None) -> None:
    """Episode returns against environment steps, with a 10-episode moving mean (and, for a run
    that kept its best networks, the step they come from)."""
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
    if agent.keep_best is not None:
        axes.axvline(
            agent.keep_best.step, color="C2", linestyle=":", linewidth=1.4,
            label=f"networks kept (step {agent.keep_best.step})",
        )  # fmt: skip
    axes.set_xlabel("environment step")
    axes.set_ylabel("return")
    axes.set_title(f"{agent.algo.upper()} on {agent.env_id} (seed {agent.seed})")
    axes.legend(loc="best", fontsize="small")
    figure.tight_layout()
    try:
        write_figure(figure, path)  # a new file renamed over the old: never through a link
    finally:
        plt.close(figure)


def read_evaluations(path: Path) -> list[dict[str, float]]:
    """The rows of ``evaluations.csv``: ``step``, ``train_seconds``, ``mean_return``, ``std_return``."""
    if not path.is_file():
        return []
    with path.open(newline="") as handle:
        return [{key: float(value) for key, value in row.items()} for row in csv.DictReader(handle)]


def write_evaluations(path: Path, rows: list[dict[str, float]]) -> None:
    handle = io.StringIO()
    writer = csv.writer(handle)
    writer.writerow(EVALUATION_COLUMNS)
    for row in rows:
        writer.writerow([repr(row[name]) for name in EVALUATION_COLUMNS])
    write_text(path, handle.getvalue())


def time_to_threshold(
    evaluations: list[dict[str, float]], threshold: float | None
) -> tuple[int | None, float | None, float | None]:
    """Steps, training seconds (wall clock) and training CPU seconds at the first evaluation at or
    above ``threshold``; ``None`` for each if there is none."""
    if threshold is None:
        return None, None, None
    for row in evaluations:
        if row["mean_return"] >= threshold:
            return int(row["step"]), row["train_seconds"], row["train_cpu_seconds"]
    return None, None, None
