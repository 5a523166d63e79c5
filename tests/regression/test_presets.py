"""Every preset reaches its DESIGN.md threshold on each of seeds 0-4 (``nox -s regression``).

One sweep, ``rlverify sweep presets --seeds 0-4``, on a local Ray: 20 runs, each the preset trained
for its full length on one thread and scored by the mean return of 20 deterministic evaluation
episodes (reset seeds 10000-10019) of the policy it ends with. The periodic evaluations only time
it; nothing looks at them while training (CartPole-v1's preset keeps its best networks, scored on
reset seeds 20000 and up). The report is printed, so CI keeps it in its log;
``RLVERIFY_REGRESSION_DIR`` keeps the sweep folder too.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from rlverify.cli import main
from rlverify.sweep.report import REPORT_JSON, REPORT_MD

pytestmark = pytest.mark.regression

SEEDS = "0-4"
EVAL_EVERY = "10000"


def test_every_preset_reaches_its_threshold_on_seeds_0_to_4(tmp_path: Path) -> None:
    out = Path(os.environ.get("RLVERIFY_REGRESSION_DIR") or tmp_path / "regression")
    argv = ["sweep", "presets", "--seeds", SEEDS, "--eval-every", EVAL_EVERY, "--out", str(out),
            "--no-progress", "--require-threshold"]  # fmt: skip
    if (out / "sweep.json").is_file():
        argv.append("--resume")
    code = main(argv)
    report = json.loads((out / REPORT_JSON).read_text())
    print("\n" + (out / REPORT_MD).read_text(), flush=True)
    below = [
        f"{run['run']} scored {run['eval_mean_return']:.2f} (threshold {run['threshold']:g})"
        for run in report["runs"]
        if not run["reached_threshold"]
    ]
    assert not below, "below the threshold: " + "; ".join(below)
    assert report["unfinished"] == [], f"unfinished runs: {report['unfinished']}"
    assert report["refused"] == [], f"refused runs: {report['refused']}"
    assert len(report["runs"]) == 20
    assert code == 0
