"""What a run folder holds besides its checkpoint: the episode log as ``metrics.csv``, the greedy
evaluations as ``evaluations.csv``, the learning curve, and the files' names."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rlverify.agents.runfolder import not_a_file, write_figure, write_text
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
    """The rows of ``evaluations.csv`` (:data:`EVALUATION_COLUMNS`, as numbers); none without the
    file. A file that cannot be read, lacks a column or holds a value that is not a finite number
    is a one-line ConfigError naming it and the row."""
    if not_a_file(path) == "nothing":
        return []
    rows = read_csv(path, EVALUATION_COLUMNS)
    return [{name: row[name] for name in EVALUATION_COLUMNS} for row in rows]


def read_csv(path: Path, columns: tuple[str, ...]) -> list[dict[str, float]]:
    """The rows of the CSV file ``path`` as finite numbers, checked to have ``columns``.

    Raises:
        ConfigError: the file cannot be read, lacks one of ``columns``, or a row holds a value that
            is not a finite number; naming the file (and the row).
    """
    kind = not_a_file(path)
    if kind is not None:  # a pipe would block the read forever, a device never end it
        raise ConfigError(f"cannot read {str(path)!r}: it is {kind}, not a file")
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            header = reader.fieldnames or []
            missing = [name for name in columns if name not in header]
            if missing:
                raise ConfigError(f"{str(path)!r} has no column {missing[0]!r}")
            rows = []
            for number, row in enumerate(reader, start=2):
                try:
                    values = {key: float(row[key]) for key in columns}
                except (TypeError, ValueError):
                    raise ConfigError(
                        f"{str(path)!r}, line {number}: not a number in every column"
                    ) from None
                if not all(math.isfinite(v) for v in values.values()):
                    raise ConfigError(f"{str(path)!r}, line {number}: a value is not finite")
                rows.append(values)
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise ConfigError(f"cannot read {str(path)!r}: {error}") from None
    return rows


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
