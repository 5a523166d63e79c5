"""Benchmark configuration: one thread for torch, and a summary of speed ratios within each group.

Each benchmark records ``extra_info["impl"]`` (``reference``, ``torch``, ``sb3``, …) and ``group``; at the
end the summary prints, per group, each implementation's median time and its ratio to the group's
``baseline`` implementation, measured in the same process.
"""

from __future__ import annotations

import os
from collections import defaultdict
from typing import Any

import pytest


def pytest_configure(config: pytest.Config) -> None:  # noqa: ARG001 (hook signature)
    try:
        import torch
    except ImportError:  # pragma: no cover
        return
    # One thread by default: on a shared 2-core machine it keeps timings comparable between runs.
    # RLVERIFY_BENCH_THREADS=2 measures with torch's thread pool instead.
    torch.set_num_threads(int(os.environ.get("RLVERIFY_BENCH_THREADS", "1")))


def pytest_terminal_summary(
    terminalreporter: Any,
    exitstatus: int,  # noqa: ARG001 (the hook's signature)
    config: pytest.Config,
) -> None:
    session = getattr(config, "_benchmarksession", None)
    if session is None or not session.benchmarks:
        return
    groups: dict[str, dict[str, float]] = defaultdict(dict)
    baselines: dict[str, str] = {}
    for bench in session.benchmarks:
        info = bench.extra_info
        if "impl" not in info or bench.stats is None:
            continue
        groups[bench.group][info["impl"]] = bench.stats.median
        if "baseline" in info:
            baselines[bench.group] = info["baseline"]
    if not groups:
        return
    terminalreporter.section("speed ratios (baseline median / median: > 1 means faster)")
    for group in sorted(groups):
        medians = groups[group]
        baseline = baselines.get(group, "reference")
        parts = []
        for impl, median in sorted(medians.items()):
            ratio = medians[baseline] / median if baseline in medians else float("nan")
            parts.append(f"{impl} {median * 1e6:,.1f} µs ({ratio:.2f}x)")
        terminalreporter.write_line(f"{group}: " + "; ".join(parts))
