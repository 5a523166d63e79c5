"""A sampler draws from the ``rng`` it is given, never from a global generator: one that does is
not reproducible from its seed and shifts every other user of that generator. The kit names it
(``draws_from_global_generator``), on both backends and through ``rlverify check``."""

from __future__ import annotations

import random
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rlverify.testing import EquationMismatch, check_equation


def numpy_global(q_values: np.ndarray, *, epsilon: float, rng: np.random.Generator) -> np.ndarray:
    """The right distribution, drawn from NumPy's legacy global generator."""
    explore = np.random.random(q_values.shape[0]) < epsilon  # noqa: NPY002
    picks = np.random.randint(0, q_values.shape[1], q_values.shape[0])  # noqa: NPY002
    return np.where(explore, picks, q_values.argmax(1))


def python_global(q_values: np.ndarray, *, epsilon: float, rng: np.random.Generator) -> np.ndarray:
    n = q_values.shape[1]
    return np.array(
        [random.randrange(n) if random.random() < epsilon else row.argmax() for row in q_values]
    )


@pytest.mark.parametrize(
    ("implementation", "generator"),
    [(numpy_global, "NumPy's np.random"), (python_global, "Python's random")],
)
def test_a_numpy_sampler_that_ignores_its_rng_is_named(
    implementation: object, generator: str
) -> None:
    with pytest.raises(EquationMismatch) as caught:
        check_equation("epsilon_greedy", implementation, backend="numpy", max_examples=30)  # type: ignore[arg-type]
    assert caught.value.bugs[0] == "draws_from_global_generator"
    assert f"it drew from {generator} global generator" in str(caught.value)


TORCH_GLOBAL = """
import torch

def epsilon_greedy(q_values, *, epsilon, rng):
    explore = torch.rand(q_values.shape[0]) < epsilon
    picks = torch.randint(0, q_values.shape[1], (q_values.shape[0],))
    return torch.where(explore, picks, q_values.argmax(1))
"""


@pytest.mark.needs_torch
def test_a_torch_sampler_that_ignores_its_rng_is_named() -> None:
    pytest.importorskip("torch")
    namespace: dict[str, object] = {}
    exec(TORCH_GLOBAL, namespace)
    with pytest.raises(EquationMismatch) as caught:
        check_equation("epsilon_greedy", namespace["epsilon_greedy"], max_examples=30)  # type: ignore[arg-type]
    assert caught.value.bugs[0] == "draws_from_global_generator"
    assert "it drew from torch's default global generator" in str(caught.value)


@pytest.mark.needs_torch
def test_the_check_says_it_checked_the_generators() -> None:
    pytest.importorskip("torch")
    from rlverify.torch import epsilon_greedy

    report = check_equation("epsilon_greedy", epsilon_greedy, max_examples=10)
    assert "random numbers drawn from rng alone" in str(report)


@pytest.mark.slow
@pytest.mark.needs_torch
def test_rlverify_check_names_it_too(tmp_path: Path) -> None:
    """The verdict is the parent's: the child's draws from the global generators are sent back
    and repeated in the parent, where the kit sees them."""
    import subprocess

    pytest.importorskip("torch")
    module = tmp_path / "student.py"
    module.write_text(textwrap.dedent(TORCH_GLOBAL))
    done = subprocess.run(
        [sys.executable, "-m", "rlverify", "check", f"{module}:epsilon_greedy", "--equation",
         "epsilon_greedy", "--examples", "20"],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 1, done.stdout + done.stderr
    assert "[draws_from_global_generator]" in done.stdout
