"""Tests of the soft target update θ' ← τθ + (1 − τ)θ'."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.registry import Case, as_outputs, get_equation
from rlverify.testing.strategies import target_update_cases, unit_interval
from tests.helpers import BACKENDS, TORCH_DTYPES, assert_cross_check, close, needs_torch, run

NAME = "soft_update"
verifies = pytest.mark.verifies(NAME)


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The in-place torch update agrees with the reference's new arrays, within 2 ulps of the
    parameters' magnitude."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=target_update_cases())
def test_tau_one_copies_the_online_parameters(backend: tuple[str, str], case: Case) -> None:
    """τ = 1 gives θ' = θ exactly: 1·θ + 0·θ'."""
    new = run(NAME, backend, {**case, "tau": 1.0})
    for got, online in zip(new, case["online"]):
        np.testing.assert_array_equal(got, online)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=target_update_cases())
def test_tau_zero_changes_nothing(backend: tuple[str, str], case: Case) -> None:
    """τ = 0 leaves θ' exactly as it was: 0·θ + 1·θ'."""
    new = run(NAME, backend, {**case, "tau": 0.0})
    for got, target in zip(new, case["target"]):
        np.testing.assert_array_equal(got, target)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=target_update_cases())
def test_result_lies_between_target_and_online(backend: tuple[str, str], case: Case) -> None:
    """Each new entry lies between the old target and the online value.

    A convex combination with weights τ and 1 − τ in [0, 1] cannot leave the segment (the torch
    interpolation θ' + τ(θ − θ') is monotone in τ, so rounding keeps it inside too).
    """
    new = run(NAME, backend, case)
    for got, target, online in zip(new, case["target"], case["online"]):
        assert np.all(got >= np.minimum(target, online))
        assert np.all(got <= np.maximum(target, online))


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@given(case=target_update_cases(), n=st.integers(1, 20))
def test_n_updates_leave_one_minus_tau_to_the_n_of_the_gap(
    backend: tuple[str, str], case: Case, n: int
) -> None:
    """After n updates toward a fixed θ, θ' − θ = (1 − τ)ⁿ (θ'₀ − θ).

    Each update multiplies the gap by (1 − τ): τθ + (1 − τ)θ' − θ = (1 − τ)(θ' − θ).
    """
    target = case["target"]
    for _ in range(n):
        target = run(NAME, backend, {**case, "target": target})
    tau = case["tau"]
    for got, start, online in zip(target, case["target"], case["online"]):
        expected = online + (1.0 - tau) ** n * (start - online)
        scale = np.abs(start).max(initial=0) + np.abs(online).max(initial=0)
        assert close(got, expected, backend[1], scale, ulps=4 * n + 4)


@verifies
@given(case=target_update_cases())
def test_reference_returns_new_arrays_and_modifies_nothing(case: Case) -> None:
    """The reference leaves both inputs as they were and returns fresh arrays."""
    target = [t.copy() for t in case["target"]]
    online = [o.copy() for o in case["online"]]
    new = reference.soft_update(target, online, tau=case["tau"])
    for t, o, t0, o0, n in zip(target, online, case["target"], case["online"], new):
        np.testing.assert_array_equal(t, t0)
        np.testing.assert_array_equal(o, o0)
        assert n is not t and n is not o


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float32", "float64"])
@given(case=target_update_cases())
def test_torch_updates_the_target_in_place_and_only_the_target(dtype: str, case: Case) -> None:
    """torch's soft_update writes into the target's own storage and leaves the online tensors
    untouched."""
    equation = get_equation(NAME)
    args, kwargs = equation.arguments(case, "torch", dtype)  # type: ignore[arg-type]
    target, online = args
    pointers = [t.data_ptr() for t in target]
    online_before = as_outputs(online)
    assert equation.torch(*args, **kwargs) is None
    assert [t.data_ptr() for t in target] == pointers
    for o, before in zip(as_outputs(online), online_before):
        np.testing.assert_array_equal(o, before)


@verifies
@needs_torch
def test_torch_walks_a_module_as_parameters_then_buffers() -> None:
    """On a module, the update pairs ``[*parameters(), *buffers()]`` in that order: a shared
    submodule or a weight tied between modules counts once, a missing bias or buffer is skipped,
    and non-persistent buffers count.
    A walk that differs from torch's own order would average mismatched tensors."""
    import torch

    from rlverify.torch.target_update import check_pairs

    shared = torch.nn.Linear(2, 2)
    tied = torch.nn.Linear(2, 2, bias=False)
    tied.register_buffer("scratch", torch.zeros(2), persistent=False)
    untracked = torch.nn.BatchNorm1d(2, track_running_stats=False)  # its buffers are None
    inner = torch.nn.Sequential(tied, torch.nn.BatchNorm1d(2), untracked, shared)
    net = torch.nn.Sequential(shared, torch.nn.ModuleDict({"a": inner, "b": shared}), tied)
    net.head = torch.nn.Linear(2, 2)
    net.head.weight = shared.weight  # one parameter in two modules
    expected = [*net.parameters(), *net.buffers()]
    walked, _ = check_pairs(net, copy.deepcopy(net))
    assert len(walked) == len(expected) == 12
    assert all(w is e for w, e in zip(walked, expected))


@verifies
@needs_torch
@given(tau=unit_interval())
def test_torch_updates_a_whole_module_parameters_and_buffers(tau: float) -> None:
    """On modules, every parameter and floating buffer (BatchNorm's running statistics) is averaged,
    and the integer batch counter is copied; the result equals the reference on each tensor."""
    import torch

    from rlverify.torch import soft_update

    torch.manual_seed(0)

    def net() -> torch.nn.Module:
        return torch.nn.Sequential(
            torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4), torch.nn.Linear(4, 1)
        )

    target, online = net(), net()
    online.train()
    online(torch.randn(16, 3))  # moves the running statistics and the counter
    before = [t.detach().clone() for t in [*target.parameters(), *target.buffers()]]
    soft_update(target, online, tau=tau)
    for old, new, source in zip(
        before, [*target.parameters(), *target.buffers()], [*online.parameters(), *online.buffers()]
    ):
        if old.is_floating_point():
            expected = reference.soft_update(
                [old.double().numpy()], [source.detach().double().numpy()], tau=tau
            )[0]
            np.testing.assert_allclose(new.detach().double().numpy(), expected, rtol=0, atol=1e-6)
        else:
            assert torch.equal(new, source)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("tau", [-0.01, 1.01, float("nan"), None])
def test_rejects_tau_outside_unit_interval(backend: tuple[str, str], tau: object) -> None:
    """τ outside [0, 1] is refused, naming τ and the value."""
    case: Case = {"target": [np.zeros(2)], "online": [np.ones(2)], "tau": tau}
    with pytest.raises(ValueError, match=r"tau must be"):
        run(NAME, backend, case)


@verifies
@pytest.mark.parametrize("backend", BACKENDS)
def test_rejects_parameters_that_do_not_pair_up(backend: tuple[str, str]) -> None:
    """Target and online must have as many tensors, pairwise of the same shape."""
    with pytest.raises(ValueError, match=r"target has 2 .* online has 1"):
        run(
            NAME,
            backend,
            {"target": [np.zeros(2), np.zeros(1)], "online": [np.ones(2)], "tau": 0.5},
        )
    with pytest.raises(ValueError, match=r"\(2,\).*\(3,\)"):
        run(NAME, backend, {"target": [np.zeros(2)], "online": [np.ones(3)], "tau": 0.5})


@verifies
@needs_torch
def test_torch_rejects_what_is_not_a_parameter_sequence() -> None:
    """Non-tensors among the parameters, a bare tensor, and a tensor that is both target and online
    are refused, naming the argument and the position."""
    import torch

    from rlverify.torch import soft_update

    with pytest.raises(TypeError, match=r"^target\[1\] must be a torch\.Tensor, got ndarray"):
        soft_update([torch.zeros(1), np.zeros(1)], [torch.zeros(1), torch.zeros(1)], tau=0.5)  # type: ignore[list-item]
    with pytest.raises(
        TypeError, match=r"^online must be a torch\.nn\.Module or a sequence of tensors, got Tensor"
    ):
        soft_update([torch.zeros(1)], torch.zeros(1), tau=0.5)  # type: ignore[arg-type]
    with pytest.raises(
        TypeError, match=r"^target must be a torch\.nn\.Module or a sequence of tensors, got int"
    ):
        soft_update(3, [torch.zeros(1)], tau=0.5)  # type: ignore[arg-type]
    shared = torch.zeros(2)
    with pytest.raises(ValueError, match=r"^tensor 0 is the same tensor in target and online"):
        soft_update([shared], [shared], tau=0.5)


@verifies
@pytest.mark.parametrize("which", ["target", "online"])
def test_reference_names_the_parameter_that_is_not_finite(which: str) -> None:
    """A NaN or inf in one parameter array is refused, naming the argument and the position (the
    update of a non-finite parameter is non-finite, and would spread through training)."""
    arrays = {"target": [np.zeros(2), np.zeros(3)], "online": [np.ones(2), np.ones(3)]}
    arrays[which][1] = np.array([0.0, np.inf, 0.0])
    with pytest.raises(ValueError, match=rf"^{which}\[1\] must be finite"):
        reference.soft_update(arrays["target"], arrays["online"], tau=0.5)


@verifies
@needs_torch
def test_torch_checks_again_for_overlaps_whenever_the_tensors_change() -> None:
    """Every call checks its own tensors: a list of another length, or as many other tensors, is
    checked again (an aliased target is refused after a clean update of as many tensors)."""
    import torch

    from rlverify.torch import soft_update

    a, b, c = torch.zeros(2), torch.zeros(2), torch.zeros(2)
    online = [torch.ones(2), torch.ones(2), torch.ones(2)]
    soft_update([a], online[:1], tau=0.5)
    soft_update([a, b], online[:2], tau=0.5)
    soft_update([a, b, c], online, tau=0.5)  # one more tensor
    soft_update([a, b, c], online, tau=0.5)  # the same tensors again
    with pytest.raises(ValueError, match=r"^target\[0\] and target\[2\] are the same tensor"):
        soft_update([a, b, a], online, tau=0.5)
    assert a.tolist() == [0.9375, 0.9375] and c.tolist() == [0.75, 0.75]
    # the tensors of the last checked call, then more: the first ones are no reason to skip
    d, e = torch.zeros(2), torch.zeros(2)
    soft_update([d], [e], tau=0.5)
    soft_update([d, e], online[:2], tau=0.5)  # e, online before, is now a target
    assert d.tolist() == [0.5, 0.5] and e.tolist() == [0.5, 0.5]


@verifies
def test_reference_refuses_an_array_that_is_its_own_online_array() -> None:
    """An array that is both the target and the online array at one position is refused, naming
    the position (the update would be a no-op the caller did not mean)."""
    shared = np.zeros(2)
    with pytest.raises(ValueError, match=r"^array 0 is the same array in target and online$"):
        reference.soft_update([shared], [shared], tau=0.5)
