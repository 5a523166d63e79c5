"""check_equation on correct code (no false alarm) and the parts of its contract one bug at a time."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest
from hypothesis import settings

pytest.importorskip("torch")

import torch
import torch.nn.functional as F  # noqa: N812

import rlverify.reference
import rlverify.torch
from rlverify.errors import ConfigError
from rlverify.registry import EQUATIONS, Equation
from rlverify.testing import CheckReport, EquationMismatch, check_equation
from tests.testing import independent

pytestmark = pytest.mark.needs_torch

Tensor = torch.Tensor


def _examples() -> int:
    """Examples per dtype for correct code: the thorough profile's 1000 (the false-alarm run), and
    20 in the fast tier, where rlverify's own cross-checks already run at the profile's count."""
    assert settings.default is not None
    profile = int(settings.default.max_examples)
    return profile if profile >= 200 else 20


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["torch", "numpy"])
@pytest.mark.parametrize("equation", EQUATIONS, ids=lambda e: e.name)
def test_rlverify_own_implementations_pass(equation: Equation, backend: str) -> None:
    """No false alarm on rlverify.torch and rlverify.reference, at the profile's example count."""
    implementation = getattr(
        rlverify.torch if backend == "torch" else rlverify.reference, equation.name
    )
    report = check_equation(
        equation.name,
        implementation,
        backend=backend,  # type: ignore[arg-type]
        max_examples=_examples(),
    )
    assert report.equation == equation.name
    assert report.examples >= _examples()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(independent.TORCH))
def test_independent_torch_implementations_pass(name: str) -> None:
    """No false alarm on correct code written in another style than rlverify's own."""
    check_equation(name, independent.TORCH[name], max_examples=_examples())


@pytest.mark.parametrize("name", sorted(independent.NUMPY))
def test_independent_numpy_implementations_pass(name: str) -> None:
    """The NumPy backend; an in-place NumPy soft update (returning None) is accepted."""
    check_equation(name, independent.NUMPY[name], backend="numpy", max_examples=_examples())


def test_the_report_says_what_was_checked() -> None:
    report = check_equation("dqn_loss", rlverify.torch.dqn_loss, max_examples=10)
    assert isinstance(report, CheckReport)
    assert report.dtypes == ("float32", "float64")
    assert report.examples == 20
    assert "no gradient into target" in report.checks
    assert "gradient w.r.t. q_values" in report.checks
    assert "dqn_loss (torch, float32, float64): agrees with the reference on 20 examples" in str(
        report
    )


def test_dtypes_can_be_restricted() -> None:
    report = check_equation(
        "soft_update", rlverify.torch.soft_update, max_examples=10, dtypes=["float64"]
    )
    assert report.dtypes == ("float64",)


# --- the counterexample ---------------------------------------------------------------------------


def no_terminal_mask(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    with torch.no_grad():
        return reward + gamma * next_q_values.max(dim=1).values


def test_the_counterexample_is_shrunk_to_the_bug() -> None:
    """The minimal input is one terminal transition with γ = 1 and one action worth 1: the smallest
    input where a missing (1 − d) shows."""
    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", no_terminal_mask, max_examples=50)
    mismatch = caught.value
    case = mismatch.case
    assert case["reward"].tolist() == [0.0]
    assert case["terminated"].tolist() == [True]
    assert case["gamma"] == 1.0
    assert case["next_q_values"].tolist() == [[1.0]]
    assert mismatch.expected is not None
    assert mismatch.got is not None
    assert mismatch.expected[0].tolist() == [0.0]
    assert mismatch.got[0].tolist() == [1.0]
    assert mismatch.bugs == ("no_terminal_mask",)
    assert mismatch.dtype == "float32"
    assert 0 < mismatch.seconds_to_counterexample <= mismatch.seconds
    assert isinstance(mismatch, AssertionError)
    report = mismatch.report()
    for line in (
        "terminated    = [ True]",
        "expected: [0.]",
        "got:      [1.]",
        "[no_terminal_mask]",
    ):
        assert line in report


def test_a_wrong_value_is_reported_before_a_broken_contract() -> None:
    """Code with two bugs (no mask, no no_grad): the wrong value is what the user sees first."""

    def two_bugs(
        reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
    ) -> Tensor:
        return reward + gamma * next_q_values.max(dim=1).values

    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", two_bugs, max_examples=50, hazards="fail")
    assert caught.value.bugs == ("no_terminal_mask",)
    assert caught.value.also_broke is not None
    assert caught.value.also_broke.startswith("[target_with_gradient] computes the target with")
    assert "run the check again after fixing the values" in str(caught.value)


def test_each_distinct_failure_is_reported_on_its_own_minimal_input() -> None:
    """Code wrong in shape at B = 1 and in value at B ≥ 3 is reported both ways, each failure shrunk
    on its own: the wrong value at a batch of three, the lost batch dimension at a batch of one."""

    def two_bugs(
        reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
    ) -> Tensor:
        y = rlverify.torch.dqn_td_target(reward, next_q_values, terminated, gamma=gamma)
        if y.shape[0] == 1:
            return y.squeeze()
        return y + 1 if y.shape[0] >= 3 else y

    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", two_bugs, max_examples=100)
    mismatch = caught.value
    assert [failure.kind for failure in mismatch.failures] == ["value", "shape"]
    value, shape = mismatch.failures
    assert value.case["reward"].shape == (3,)
    assert shape.case["reward"].shape == (1,)
    assert "batch_of_one" in {d.bug for d in shape.diagnosis}
    report = str(mismatch)
    assert "Failure 1 of 2: max abs error" in report
    assert "Failure 2 of 2: the result has shape [], the contract's is [1]" in report


def test_an_unexplained_failure_says_so() -> None:
    def off_by_one(
        reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
    ) -> Tensor:
        return rlverify.torch.dqn_td_target(reward, next_q_values, terminated, gamma=gamma) + 1

    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", off_by_one, max_examples=20)
    assert caught.value.bugs == ()
    assert "no known bug of this equation explains" in str(caught.value)


def test_a_crash_is_a_failure_with_the_input_that_crashes() -> None:
    def needs_two(
        reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
    ) -> Tensor:
        if reward.shape[0] < 2:
            raise RuntimeError("batch too small")
        return rlverify.torch.dqn_td_target(reward, next_q_values, terminated, gamma=gamma)

    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", needs_two, max_examples=20)
    assert caught.value.bugs == ("crash",)
    assert caught.value.case["reward"].shape == (1,)
    assert "RuntimeError: batch too small" in caught.value.problem


def test_nondeterministic_code_is_reported() -> None:
    calls = {"n": 0}

    def sometimes(
        reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
    ) -> Tensor:
        calls["n"] += 1
        y = rlverify.torch.dqn_td_target(reward, next_q_values, terminated, gamma=gamma)
        return y + 1 if calls["n"] == 3 else y

    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", sometimes, max_examples=20)
    assert "nondeterministic" in caught.value.bugs


# --- the contract, one clause at a time -----------------------------------------------------------


@pytest.mark.slow
def test_critics_are_fed_in_both_layouts() -> None:
    """A target that only works with [B, 1] critics (.squeeze(1)) fails on a [B] critic."""
    seen: set[tuple[int, ...]] = set()

    def column_only(
        reward: Tensor,
        next_state: Tensor,
        terminated: Tensor,
        *,
        target_actor: Any,
        target_critic: Any,
        gamma: float,
    ) -> Tensor:
        with torch.no_grad():
            q: Tensor = target_critic(next_state, target_actor(next_state))
            seen.add(tuple(q.shape[1:]))
            return reward + gamma * (~terminated) * q.squeeze(1)

    with pytest.raises(EquationMismatch) as caught:
        check_equation("ddpg_critic_target", column_only, max_examples=50)
    assert seen == {(), (1,)}
    assert caught.value.layout == "[B]"
    assert caught.value.bugs == ("crash",)


def test_a_numpy_implementation_may_not_modify_its_input() -> None:
    def overwrites(
        q_table: Any, state: Any, action: Any, reward: Any, next_state: Any, terminated: Any,
        *, alpha: float, gamma: float,
    ) -> Any:  # fmt: skip
        Q = q_table  # the caller's array
        for s, a, r, s2, d in zip(
            np.ravel(state), np.ravel(action), np.ravel(reward), np.ravel(next_state),
            np.ravel(terminated), strict=True,
        ):  # fmt: skip
            Q[s, a] += alpha * (r + gamma * (1 - d) * Q[s2].max() - Q[s, a])
        return Q

    with pytest.raises(EquationMismatch) as caught:
        check_equation("q_learning_update", overwrites, backend="numpy", max_examples=50)
    # The same mistake shows two ways: the table written, and (where an example leaves its values
    # alone, which the shrinker prefers) the caller's table returned as the result.
    assert caught.value.bugs in (("modifies_input",), ("result_aliases_input",))
    assert "q_table" in caught.value.problem


def test_a_torch_target_update_must_write_in_place() -> None:
    """Returning the right new tensors is not enough on torch: the target's tensors must change."""

    def returns_new(
        target: Sequence[Tensor], online: Sequence[Tensor], *, tau: float
    ) -> list[Tensor]:
        return [tau * o + (1 - tau) * t for t, o in zip(target, online, strict=True)]

    with pytest.raises(EquationMismatch) as caught:
        check_equation("soft_update", returns_new, max_examples=50)
    assert caught.value.bugs[0] == "target_not_updated"


def test_the_actor_loss_gradient_is_checked() -> None:
    """The right value with a wrong gradient: the critic's part of the graph cut by .data."""

    def value_only(states: Tensor, *, actor: Any, critic: Any) -> Tensor:
        values: Tensor = critic(states, actor(states).data)
        return -values.mean()

    with pytest.raises(EquationMismatch) as caught:
        check_equation("actor_loss", value_only, max_examples=30)
    assert caught.value.bugs == ("no_gradient",)


def test_the_right_loss_with_a_wrong_gradient_is_caught() -> None:
    """The value of the mean squared error with half its gradient (a detached term in the sum)."""

    def half_gradient(q_values: Tensor, target: Tensor) -> Tensor:
        error = q_values - target.detach()
        return (error * error.detach()).mean()

    with pytest.raises(EquationMismatch) as caught:
        check_equation("critic_loss", half_gradient, max_examples=30)
    assert caught.value.bugs == ("wrong_gradient",)
    assert "d result / d q_values: expected" in caught.value.problem


def test_a_loss_returned_as_a_float_has_no_gradient() -> None:
    def as_float(q_values: Tensor, target: Tensor) -> float:
        return float(((q_values - target) ** 2).mean())

    with pytest.raises(EquationMismatch) as caught:
        check_equation("critic_loss", as_float, max_examples=30)
    assert caught.value.bugs == ("no_gradient",)


def test_torch_runs_single_threaded_while_checking_and_is_restored() -> None:
    threads = torch.get_num_threads()
    seen = []

    def spy(target: Sequence[Tensor], online: Sequence[Tensor]) -> None:
        seen.append(torch.get_num_threads())
        rlverify.torch.hard_update(target, online)

    check_equation("hard_update", spy, max_examples=5)
    assert set(seen) == {1}
    assert torch.get_num_threads() == threads


# --- errors -------------------------------------------------------------------------------------


def test_an_unknown_equation_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="no equation named 'dqn_target'; known: actor_loss"):
        check_equation("dqn_target", rlverify.torch.dqn_td_target)


def test_an_unknown_backend_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="backend must be 'torch' or 'numpy', got 'jax'"):
        check_equation("dqn_td_target", rlverify.torch.dqn_td_target, backend="jax")  # type: ignore[arg-type]


def test_a_non_callable_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="must be callable, got int"):
        check_equation("dqn_td_target", 3)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "first",
    [
        "rlverify.testing",
        "rlverify.testing.equation.check",
        "rlverify.testing._core",
        "rlverify.testing.equation.runner",
        "rlverify.registry",
        "rlverify.registry.equations.dqn",
        "rlverify.registry.record",
        "rlverify.testing.strategies",
        "rlverify.registry.bugs",
        "rlverify.verify",
    ],
)
def test_any_module_can_be_imported_first(first: str) -> None:
    """Each module of the registry and the kit imports cleanly on its own, before any other, and
    then the rest import too: the layers run one way, so no order meets a partly initialised
    module. None of them imports torch."""
    code = (
        "import importlib, sys\n"
        f"importlib.import_module({first!r})\n"
        "from rlverify.testing.equation.check import check_equation\n"
        "from rlverify.testing import EquationMismatch, check_equation as again\n"
        "from rlverify.registry import EQUATIONS, get_equation\n"
        "import rlverify.registry, rlverify.testing.strategies\n"
        "assert check_equation is again and issubclass(EquationMismatch, AssertionError)\n"
        "assert get_equation('dqn_loss') in EQUATIONS\n"
        "assert 'torch' not in sys.modules, 'torch imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --- how the report reads -------------------------------------------------------------------------


def test_the_report_writes_the_formula_in_unicode_not_latex() -> None:
    def off_by_one(
        reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
    ) -> Tensor:
        return rlverify.torch.dqn_td_target(reward, next_q_values, terminated, gamma=gamma) + 1

    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", off_by_one, max_examples=20)
    formula_line = str(caught.value).splitlines()[1]
    assert "γ" in formula_line and "max" in formula_line
    assert "\\" not in formula_line and "{" not in formula_line


def test_a_crash_hint_points_up_to_the_minimal_input_and_fits_the_error() -> None:
    def shape_crash(
        reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
    ) -> Tensor:
        reward.view(2, -1)  # torch's own shape error when B is odd
        return rlverify.torch.dqn_td_target(reward, next_q_values, terminated, gamma=gamma)

    def dtype_crash(
        reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
    ) -> Tensor:
        best = next_q_values.gather(1, next_q_values.argmax(1, keepdim=True).float())
        return reward + gamma * (~terminated) * best.squeeze(1)  # torch's own dtype error above

    with pytest.raises(EquationMismatch) as shape:
        check_equation("dqn_td_target", shape_crash, max_examples=20)
    with pytest.raises(EquationMismatch) as dtype:
        check_equation("dqn_td_target", dtype_crash, max_examples=20)
    for report in (str(shape.value), str(dtype.value)):
        assert report.index("Minimal failing input:") < report.index("fix: ")
        assert "above" in report and "below" not in report
    assert "size of one" in str(shape.value)
    assert "size of one" not in str(dtype.value) and "dtype" in str(dtype.value).split("fix: ")[1]


def _loss_without_detach(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    """The idiom everyone writes: the target comes from torch.no_grad() upstream."""
    return F.mse_loss(q_values.gather(1, action[:, None]).squeeze(1), target)


def _target_without_no_grad(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    """Right where the caller wraps it in torch.no_grad(), or its loss detaches the target."""
    return reward + gamma * (1 - terminated.float()) * next_q_values.max(dim=1).values


@pytest.mark.parametrize(
    ("name", "implementation", "hazard"),
    [
        ("dqn_loss", _loss_without_detach, "gradient_into_target"),
        ("dqn_td_target", _target_without_no_grad, "target_with_gradient"),
    ],
)
def test_a_hazard_harmless_in_context_is_a_warning_with_its_reason(
    name: str, implementation: Callable[..., Tensor], hazard: str
) -> None:
    """Correct, idiomatic code is not a failure out of context: the report warns, says why it may
    be harmless, and hazards="fail" still fails on it."""
    report = check_equation(name, implementation, max_examples=20)
    assert [w.bug for w in report.warnings] == [hazard]
    assert "torch.no_grad() upstream" in report.warnings[0].evidence
    assert f"Warning [{hazard}]" in str(report)
    with pytest.raises(EquationMismatch) as caught:
        check_equation(name, implementation, max_examples=20, hazards="fail")
    assert caught.value.bugs == (hazard,)


def test_a_correct_implementation_has_no_warnings() -> None:
    report = check_equation("dqn_loss", rlverify.torch.dqn_loss, max_examples=20)
    assert report.warnings == ()


def test_hazards_is_checked() -> None:
    with pytest.raises(ConfigError, match="hazards must be 'warn' or 'fail', got 'ignore'"):
        check_equation("dqn_loss", rlverify.torch.dqn_loss, hazards="ignore")  # type: ignore[arg-type]


def test_a_mismatch_at_rounding_level_prints_every_digit() -> None:
    """Expected and got that agree to 6 digits are printed in full: the user sees the difference
    (0.30000000000000004 against 0.3), not two equal-looking numbers."""
    from rlverify.registry import get_equation
    from rlverify.testing.equation.formatting import format_failure
    from rlverify.testing.equation.results import Failure

    equation = get_equation("dqn_td_target")
    case = {"reward": np.array([0.1]), "gamma": 0.99}
    near = Failure("value", "", case, None, [np.array([0.1 + 0.2])], [np.array([0.3])], ())
    lines = format_failure(equation, near)
    assert "expected: [0.30000000000000004]" in lines
    assert "got:      [0.3]" in lines
    assert "(every digit printed: the two differ beyond the sixth)" in lines
    far = Failure("value", "", case, None, [np.array([0.3])], [np.array([0.5])], ())
    assert "expected: [0.3]" in format_failure(equation, far)


def test_a_signature_that_differs_is_reported_before_any_value_with_the_adapter() -> None:
    """Parameters in another order are a signature problem, said first, with the two-line adapter
    (the adapter it prints, applied, passes): not a crash about shapes of one."""
    calls = []

    def td_target(rewards: Tensor, dones: Tensor, next_q: Tensor, *, gamma: float) -> Tensor:
        calls.append(1)
        with torch.no_grad():
            return rewards + gamma * (1 - dones.float()) * next_q.max(dim=1).values

    with pytest.raises(EquationMismatch) as caught:
        check_equation("dqn_td_target", td_target, max_examples=20)
    assert calls == []
    assert caught.value.bugs == ("signature",)
    report = str(caught.value)
    assert (
        "your function takes (rewards, dones, next_q, gamma); the contract is (reward, " in report
    )
    assert "next_q_values, terminated, *, gamma)" in report
    adapter = report.split("An adapter:\n", 1)[1]
    assert adapter.splitlines() == [
        "    def adapter(reward, next_q_values, terminated, *, gamma):",
        "        return td_target(reward, terminated, next_q_values, gamma=gamma)",
    ]
    namespace: dict[str, Any] = {"td_target": td_target}
    exec(textwrap.dedent(adapter), namespace)
    check_equation("dqn_td_target", namespace["adapter"], max_examples=20)


# --- the watch on in-place writes (torch.overrides.TorchFunctionMode, not in torch's __all__) ------


def test_the_write_watch_passes_its_self_check_on_this_torch() -> None:
    from rlverify.testing._core import writes

    writes._WATCH_WORKS.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert writes.writes_can_be_watched()


@pytest.mark.slow
def test_a_write_watch_that_fails_its_self_check_warns_and_the_values_still_decide(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import torch.overrides

    from rlverify.testing._core import writes
    from tests.testing.catalogue import soft_mixes_target_with_itself

    class Blind:  # a function mode whose hook is never called: it sees no write
        def __enter__(self) -> Blind:
            return self

        def __exit__(self, *exc: object) -> None:
            return None

    monkeypatch.setattr(torch.overrides, "TorchFunctionMode", Blind)
    monkeypatch.setattr(writes, "_WATCH_WORKS", [])
    with pytest.warns(RuntimeWarning, match="cannot watch in-place writes"):
        assert not writes.writes_can_be_watched()
    assert writes.WriteWatch.on([torch.zeros(2)]) is None
    check_equation("soft_update", rlverify.torch.soft_update, max_examples=20)  # no false alarm
    with pytest.raises(EquationMismatch) as caught:  # still a failure, by its values
        check_equation("soft_update", soft_mixes_target_with_itself, max_examples=20)
    assert "target_mixed_with_itself" not in caught.value.bugs


# --- the false-alarm run (tools/false_alarms.py, nox -s false_alarms) ----------------------------


def test_the_false_alarm_run_checks_correct_code_and_counts_no_alarm(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The script behind ``nox -s false_alarms`` runs: here on one equation's two implementations
    at a few examples (the session runs every correct implementation at 1000)."""
    from tools import false_alarms

    status = false_alarms.main(
        ["--only", "functions", "--examples", "10", "--match", "rlverify.torch.dqn_td_target"]
    )
    out = capsys.readouterr().out
    assert status == 0
    assert "rlverify.torch.dqn_td_target: ok" in out
    assert "0 false alarms in 1 checks of correct code" in out
