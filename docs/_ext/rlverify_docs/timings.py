"""Measure what a user sees of each preset and write ``docs/preset-timings.json``.

``nox -s preset-timings`` runs this: one ``rlverify train ALGO ENV_ID`` of each preset (seed 0,
the preset as shipped, one torch thread, as ``rlverify train`` sets it), then the file with each
run's steps, CPU time, threshold and final evaluation, the machine and the command. The README's
and the docs' tables are copied from the file by hand and ``tests/docs/test_preset_timings.py``
checks each against it. It takes as long as the four runs (minutes on a free core).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

SOURCE = Path(__file__).resolve().parents[2] / "preset-timings.json"
COMMAND = (
    "rlverify train ALGO ENV_ID (seed 0, the preset as shipped); cpu_seconds is the run's "
    "summary.json train_cpu_seconds, rounded, and seed_0_scored its final evaluation (mean ± "
    "standard deviation of 20 greedy episodes, reset seeds 10000-10019)"
)

# Runs one training command (its argument list) to the end; ``subprocess.run`` by default.
Runner = Callable[[list[str]], object]


def _minus(text: str) -> str:
    return text.replace("-", "−")


def entry(summary: dict[str, Any]) -> dict[str, Any]:
    """One preset's row of the file, from its run's ``summary.json``."""
    threshold = summary["threshold"]
    return {
        "agent": str(summary["algo"]).upper(),
        "env_id": summary["env_id"],
        "steps": summary["total_timesteps"],
        "cpu_seconds": round(summary["train_cpu_seconds"]),
        "threshold": int(threshold) if float(threshold).is_integer() else threshold,
        "seed_0_scored": _minus(
            f"{summary['eval_mean_return']:.2f} ± {summary['eval_std_return']:.2f}"
        ),
    }


def machine() -> str:
    """The kind of machine, as one line: cores, processor, system."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text("utf-8").splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()}-core {model}, {platform.system()}, one torch thread"


def measure(
    presets: Sequence[tuple[str, str]], folder: Path, run: Runner | None = None
) -> dict[str, Any]:
    """Train each (algo, env id) preset once into ``folder`` and gather the file's contents."""
    runner: Runner = run or (lambda argv: subprocess.run(argv, check=True))
    rows = []
    for algo, env_id in presets:
        out = folder / f"{algo}-{env_id}"
        runner(
            ["rlverify", "train", algo, env_id, "--seed", "0", "--out", str(out), "--no-progress"]
        )
        rows.append(entry(json.loads((out / "summary.json").read_text("utf-8"))))
    return {"machine": machine(), "command": COMMAND, "presets": rows}


def main(argv: Sequence[str] | None = None, run: Runner | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=SOURCE, help="the JSON file to write")
    args = parser.parse_args(argv)
    from rlverify.agents.presets import THRESHOLDS

    with tempfile.TemporaryDirectory() as folder:
        data = measure(list(THRESHOLDS), Path(folder), run)
    args.out.write_text(json.dumps(data, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    print(f"wrote {args.out}; copy its figures into the README's and the docs' tables")
    return 0


if __name__ == "__main__":
    sys.exit(main())
