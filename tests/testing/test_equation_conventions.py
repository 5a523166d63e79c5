"""check_equation in other libraries' layouts: ``conventions=Conventions(...)``, the type
check_update takes.

Code written to Stable-Baselines3's ``[B, 1]`` columns with float dones, to a ``done_mask = 1 − d``
buffer or to Tianshou's module-taking target updates is right in its own layout: with the option it
passes, without it it fails with a report that names the option, and a real bug is still caught
(and named) under each layout.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
import torch
import torch.nn.functional as F  # noqa: N812 (the name everyone writes)
from torch import Tensor, nn

from rlverify.errors import ConfigError
from rlverify.testing import Conventions, EquationMismatch, check_equation

SB3 = Conventions(columns=True, flags="float")
MASK = Conventions(flags="float", done_mask=True)
MODULES = Conventions(modules=True)
EXAMPLES = 60


def _fails(name: str, implementation: Callable[..., Any], **options: Any) -> EquationMismatch:
    with pytest.raises(EquationMismatch) as caught:
        check_equation(name, implementation, max_examples=EXAMPLES, **options)
    return caught.value


# --- [B, 1] columns, float dones (Stable-Baselines3's buffers) ------------------------------------


def sb3_target(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    """SB3's DQN: every per-transition value a [B, 1] column, dones as floats."""
    with torch.no_grad():
        next_q = next_q_values.max(dim=1, keepdim=True).values
        return reward + (1 - terminated) * gamma * next_q


def sb3_target_no_mask(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    del terminated
    with torch.no_grad():
        return reward + gamma * next_q_values.max(dim=1, keepdim=True).values


def sb3_loss(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    """SB3's DQN loss: actions and targets as [B, 1] columns."""
    return F.mse_loss(q_values.gather(1, action), target.detach())


def sb3_loss_summed(q_values: Tensor, action: Tensor, target: Tensor) -> Tensor:
    return F.mse_loss(q_values.gather(1, action), target.detach(), reduction="sum")


def test_a_column_target_passes_with_the_columns_option() -> None:
    """SB3's [B, 1] target with float dones agrees with the reference when the kit feeds it
    columns and float flags (and reads its [B, 1] result as [B])."""
    report = check_equation("dqn_td_target", sb3_target, max_examples=EXAMPLES, conventions=SB3)
    assert report.examples >= EXAMPLES


def test_a_column_target_fails_without_the_option_and_the_report_names_it() -> None:
    """In rlverify's layout the same code meets [B] rewards, broadcasts to [B, B] (or cannot
    subtract a bool): it fails, and the report says which option makes its inputs pass."""
    error = _fails("dqn_td_target", sb3_target)
    assert error.suggested == SB3
    assert "conventions=Conventions(columns=True, flags='float')" in str(error)


@pytest.mark.slow
def test_a_real_bug_is_still_caught_and_named_under_columns() -> None:
    """The missing (1 − d) is a bug in any layout."""
    error = _fails("dqn_td_target", sb3_target_no_mask, conventions=SB3)
    assert error.bugs[0] == "no_terminal_mask"
    assert error.suggested is None


@pytest.mark.slow
def test_a_column_loss_passes_with_the_option_and_a_summed_one_fails_named() -> None:
    """SB3's gather over [B, 1] actions against a [B, 1] target is the mean squared TD error; a
    sum instead of the mean is still named."""
    check_equation(
        "dqn_loss", sb3_loss, max_examples=EXAMPLES, conventions=Conventions(columns=True)
    )
    error = _fails("dqn_loss", sb3_loss_summed, conventions=Conventions(columns=True))
    assert "sum_instead_of_mean" in error.bugs


def test_columns_fit_the_critic_loss_too() -> None:
    """The DDPG critic loss on [B, 1] values and targets, as SB3's TD3 computes it."""

    def loss(q_values: Tensor, target: Tensor) -> Tensor:
        assert q_values.shape == target.shape == (q_values.shape[0], 1)
        return F.mse_loss(q_values, target.detach())

    check_equation(
        "critic_loss", loss, max_examples=EXAMPLES, conventions=Conventions(columns=True)
    )


# --- done_mask = 1 − d ----------------------------------------------------------------------------


def mask_target(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    """A buffer that stores done_mask = 1 − d (float): the target multiplies by the mask."""
    done_mask = terminated
    with torch.no_grad():
        return reward + gamma * done_mask * next_q_values.max(dim=1).values


def mask_target_inverted_again(
    reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
) -> Tensor:
    """The shipped bug: (1 − done_mask) where done_mask is already 1 − d."""
    done_mask = terminated
    with torch.no_grad():
        return reward + gamma * (1 - done_mask) * next_q_values.max(dim=1).values


@pytest.mark.slow
def test_a_done_mask_target_passes_with_the_option() -> None:
    """γ·mask·max Q′ with mask = 1 − d is the reference target."""
    check_equation("dqn_td_target", mask_target, max_examples=EXAMPLES, conventions=MASK)


def test_a_done_mask_target_fails_without_the_option_and_the_report_names_it() -> None:
    """Fed terminated itself, the mask code bootstraps exactly where it must not: it fails, and
    the failing inputs pass as a done mask, which the report says."""
    error = _fails("dqn_td_target", mask_target)
    assert error.suggested is not None and error.suggested.done_mask
    assert "done_mask=True" in str(error)


def test_a_mask_inverted_twice_is_caught_and_named_under_the_done_mask_layout() -> None:
    """Under done_mask the kit's reference still holds: 1 − mask is the terminal flag itself,
    the inverted-mask bug."""
    error = _fails("dqn_td_target", mask_target_inverted_again, conventions=MASK)
    assert error.bugs[0] == "inverted_terminal_mask"


def test_int_flags_reach_the_implementation_as_int64() -> None:
    """flags='int' hands terminated over as int64 0/1 (the check would crash on a bool)."""
    seen: list[torch.dtype] = []

    def target(
        reward: Tensor, next_q_values: Tensor, terminated: Tensor, *, gamma: float
    ) -> Tensor:
        seen.append(terminated.dtype)
        with torch.no_grad():
            return reward + gamma * (1 - terminated) * next_q_values.max(dim=1).values

    check_equation("dqn_td_target", target, max_examples=10, conventions=Conventions(flags="int"))
    assert set(seen) == {torch.int64}


# --- modules for target updates (Tianshou's polyak_parameter_update) ------------------------------


def module_soft_update(target: nn.Module, online: nn.Module, *, tau: float) -> None:
    """Tianshou's form: modules, target first, written through .data."""
    for t, o in zip(target.parameters(), online.parameters(), strict=True):
        t.data.copy_(tau * o.data + (1 - tau) * t.data)


def module_soft_update_swapped(target: nn.Module, online: nn.Module, *, tau: float) -> None:
    for t, o in zip(target.parameters(), online.parameters(), strict=True):
        t.data.copy_((1 - tau) * o.data + tau * t.data)


def module_hard_update(target: nn.Module, online: nn.Module) -> None:
    target.load_state_dict(online.state_dict())


@pytest.mark.slow
def test_a_module_target_update_passes_with_the_option() -> None:
    """Modules whose parameters share the kit's tensors: an update through them is judged on the
    tensors."""
    check_equation("soft_update", module_soft_update, max_examples=EXAMPLES, conventions=MODULES)
    check_equation("hard_update", module_hard_update, max_examples=EXAMPLES, conventions=MODULES)


def test_a_module_target_update_fails_without_the_option_and_the_report_names_it() -> None:
    """Handed lists, module code crashes (a list has no .parameters()); as modules the failing
    inputs pass, which the report says."""
    error = _fails("soft_update", module_soft_update)
    assert error.suggested == MODULES
    assert "conventions=Conventions(modules=True)" in str(error)


def test_swapped_tau_is_caught_and_named_on_modules() -> None:
    error = _fails("soft_update", module_soft_update_swapped, conventions=MODULES)
    assert error.bugs[0] == "tau_swapped"


# --- options that do not apply --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "conventions", "named"),
    [
        ("linear_schedule", Conventions(columns=True), "columns=True"),
        ("dqn_loss", Conventions(done_mask=True), "done_mask=True"),
        ("critic_loss", Conventions(flags="float"), "flags='float'"),
        ("dqn_td_target", Conventions(modules=True), "modules=True"),
    ],
)
def test_an_option_that_does_not_apply_is_one_config_error_naming_it(
    name: str, conventions: Conventions, named: str
) -> None:
    """A layout option the equation has no argument for is refused before any value, naming it."""
    with pytest.raises(ConfigError, match=f"conventions do not apply to {name}: .*{named}"):
        check_equation(name, lambda *a, **k: None, conventions=conventions)


def test_modules_on_the_numpy_backend_is_refused() -> None:
    with pytest.raises(ConfigError, match="modules=True: modules are torch's"):
        check_equation("soft_update", lambda *a, **k: None, backend="numpy", conventions=MODULES)


def test_conventions_of_another_type_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"conventions must be a rlverify\.testing\.Conventions"):
        check_equation("dqn_td_target", sb3_target, conventions={"columns": True})  # type: ignore[arg-type]


def test_one_conventions_type_serves_both_checks() -> None:
    """check_update's Conventions is check_equation's: one type, one conversion of the flags."""
    from rlverify.testing.update import Conventions as StepConventions

    assert StepConventions is Conventions
    flags = torch.tensor([True, False])
    assert MASK.flag(flags).tolist() == [0.0, 1.0]
    assert SB3.column(SB3.flag(flags)).shape == (2, 1)
