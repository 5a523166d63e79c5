"""Shared test configuration: Hypothesis profiles, the ``verifies`` marker, and the torch-free tier."""

from __future__ import annotations

import importlib.util
import os
import signal

import pytest
from hypothesis import HealthCheck, Phase, settings

settings.register_profile(
    "dev", max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
# Hypothesis' own "ci" profile is derandomised, has no deadline and no example database; keep all of
# that and only allow slow data generation (networks and parameter lists are big draws).
settings.register_profile(
    "ci",
    parent=settings.get_profile("ci"),
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
# Mutation testing only needs to know whether a mutant fails, not its minimal counterexample: no
# shrinking, so that a killed mutant is reported in seconds rather than timing out while shrinking.
settings.register_profile(
    "mutation",
    parent=settings.get_profile("ci"),
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
)
# The version matrix looks for incompatibilities between releases, not for rare counterexamples:
# the ci profile's guarantees with fewer examples, so four extra runs of the fast tier stay cheap.
settings.register_profile("matrix", parent=settings.get_profile("ci"), max_examples=15)
settings.register_profile(
    "thorough",
    max_examples=1000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))

# A shell starts a background job (`cmd &` with no job control: CI scripts, nohup) with SIGINT
# ignored, and an ignored signal stays ignored through exec: the child processes that the Ctrl-C
# tests start would never see their Ctrl-C. A handled signal is reset to the default on exec, so
# handling it here gives every child Python's usual KeyboardInterrupt.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

HAS_TORCH = importlib.util.find_spec("torch") is not None
if HAS_TORCH:
    import torch

    # The tests run tiny tensors: a thread pool only adds hand-off latency (milliseconds per op on a
    # loaded 2-core machine, against microseconds on one thread).
    torch.set_num_threads(1)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    from rlverify.registry import equation_names

    known = set(equation_names())
    skip_torch = pytest.mark.skip(reason="torch is not installed (reference tier)")
    for item in items:
        for marker in item.iter_markers("verifies"):
            if not marker.args:
                raise pytest.UsageError(
                    f"{item.nodeid}: @pytest.mark.verifies needs equation names"
                )
            unknown = [name for name in marker.args if name not in known]
            if unknown:
                raise pytest.UsageError(
                    f"{item.nodeid}: @pytest.mark.verifies names unknown equation(s) {unknown}"
                )
        in_equations = "tests/equations/" in item.nodeid
        exempt = item.nodeid.split("::")[0].endswith("test_isolation.py")
        if in_equations and not exempt and item.get_closest_marker("verifies") is None:
            raise pytest.UsageError(
                f"{item.nodeid}: an equation test must say which equation it verifies"
            )
        if not HAS_TORCH and item.get_closest_marker("needs_torch") is not None:
            item.add_marker(skip_torch)
