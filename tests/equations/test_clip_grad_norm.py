"""Tests of global-norm gradient clipping g_k ← g_k · min(1, c / (‖g‖₂ + ε))."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify import reference
from rlverify.registry import Case
from rlverify.testing.strategies import clip_grad_norm_cases, floats
from tests.helpers import (
    EPS,
    TORCH_DTYPES,
    Implementation,
    assert_cross_check,
    implementations,
    needs_torch,
)

NAME = "clip_grad_norm"
verifies = pytest.mark.verifies(NAME)


def _norm(arrays: list[np.ndarray]) -> float:
    return math.sqrt(sum(float(np.sum(np.square(a, dtype=np.float64))) for a in arrays))


def _entries(case: Case) -> int:
    return sum(np.size(g) for g in case["gradients"])


def _rounding(case: Case, dtype: str) -> float:
    """A bound on the relative rounding of the norm and the coefficient: about n ulps."""
    return (_entries(case) + 8) * EPS[dtype]


@verifies
@pytest.mark.parametrize("dtype", TORCH_DTYPES)
def test_torch_matches_reference(dtype: str) -> None:
    """The in-place torch clipping agrees with the reference's new arrays, within n + 4 ulps of
    the largest gradient for n entries."""
    assert_cross_check(NAME, dtype)  # type: ignore[arg-type]


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
@given(case=clip_grad_norm_cases())
def test_the_clipped_norm_is_at_most_the_cap(clip_grad_norm: Implementation, case: Case) -> None:
    """‖clip(g)‖₂ ≤ c.

    The coefficient is at most c / (‖g‖ + ε), so the clipped norm is at most c‖g‖/(‖g‖ + ε) < c.
    Clipping each gradient on its own, or each entry to [−c, c], lets the whole norm exceed c.
    """
    clipped = clip_grad_norm(case)
    assert _norm(clipped) <= case["max_norm"] * (1 + _rounding(case, clip_grad_norm.dtype))


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
@given(case=clip_grad_norm_cases())
def test_gradients_within_the_cap_are_returned_unchanged(
    clip_grad_norm: Implementation, case: Case
) -> None:
    """If ‖g‖ + ε ≤ c, every gradient comes back exactly as it was.

    The coefficient min(1, c / (‖g‖ + ε)) is then 1: clipping never scales a gradient up.
    """
    norm = _norm(case["gradients"])
    cap = (norm + 1e-6) * (1 + _rounding(case, clip_grad_norm.dtype)) * 2
    clipped = clip_grad_norm({**case, "max_norm": cap})
    for got, given_gradient in zip(clipped, case["gradients"], strict=True):
        np.testing.assert_array_equal(got, given_gradient)


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
@given(case=clip_grad_norm_cases())
def test_one_coefficient_scales_every_gradient(clip_grad_norm: Implementation, case: Case) -> None:
    """clip(g)_k = λ g_k for one λ in [0, 1] shared by every k: the direction of the whole gradient
    is kept.

    The formula multiplies every g_k by the same min(1, c / (‖g‖ + ε)).
    """
    clipped = clip_grad_norm(case)
    flat = np.concatenate([np.ravel(g) for g in case["gradients"]])
    got = np.concatenate([np.ravel(g) for g in clipped])
    largest = int(np.argmax(np.abs(flat)))
    if flat[largest] == 0:
        assert np.all(got == 0)
        return
    coefficient = got[largest] / flat[largest]
    assert 0.0 <= coefficient <= 1.0
    bound = 4 * EPS[clip_grad_norm.dtype] * np.abs(flat[largest])
    np.testing.assert_allclose(got, coefficient * flat, rtol=0, atol=bound)


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
@given(case=clip_grad_norm_cases())
def test_gradients_above_the_cap_come_out_with_norm_c(
    clip_grad_norm: Implementation, case: Case
) -> None:
    """If ‖g‖ > c, the clipped norm is c‖g‖/(‖g‖ + ε): c up to the tiny ε.

    Scaling by c / (‖g‖ + ε) multiplies the norm by that factor. A norm without its square root,
    or the per-gradient norms added up, lands elsewhere.
    """
    norm = _norm(case["gradients"])
    cap = case["max_norm"]
    if not norm > cap:
        return
    clipped = clip_grad_norm(case)
    expected = cap * norm / (norm + 1e-6)
    assert math.isclose(_norm(clipped), expected, rel_tol=_rounding(case, clip_grad_norm.dtype))


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
def test_worked_example(clip_grad_norm: Implementation) -> None:
    """g = ([3], [[4, 0]]) has ‖g‖ = 5; with c = 1 every entry is multiplied by 1/(5 + 10⁻⁶), and
    with c = 10 nothing changes."""
    case: Case = {"gradients": [np.array([3.0]), np.array([[4.0, 0.0]])], "max_norm": 1.0}
    first, second = clip_grad_norm(case)
    coefficient = 1.0 / (5.0 + 1e-6)
    dtype = np.float32 if clip_grad_norm.dtype == "float32" else np.float64
    np.testing.assert_allclose(first, [3.0 * coefficient], rtol=4 * np.finfo(dtype).eps)
    np.testing.assert_allclose(second, [[4.0 * coefficient, 0.0]], rtol=4 * np.finfo(dtype).eps)
    first, second = clip_grad_norm({**case, "max_norm": 10.0})
    assert first.tolist() == [3.0]
    assert second.tolist() == [[4.0, 0.0]]


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
def test_zero_gradients_stay_zero_and_the_epsilon_caps_tiny_ones(
    clip_grad_norm: Implementation,
) -> None:
    """Zero gradients stay zero (ε keeps c / (0 + ε) finite); a norm far below ε is scaled by
    c / (‖g‖ + ε) only if that is below 1, which it is for c < ε."""
    zeros: Case = {"gradients": [np.zeros(3), np.zeros((2, 2))], "max_norm": 1.0}
    for got in clip_grad_norm(zeros):
        assert not got.any()
    tiny: Case = {"gradients": [np.array([2.0**-30])], "max_norm": 1e-7}
    (got,) = clip_grad_norm(tiny)
    expected = 2.0**-30 * 1e-7 / (2.0**-30 + 1e-6)
    assert math.isclose(float(got[0]), expected, rel_tol=8 * EPS[clip_grad_norm.dtype])


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
def test_no_gradients_give_no_gradients(clip_grad_norm: Implementation) -> None:
    """An empty sequence of gradients is clipped to an empty one."""
    assert clip_grad_norm({"gradients": [], "max_norm": 1.0}) == []


@verifies
@given(case=clip_grad_norm_cases())
def test_reference_returns_new_arrays_and_modifies_nothing(case: Case) -> None:
    """The reference leaves its input as it was and returns fresh arrays."""
    gradients = [g.copy() for g in case["gradients"]]
    clipped = reference.clip_grad_norm(gradients, max_norm=case["max_norm"])
    for g, g0, new in zip(gradients, case["gradients"], clipped, strict=True):
        np.testing.assert_array_equal(g, g0)
        assert new is not g


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float32", "float64"])
@given(case=clip_grad_norm_cases())
def test_torch_clips_in_place_and_returns_the_norm(dtype: str, case: Case) -> None:
    """torch's clip_grad_norm scales the given tensors in their own storage and returns the total
    norm before clipping, ‖g‖₂ = sqrt(Σ_k ‖g_k‖²)."""
    import torch

    from rlverify.torch import clip_grad_norm

    tensors = [torch.tensor(g, dtype=getattr(torch, dtype)) for g in case["gradients"]]
    pointers = [t.data_ptr() for t in tensors]
    total = clip_grad_norm(tensors, max_norm=case["max_norm"])
    assert [t.data_ptr() for t in tensors] == pointers
    assert total.shape == ()
    assert total.dtype == tensors[0].dtype
    norm = _norm(case["gradients"])
    # Squares of entries below 1e-19 are subnormal in float32 and lose their precision.
    floor = 1e-18 if dtype == "float32" else 1e-150
    assert math.isclose(float(total), norm, rel_tol=_rounding(case, dtype), abs_tol=floor)


def _twin_gradients(seed: int, dtype: str, scale: float) -> tuple[list[Any], list[Any]]:
    """The gradients of two identical small networks' parameters, multiplied by ``scale``."""
    import torch

    torch.manual_seed(seed)
    dims = [(16, 4), (16,), (16, 16), (16,), (2, 16), (2,)]
    grads = [torch.randn(shape).mul(50).to(getattr(torch, dtype)) * scale for shape in dims]
    ours = [g.clone() for g in grads]
    theirs = [torch.nn.Parameter(torch.zeros_like(g)) for g in grads]
    for parameter, g in zip(theirs, grads, strict=True):
        parameter.grad = g.clone()
    return ours, theirs


@verifies
@needs_torch
@pytest.mark.parametrize("dtype", ["float32", "float64", "bfloat16"])
@pytest.mark.parametrize("max_norm", [1e-3, 0.5, 0.7, 3.0, 1e6, math.inf])
@pytest.mark.parametrize("scale", [1.0, 37.0, 1e-30, math.inf, math.nan])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_torch_is_clip_grad_norm_bit_for_bit(
    dtype: str, max_norm: float, scale: float, seed: int
) -> None:
    """The same gradients and total norm as torch.nn.utils.clip_grad_norm_, bit for bit: below and
    above the cap, at an infinite cap, for tiny, infinite and NaN norms, in every float dtype
    (the agents' training runs must not change by a bit)."""
    import torch

    from rlverify.torch import clip_grad_norm

    ours, theirs = _twin_gradients(seed, dtype, scale)
    expected = torch.nn.utils.clip_grad_norm_(theirs, max_norm)
    total = clip_grad_norm(ours, max_norm=max_norm)
    torch.testing.assert_close(total, expected, rtol=0.0, atol=0.0, equal_nan=True)
    for mine, parameter in zip(ours, theirs, strict=True):
        torch.testing.assert_close(mine, parameter.grad, rtol=0.0, atol=0.0, equal_nan=True)


@verifies
@needs_torch
@pytest.mark.parametrize("norm", [math.inf, math.nan])
def test_torch_spreads_a_non_finite_norm_as_torch_does(norm: float) -> None:
    """An infinite norm scales by 0 (finite entries become 0, infinite ones NaN); a NaN norm makes
    every entry NaN: what clip_grad_norm_ does without error_if_nonfinite."""
    import torch

    from rlverify.torch import clip_grad_norm

    gradients = [torch.tensor([1.0, norm]), torch.tensor([2.0])]
    total = clip_grad_norm(gradients, max_norm=1.0)
    if math.isinf(norm):
        assert math.isinf(float(total))
        assert gradients[0][0] == 0.0 and gradients[0][1].isnan()
        assert gradients[1].tolist() == [0.0]
    else:
        assert total.isnan()
        assert all(bool(g.isnan().all()) for g in gradients)


@verifies
@needs_torch
def test_torch_leaves_autograd_out_of_it() -> None:
    """Gradients that themselves require grad (from create_graph) are clipped under no_grad, as
    torch does, instead of failing on an in-place write into a leaf."""
    import torch

    from rlverify.torch import clip_grad_norm

    g = torch.tensor([3.0, 4.0], requires_grad=True)
    total = clip_grad_norm([g], max_norm=1.0)
    assert float(total) == 5.0
    assert not total.requires_grad
    torch.testing.assert_close(g.detach(), torch.tensor([0.6, 0.8]))


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
@pytest.mark.parametrize(
    ("max_norm", "pattern"),
    [
        (0.0, r"^max_norm must be > 0, got 0\.0$"),
        (-1.0, r"^max_norm must be > 0, got -1\.0$"),
        (math.nan, r"^max_norm must be > 0, got nan$"),
        (False, r"^max_norm must be a positive real number, got False$"),
        (None, r"^max_norm must be a positive real number, got None$"),
    ],
)
def test_rejects_a_cap_that_is_not_positive(
    clip_grad_norm: Implementation, max_norm: object, pattern: str
) -> None:
    """The cap must be a positive number (inf allowed); the error names ``max_norm`` and the
    value."""
    with pytest.raises(ValueError, match=pattern):
        clip_grad_norm({"gradients": [np.ones(2)], "max_norm": max_norm})


@verifies
def test_reference_rejects_gradients_that_are_not_finite_arrays() -> None:
    """The reference names the offending gradient: not a sequence, not numbers, or not finite."""
    with pytest.raises(TypeError, match=r"^gradients must be a sequence of arrays, got ndarray$"):
        reference.clip_grad_norm(np.ones(3), max_norm=1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^gradients\[1\] must be finite; it holds NaN or inf$"):
        reference.clip_grad_norm([np.ones(2), np.array([np.inf])], max_norm=1.0)
    with pytest.raises(ValueError, match=r"^gradients\[0\] must hold real numbers, got dtype <U1"):
        reference.clip_grad_norm([np.array(["a"])], max_norm=1.0)


@verifies
@needs_torch
def test_torch_rejects_gradients_that_are_not_float_tensors() -> None:
    """The torch implementation names the offending gradient: not a sequence, not a tensor, or
    not floating point."""
    import torch

    from rlverify.torch import clip_grad_norm

    with pytest.raises(TypeError, match=r"^gradients must be a sequence of tensors, got Tensor$"):
        clip_grad_norm(torch.ones(3), max_norm=1.0)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"^gradients\[1\] must be a torch.Tensor, got list$"):
        clip_grad_norm([torch.ones(2), [1.0]], max_norm=1.0)  # type: ignore[list-item]
    with pytest.raises(
        ValueError, match=r"^gradients\[0\] must be a floating-point tensor, got dtype torch.int64$"
    ):
        clip_grad_norm([torch.ones(2, dtype=torch.int64)], max_norm=1.0)


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
@given(case=clip_grad_norm_cases(), factor=floats(1.5, 4.0))
def test_a_larger_cap_never_clips_more(
    clip_grad_norm: Implementation, case: Case, factor: float
) -> None:
    """Raising the cap never shrinks a clipped gradient: min(1, c/(‖g‖ + ε)) grows with c."""
    low = clip_grad_norm(case)
    high = clip_grad_norm({**case, "max_norm": case["max_norm"] * factor})
    assert _norm(high) >= _norm(low) * (1 - _rounding(case, clip_grad_norm.dtype))


@verifies
@pytest.mark.parametrize("clip_grad_norm", implementations(NAME))
@given(case=clip_grad_norm_cases(), data=st.data())
def test_order_of_the_gradients_does_not_matter(
    clip_grad_norm: Implementation, case: Case, data: st.DataObject
) -> None:
    """Permuting the gradients permutes the result: the global norm is a sum over k."""
    order = data.draw(st.permutations(range(len(case["gradients"]))))
    clipped = clip_grad_norm(case)
    permuted = clip_grad_norm({**case, "gradients": [case["gradients"][k] for k in order]})
    for k, got in zip(order, permuted, strict=True):
        scale = float(np.abs(clipped[k]).max(initial=0.0))
        np.testing.assert_allclose(
            got,
            clipped[k],
            rtol=0,
            atol=2 * _rounding(case, clip_grad_norm.dtype) * max(scale, 1e-30),
        )


@verifies
@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_rejects_gradients_given_as_an_iterator(backend: str) -> None:
    """A generator is not a sequence: it is refused by name, not consumed (clipping reads the
    gradients twice, for the norm and for the scaling)."""
    if backend == "numpy":
        gradients: Any = (g for g in [np.ones(2)])
        with pytest.raises(
            TypeError, match=r"^gradients must be a sequence of arrays, got generator$"
        ):
            reference.clip_grad_norm(gradients, max_norm=1.0)
    else:
        torch = pytest.importorskip("torch")
        from rlverify.torch import clip_grad_norm

        gradients = (g for g in [torch.ones(2)])
        with pytest.raises(
            TypeError, match=r"^gradients must be a sequence of tensors, got generator$"
        ):
            clip_grad_norm(gradients, max_norm=1.0)


@verifies
def test_reference_a_norm_beyond_float64_scales_to_zero_without_a_warning() -> None:
    """Finite entries whose squares overflow float64 make the norm infinite: the coefficient
    c / (inf + ε) is 0 and every gradient becomes 0, as in torch, without a RuntimeWarning (the
    suite turns warnings into errors)."""
    clipped = reference.clip_grad_norm([np.array([1e200, -1e200]), np.array([1.0])], max_norm=1.0)
    assert [c.tolist() for c in clipped] == [[0.0, -0.0], [0.0]]


@verifies
@needs_torch
def test_torch_no_gradients_have_a_total_norm_of_zero() -> None:
    """An empty sequence clips nothing and returns the norm of nothing, a 0-d zero, as
    ``torch.nn.utils.clip_grad_norm_`` does for no parameters."""
    import torch

    from rlverify.torch import clip_grad_norm

    total = clip_grad_norm([], max_norm=1.0)
    assert total.shape == () and float(total) == 0.0
    assert float(torch.nn.utils.clip_grad_norm_([], 1.0)) == 0.0


@verifies
@needs_torch
@pytest.mark.parametrize(
    ("kinds", "through_torch"),
    [
        ([("float32", False), ("float32", False)], False),
        ([("float32", False), ("float64", False)], True),
        ([("float64", False)], True),
        ([("float32", False), ("float32", True)], True),
    ],
)
def test_torch_float32_cpu_gradients_take_the_host_path_and_others_torch_own(
    monkeypatch: pytest.MonkeyPatch, kinds: list[tuple[str, bool]], through_torch: bool
) -> None:
    """Float32 CPU gradients outside autograd (the agents' case) are clipped on the documented
    host path, without torch.nn.utils' get_total_norm and clip_grads_with_norm_; any other dtype,
    or a gradient that requires grad, goes through those two. (Both paths give clip_grad_norm_'s
    bits, tested above: only which one runs is seen here.)"""
    import torch

    from rlverify.torch import clip_grad_norm

    calls: list[str] = []
    for name in ("get_total_norm", "clip_grads_with_norm_"):
        real = getattr(torch.nn.utils, name)

        def spy(*args: Any, _real: Any = real, _name: str = name, **kwargs: Any) -> Any:
            calls.append(_name)
            return _real(*args, **kwargs)

        monkeypatch.setattr(torch.nn.utils, name, spy)
    gradients = [
        torch.full((3,), 4.0, dtype=getattr(torch, dtype), requires_grad=requires_grad)
        for dtype, requires_grad in kinds
    ]
    clip_grad_norm(gradients, max_norm=1.0)
    assert calls == (["get_total_norm", "clip_grads_with_norm_"] if through_torch else [])
