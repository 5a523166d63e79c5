"""The global random generators a function draws from when it ignores the ``rng`` it is given:
their states, and the names of those a call moved. Shared by the kit's runner and the child of
``rlverify check`` (which imports nothing heavier than NumPy)."""

from __future__ import annotations

import random
import sys
from typing import Any

import numpy as np

NAMES = {
    "random": "Python's random",
    "numpy": "NumPy's np.random",
    "torch": "torch's default",
}
"""Each generator's key, and its name in a report."""


def states() -> dict[str, Any]:
    """Each global generator's state (torch's only where torch is imported), as a value equal
    only to the same state. Taken before and after every call of a sampler (thousands in one
    check), so nothing is formatted: Python's state is its tuple, NumPy's its key's bytes and the
    rest of its tuple."""
    legacy: Any = np.random.get_state(legacy=True)  # noqa: NPY002 - the legacy global generator itself
    found: dict[str, Any] = {
        "random": random.getstate(),
        "numpy": (legacy[1].tobytes(), *legacy[2:]),
    }
    if "torch" in sys.modules:
        import torch

        found["torch"] = torch.random.get_rng_state().numpy().tobytes()
    return found


def moved(before: dict[str, Any]) -> list[str]:
    """The keys of the generators whose state differs from ``before``."""
    return [name for name, state in states().items() if before.get(name) != state]
