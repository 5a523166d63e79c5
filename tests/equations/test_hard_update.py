"""Tests of the hard target update θ⁻ ← θ."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import given

from rlverify.equations import as_outputs, get_equation
from rlverify.testing.strategies import Case, target_update_cases
from tests.helpers import BACKENDS, TORCH_DTYPES, assert_cross_check, needs_torch, run

NAME = "hard_update"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The in-place torch copy agrees exactly with the reference's copies."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@pytest.mark.verifies(NAME, "soft_update")
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=target_update_cases(with_tau=False))
def test_is_a_soft_update_with_tau_one(backend: tuple[str, str], case: Case) -> None:
    """A hard update is exactly the soft update at τ = 1 (and both equal θ)."""
    hard = run(NAME, backend, case)
    soft = run("soft_update", backend, {**case, "tau": 1.0})
    for h, s, online in zip(hard, soft, case["online"]):
        np.testing.assert_array_equal(h, s)
        np.testing.assert_array_equal(h, online)


@verifies
@needs_torch
@given(case=target_update_cases(with_tau=False))
def test_torch_copies_into_the_target_and_leaves_online_alone(case: Case) -> None:
    """The torch copy writes into the target's storage; the online tensors do not change, and later
    changes to the online tensors do not leak into the target (a copy, not an alias)."""
    equation = get_equation(NAME)
    (target, online), _ = equation.arguments(case, "torch", "float64")
    pointers = [t.data_ptr() for t in target]
    equation.torch(target, online)
    assert [t.data_ptr() for t in target] == pointers
    for o, expected in zip(online, case["online"]):
        np.testing.assert_array_equal(as_outputs(o)[0], expected)
        o.add_(1.0)
    for t, expected in zip(target, case["online"]):
        np.testing.assert_array_equal(as_outputs(t)[0], expected)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_rejects_parameters_that_do_not_pair_up(backend: tuple[str, str]) -> None:
    """Target and online must pair up tensor by tensor in shape."""
    with pytest.raises(
        ValueError, match=r"target shape \(2, 2\) != online shape \(4,\)|\(2, 2\).*\(4,\)"
    ):
        run(NAME, backend, {"target": [np.zeros((2, 2))], "online": [np.ones(4)]})


@verifies
@needs_torch
def test_torch_rejects_a_single_tensor_and_tensors_of_other_dtypes() -> None:
    """A bare tensor is not a parameter sequence, and a float64 target cannot take a float32 copy
    silently: both are refused by name."""
    import torch

    from rlverify.torch import hard_update

    with pytest.raises(
        TypeError, match=r"target must be a torch\.nn\.Module or a sequence of tensors"
    ):
        hard_update(torch.zeros(2), [torch.zeros(2)])  # type: ignore[arg-type]
    with pytest.raises(
        ValueError, match=r"torch\.float64 does not match online \(2,\) torch\.float32"
    ):
        hard_update([torch.zeros(2, dtype=torch.float64)], [torch.zeros(2)])


@pytest.mark.verifies(NAME, "soft_update")
@needs_torch
def test_torch_names_tensors_on_different_devices() -> None:
    """A target on one device and an online tensor on another are refused with a message naming
    the tensor and both devices (the meta device stands in for an accelerator here)."""
    import torch

    from rlverify.torch import hard_update, soft_update

    target, online = [torch.zeros(2)], [torch.zeros(2, device="meta")]
    with pytest.raises(ValueError, match=r"^tensor 0: target is on cpu but online on meta$"):
        soft_update(target, online, tau=0.5)
    with pytest.raises(ValueError, match=r"^tensor 0: target is on cpu but online on meta$"):
        hard_update(target, online)


@pytest.mark.verifies(NAME, "soft_update")
@needs_torch
def test_torch_lets_other_runtime_errors_through_unchanged() -> None:
    """An error that is not about devices (here: writing into an inference-mode tensor) reaches the
    caller as torch raised it, not disguised as a device mismatch."""
    import torch

    from rlverify.torch import hard_update, soft_update

    with torch.inference_mode():
        frozen = [torch.zeros(2)]
    updates: list[Callable[[], None]] = [
        lambda: soft_update(frozen, [torch.ones(2)], tau=0.5),
        lambda: hard_update(frozen, [torch.ones(2)]),
    ]
    for update in updates:
        with pytest.raises(RuntimeError, match=r"[Ii]nference"):
            update()


@pytest.mark.verifies(NAME, "soft_update")
@needs_torch
@pytest.mark.parametrize("grad_enabled", [True, False])
def test_torch_records_no_graph_and_restores_grad_mode(grad_enabled: bool) -> None:
    """The target is written outside autograd: its parameters stay leaves with no gradient and no
    history, and the caller's grad mode (on or off) is the same afterwards, also when the update
    raises. A target written under grad mode would fail on a leaf, or chain every update into a graph."""
    import torch

    from rlverify.torch import hard_update, soft_update

    updates: list[Callable[[torch.nn.Module, torch.nn.Module], None]] = [
        lambda t, o: soft_update(t, o, tau=0.5),
        hard_update,
    ]
    for update in updates:
        target, online = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
        with torch.set_grad_enabled(grad_enabled):
            update(target, online)
            assert torch.is_grad_enabled() is grad_enabled
            for p in target.parameters():
                assert p.is_leaf and p.requires_grad and p.grad is None and p.grad_fn is None
            with pytest.raises(ValueError, match="target is on cpu but online on meta"):
                update(target, online.to("meta"))
            assert torch.is_grad_enabled() is grad_enabled


def _break_multi_tensor_op(torch: Any, monkeypatch: pytest.MonkeyPatch, how: str) -> None:
    """Make torch's private multi-tensor ops fail the updates' self-check in one way."""
    real_lerp = torch._foreach_lerp_
    if how == "lerp missing":
        monkeypatch.delattr(torch, "_foreach_lerp_")
    elif how == "copy missing":
        monkeypatch.delattr(torch, "_foreach_copy_")
    elif how == "lerp signature changed":
        monkeypatch.setattr(torch, "_foreach_lerp_", lambda targets, weight: None)
    elif how == "lerp result changed":  # a rounding that differs from Tensor.lerp_ in the last bit
        monkeypatch.setattr(
            torch, "_foreach_lerp_", lambda t, o, w: real_lerp(t, o, w * (1 + 2**-20))
        )
    elif how.startswith("lerp result changed "):  # only on one side of ½ or for one dtype
        wrong: Callable[[Any, float], bool] = {
            "lerp result changed below a weight of 1/2": lambda t, w: w < 0.5,
            "lerp result changed from a weight of 1/2": lambda t, w: w >= 0.5,
            "lerp result changed for float64": lambda t, w: t.dtype == torch.float64,
            "lerp result changed for float32": lambda t, w: t.dtype == torch.float32,
        }[how]

        def lerp(targets: list[Any], onlines: list[Any], w: float) -> None:
            for t, o in zip(targets, onlines):
                real_lerp([t], [o], w * (1 + 2**-20) if wrong(t, w) else w)

        monkeypatch.setattr(torch, "_foreach_lerp_", lerp)
    else:  # "copy result changed"
        monkeypatch.setattr(torch, "_foreach_copy_", lambda t, o: None)


@pytest.fixture
def fresh_self_check() -> Iterator[Callable[[], Any]]:
    """The updates' once-per-process choice of list operations, forgotten before and after."""
    from rlverify.torch.target_update import _writes

    _writes.cache_clear()
    yield _writes
    _writes.cache_clear()


@pytest.mark.verifies(NAME, "soft_update")
@needs_torch
def test_torch_takes_the_multi_tensor_ops_that_pass_their_self_check(
    fresh_self_check: Callable[[], Any],
) -> None:
    """On the torch versions this project tests, torch's multi-tensor ops write what the public
    per-tensor ops write, so the updates use them, and say nothing."""
    import torch

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        writes = fresh_self_check()
    assert writes.multi_tensor
    assert writes.lerp is torch._foreach_lerp_
    assert writes.copy is torch._foreach_copy_


@pytest.mark.verifies(NAME, "soft_update")
@needs_torch
@pytest.mark.parametrize(
    "how",
    [
        "lerp missing",
        "copy missing",
        "lerp signature changed",
        "lerp result changed",
        "lerp result changed below a weight of 1/2",
        "lerp result changed from a weight of 1/2",
        "lerp result changed for float64",
        "lerp result changed for float32",
        "copy result changed",
    ],
)
def test_torch_falls_back_to_per_tensor_ops_once_warned(
    monkeypatch: pytest.MonkeyPatch, fresh_self_check: Callable[[], Any], how: str
) -> None:
    """A torch whose multi-tensor op is gone, takes other arguments or writes other bits makes the
    updates go tensor by tensor, with one warning per process, and give the same targets as on the
    multi-tensor path, bit for bit. Other bits are seen wherever they are written: below and above
    a weight of ½ (where ``Tensor.lerp_`` changes formula) and in float32 and float64 tensors (the
    self-check probes both weights and both dtypes)."""
    import torch

    from rlverify.torch import hard_update, soft_update

    def nets() -> tuple[torch.nn.Module, torch.nn.Module]:
        torch.manual_seed(3)
        return torch.nn.Linear(3, 5), torch.nn.Linear(3, 5)

    expected_soft, online = nets()
    soft_update(expected_soft, online, tau=0.3)
    expected_hard = [t.clone() for t in online.parameters()]

    _break_multi_tensor_op(torch, monkeypatch, how)
    fresh_self_check.cache_clear()  # type: ignore[attr-defined]
    target, online = nets()
    with pytest.warns(RuntimeWarning, match=r"failed their self-check .* tensor by tensor"):
        soft_update(target, online, tau=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # once per process: the later updates say nothing
        hard_update(nets()[0], online)
        soft_update(target, online, tau=0.0)  # τ = 0 leaves the target as it is
    assert not fresh_self_check().multi_tensor
    assert all(torch.equal(a, b) for a, b in zip(target.parameters(), expected_soft.parameters()))
    copied, _ = nets()
    hard_update(copied, online)
    assert all(torch.equal(a, b) for a, b in zip(copied.parameters(), expected_hard))


@verifies
@needs_torch
@pytest.mark.parametrize(
    ("how", "reason"),
    [
        ("lerp missing", r"AttributeError: .*'_foreach_lerp_'\)"),
        (
            "lerp result changed",
            r"AssertionError: its lerp differs from Tensor\.lerp_ at weight 0\.005\)",
        ),
        (
            "lerp result changed from a weight of 1/2",
            r"AssertionError: its lerp differs from Tensor\.lerp_ at weight 0\.7\)",
        ),
        ("copy result changed", r"AssertionError: its copy differs from Tensor\.copy_\)"),
    ],
)
def test_torch_self_check_warning_says_what_failed(
    monkeypatch: pytest.MonkeyPatch, fresh_self_check: Callable[[], Any], how: str, reason: str
) -> None:
    """The fallback's warning names the error and what differed (which op, at which weight), so a
    torch upgrade that slows the updates down says why."""
    import torch

    _break_multi_tensor_op(torch, monkeypatch, how)
    with pytest.warns(RuntimeWarning, match=rf"self-check \({reason}; updating tensor by tensor"):
        fresh_self_check()
