"""The kit's NumPy backend runs without torch, so the reference tier can use it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from numpy.typing import NDArray

import rlverify.reference
from rlverify.testing import EquationMismatch, check_equation


def test_numpy_checks_never_import_torch() -> None:
    """``import rlverify.testing`` and a NumPy check of every registered equation load no torch
    module: the base tier (``pip install rlverify``) has the kit's NumPy backend."""
    code = (
        "import sys\n"
        "import rlverify.testing\n"
        "import rlverify.reference as r\n"
        "from rlverify.registry import equation_names\n"
        "from rlverify.testing import check_equation\n"
        "assert 'torch' not in sys.modules, 'importing the kit imported torch'\n"
        "for name in equation_names():\n"
        "    check_equation(name, getattr(r, name), backend='numpy', max_examples=5)\n"
        "loaded = sorted(m for m in sys.modules if m == 'torch' or m.startswith('torch.'))\n"
        "assert not loaded, f'the NumPy backend imported {loaded}'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_numpy_bug_is_caught_without_torch() -> None:
    def target_without_mask(
        reward: NDArray[np.float64],
        next_q_values: NDArray[np.float64],
        terminated: NDArray[np.bool_],
        *,
        gamma: float,
    ) -> NDArray[np.float64]:
        return np.asarray(reward + gamma * next_q_values.max(axis=1), dtype=np.float64)

    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", target_without_mask, backend="numpy", max_examples=30)
    assert caught.value.bugs == ("no_terminal_mask",)
    assert caught.value.dtype == "float64"


def test_the_reference_passes_its_own_check() -> None:
    report = check_equation(
        "q_learning_update", rlverify.reference.q_learning_update, backend="numpy", max_examples=10
    )
    assert report.dtypes == ("float64",)


def test_a_numpy_update_may_write_in_place_and_return_its_target() -> None:
    def in_place_and_returned(
        target: list[NDArray[np.float64]], online: list[NDArray[np.float64]], *, tau: float
    ) -> list[NDArray[np.float64]]:
        for t, o in zip(target, online, strict=True):
            t += tau * (o - t)
        return target

    check_equation("soft_update", in_place_and_returned, backend="numpy", max_examples=20)


def test_a_numpy_hard_update_that_returns_the_online_arrays_is_named() -> None:
    """``return online``: the values are right, but the target *is* the online network (one
    memory), the classic bug that a hard update exists to avoid; the kit refuses a result that
    shares memory with an input other than the target it may write into."""

    def returns_online(
        target: list[NDArray[np.float64]], online: list[NDArray[np.float64]]
    ) -> list[NDArray[np.float64]]:
        return online

    with pytest.raises(EquationMismatch) as caught:
        check_equation("hard_update", returns_online, backend="numpy", max_examples=10)
    assert caught.value.bugs[0] == "result_aliases_input"
    assert "its result shares memory with online" in str(caught.value)


def test_the_report_says_results_share_no_memory_with_the_inputs() -> None:
    report = check_equation(
        "hard_update", rlverify.reference.hard_update, backend="numpy", max_examples=5
    )
    assert "results that share no memory with the inputs" in report.checks
