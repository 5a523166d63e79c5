"""Tests of the hard target update θ⁻ ← θ."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given

from rlverify.registry import Case, as_outputs, get_equation
from rlverify.testing.strategies import target_update_cases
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


def _updates() -> list[Callable[[list[Any], list[Any]], None]]:
    from rlverify.torch import hard_update, soft_update

    return [lambda t, o: soft_update(t, o, tau=0.5), hard_update]


@pytest.mark.verifies(NAME, "soft_update")
@needs_torch
def test_torch_refuses_a_target_that_overlaps_itself_before_writing() -> None:
    """A target tensor two of whose elements lie at one address (a stride of 0 from ``expand``, or
    strides that fold a view onto itself) would have those elements written more than once: it is
    refused with a ``ValueError`` naming its position, before the tensors ahead of it are written."""
    import torch

    folded = torch.zeros(3).as_strided((2, 2), (1, 1))  # offsets 0, 1, 1, 2
    for overlapping in (torch.zeros(1).expand(3), torch.zeros(2, 1).expand(2, 4), folded):
        for update in _updates():
            first = torch.zeros(2)
            online = [torch.ones(2), torch.ones(overlapping.shape)]
            with pytest.raises(ValueError, match=r"^target\[1\] overlaps itself \(shape "):
                update([first, overlapping], online)
            assert torch.equal(first, torch.zeros(2))


@pytest.mark.verifies(NAME, "soft_update")
@needs_torch
def test_torch_updates_strided_targets_that_do_not_overlap_themselves() -> None:
    """A transposed matrix, a slice with a step, and strides that interleave without meeting
    (offsets 0, 3, 2, 5, 4, 7) are targets like any other: each element is written once."""
    import torch

    for update, expected in zip(_updates(), (0.5, 1.0)):
        storage = torch.zeros(8)
        targets = [
            torch.zeros(3, 4).T,
            torch.zeros(10)[::3],
            storage.as_strided((3, 2), (2, 3)),
        ]
        online = [torch.ones(t.shape) for t in targets]
        update(targets, online)
        for t in targets:
            assert torch.equal(t, torch.full(t.shape, expected))
        assert storage.tolist() == [expected, 0.0, expected, expected, expected, expected, 0.0,
                                    expected]  # fmt: skip


@pytest.mark.verifies(NAME, "soft_update")
@needs_torch
def test_torch_writes_nothing_when_a_later_pair_is_refused() -> None:
    """Every pair is checked before the first tensor is written: a mismatch in the last pair (of
    shape, dtype, device or memory) leaves the first target as it was, not half updated."""
    import torch

    buffer = torch.zeros(4)
    last_pairs: list[tuple[Any, Any, str]] = [
        (torch.zeros(2), torch.ones(3), r"^tensor 1: target \(2,\)"),
        (torch.zeros(2), torch.ones(2, dtype=torch.float64), r"^tensor 1: .* does not match"),
        (torch.zeros(2), torch.ones(2, device="meta"), r"^tensor 1: target is on cpu but online"),
        (buffer[1:3], buffer[2:4], r"^target\[1\] shares memory with online\[1\]"),
    ]
    for last_target, last_online, message in last_pairs:
        for update in _updates():
            first = torch.zeros(2)
            with pytest.raises(ValueError, match=message):
                update([first, last_target], [torch.ones(2), last_online])
            assert torch.equal(first, torch.zeros(2))
