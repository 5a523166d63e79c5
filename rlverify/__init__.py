"""rlverify: verified reinforcement-learning building blocks.

Every equation of the DQN/DDPG handout is one function written twice: :mod:`rlverify.reference` (NumPy,
float64, reads like the formula) and :mod:`rlverify.torch` (vectorised, any device). The registry
:mod:`rlverify.registry` ties each pair to its formula and its Hypothesis cross-check.

The top-level names load lazily, so ``import rlverify.reference`` never pulls in torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from rlverify._version import __version__

if TYPE_CHECKING:
    from rlverify.agents import DDPG, DQN, SAC
    from rlverify.registry import EQUATIONS, Equation, get_equation
    from rlverify.testing import EquationMismatch, check_equation

_LAZY = {
    "DQN": "rlverify.agents",
    "DDPG": "rlverify.agents",
    "SAC": "rlverify.agents",
    "EQUATIONS": "rlverify.registry",
    "Equation": "rlverify.registry",
    "get_equation": "rlverify.registry",
    "check_equation": "rlverify.testing",
    "EquationMismatch": "rlverify.testing",
}

__all__ = [
    "DDPG",
    "DQN",
    "EQUATIONS",
    "SAC",
    "Equation",
    "EquationMismatch",
    "__version__",
    "check_equation",
    "get_equation",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rlverify' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
