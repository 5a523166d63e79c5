"""The presets' figures (steps, CPU time, threshold, seed 0's score) have one source,
``docs/preset-timings.json``: every table of them in the README and the docs says what it says,
and its steps and thresholds are the presets' own."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCE = ROOT / "docs" / "preset-timings.json"
# Every page that shows the table; each holds it exactly once.
PAGES = ["README.md", "docs/presets.md", "docs/tutorials/index.md"]


def _source() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(SOURCE.read_text("utf-8"))
    return data


def _number(value: float) -> str:
    """As the pages print a number: thousands with commas, a real minus sign."""
    return f"{value:,}".replace("-", "−")


def _cell(column: str, entry: dict[str, Any]) -> str | None:
    """What a column of the table shows for one preset, or None for a column it does not hold."""
    if column == "agent":
        return str(entry["agent"])
    if column == "environment":
        return str(entry["env_id"])
    if column == "steps":
        return _number(entry["steps"])
    if column.startswith("CPU time"):
        return f"{_number(entry['cpu_seconds'])} s"
    if column == "threshold":
        return f"≥ {_number(entry['threshold'])}"
    if column == "seed 0 scored":
        return str(entry["seed_0_scored"])
    return None


def _tables(text: str) -> list[list[list[str]]]:
    """Each Markdown pipe table in ``text``, as rows of cells (the separator row left out)."""
    tables: list[list[list[str]]] = []
    current: list[list[str]] = []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
            if not all(re.fullmatch(r":?-{3,}:?", cell) for cell in cells):
                current.append(cells)
        elif current:
            tables.append(current)
            current = []
    return tables


def timing_tables(text: str) -> list[list[list[str]]]:
    return [table for table in _tables(text) if any(c.startswith("CPU time") for c in table[0])]


def mismatches(table: list[list[str]], source: dict[str, Any]) -> list[str]:
    """How a page's table differs from the source: each wrong cell, a missing or extra row."""
    header, *rows = table
    entries = source["presets"]
    required = ("agent", "environment", "steps", "threshold")
    found = [f"no {column!r} column" for column in required if column not in header]
    if len(rows) != len(entries):
        found.append(f"{len(rows)} rows, the source has {len(entries)} presets")
    for row, entry in zip(rows, entries):
        for column, cell in zip(header, row):
            wanted = _cell(column, entry)
            if wanted is not None and cell != wanted:
                found.append(f"{entry['env_id']}, {column}: {cell!r}, the source says {wanted!r}")
    return found


def test_the_source_says_how_and_on_what_machine_its_figures_were_made() -> None:
    source = _source()
    assert "rlverify train" in source["command"]
    assert "train_cpu_seconds" in source["command"]
    assert re.search(r"\b(two|\d+)-core\b", source["machine"])


def _tutorial_summaries() -> list[dict[str, Any]]:
    """The ``summary.json`` each tutorial shows of its preset run (abridged, still JSON)."""
    found = []
    for name in ("dqn-cartpole-acrobot.md", "ddpg-pendulum-mountaincar.md"):
        text = (ROOT / "docs" / "tutorials" / name).read_text("utf-8")
        found += [
            json.loads(block)
            for block in re.findall(r"^```json\n(.*?)^```$", text, re.MULTILINE | re.DOTALL)
            if '"eval_mean_return"' in block
        ]
    return found


def test_the_tutorials_runs_give_the_sources_rows() -> None:
    """The runs the tutorials show, CartPole-v1's and Pendulum-v1's, are the source's figures for
    them (Pendulum's summary predates ``train_cpu_seconds``: its steps, threshold and score)."""
    from rlverify_docs.timings import entry

    rows = {row["env_id"]: row for row in _source()["presets"]}
    summaries = _tutorial_summaries()
    assert {summary["env_id"] for summary in summaries} == {"CartPole-v1", "Pendulum-v1"}
    assert any("train_cpu_seconds" in summary for summary in summaries)
    for summary in summaries:
        row = dict(rows[summary["env_id"]])
        row.pop("measured_in", None)
        shown = {"train_cpu_seconds": row["cpu_seconds"], **summary}
        assert entry(shown) == row


def test_the_session_writes_a_source_the_tables_can_be_checked_against(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from rlverify_docs.timings import main

    from rlverify.agents.presets import THRESHOLDS

    runs: list[list[str]] = []

    def fake_train(argv: list[str]) -> None:
        runs.append(argv)
        algo, env_id, out = argv[2], argv[3], Path(argv[argv.index("--out") + 1])
        out.mkdir(parents=True)
        summary = {
            "algo": algo,
            "env_id": env_id,
            "total_timesteps": 1000,
            "train_cpu_seconds": 12.6,
            "threshold": THRESHOLDS[(algo, env_id)],
            "eval_mean_return": -1.5,
            "eval_std_return": 0.25,
        }
        (out / "summary.json").write_text(json.dumps(summary), "utf-8")

    written = tmp_path / "timings.json"
    assert main(["--out", str(written)], run=fake_train) == 0
    assert [run[:4] for run in runs] == [["rlverify", "train", *key] for key in THRESHOLDS]
    data = json.loads(written.read_text("utf-8"))
    assert re.search(r"\b\d+-core\b", data["machine"])
    header = ["agent", "environment", "steps", "CPU time, one core", "threshold", "seed 0 scored"]
    rows = [
        [
            algo.upper(),
            env_id,
            "1,000",
            "13 s",
            f"≥ {_number(int(THRESHOLDS[(algo, env_id)]))}",
            "−1.50 ± 0.25",
        ]
        for algo, env_id in THRESHOLDS
    ]
    assert mismatches([header, *rows], data) == []


def test_the_source_is_the_presets_steps_and_thresholds() -> None:
    pytest.importorskip("torch")
    from rlverify.agents import DDPG_PRESETS, DQN_PRESETS
    from rlverify.agents.presets import THRESHOLDS

    steps = {("dqn", env): config.total_timesteps for env, config in DQN_PRESETS.items()}
    steps |= {("ddpg", env): config.total_timesteps for env, config in DDPG_PRESETS.items()}
    entries = {(entry["agent"].lower(), entry["env_id"]): entry for entry in _source()["presets"]}
    assert entries.keys() == steps.keys() == THRESHOLDS.keys()
    for key, entry in entries.items():
        assert entry["steps"] == steps[key], key
        assert entry["threshold"] == THRESHOLDS[key], key


@pytest.mark.parametrize("page", PAGES)
def test_the_page_shows_the_sources_figures(page: str) -> None:
    tables = timing_tables((ROOT / page).read_text("utf-8"))
    assert len(tables) == 1, f"{page} should show the presets' table once"
    assert mismatches(tables[0], _source()) == []


def test_a_table_that_drifted_from_the_source_is_caught() -> None:
    source = _source()
    [table] = timing_tables((ROOT / "docs" / "presets.md").read_text("utf-8"))
    assert mismatches(table, source) == []
    drifted = [list(row) for row in table]
    column = next(i for i, c in enumerate(drifted[0]) if c.startswith("CPU time"))
    drifted[1][column] = "45 s"
    assert mismatches(drifted, source) == [
        f"CartPole-v1, {drifted[0][column]}: '45 s', the source says "
        f"'{source['presets'][0]['cpu_seconds']} s'"
    ]
    assert mismatches(drifted[:-1], source) == [
        "3 rows, the source has 4 presets",
        f"CartPole-v1, {drifted[0][column]}: '45 s', the source says "
        f"'{source['presets'][0]['cpu_seconds']} s'",
    ]
