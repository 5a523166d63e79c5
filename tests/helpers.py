"""Helpers shared by the equation tests: each implementation of an equation, called on a case."""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from rlverify.registry import Case, DType, get_equation
from rlverify.verify import cross_check

needs_torch = pytest.mark.needs_torch

BACKENDS = [
    pytest.param(("numpy", "float64"), id="reference"),
    pytest.param(("torch", "float32"), id="torch-float32", marks=needs_torch),
    pytest.param(("torch", "float64"), id="torch-float64", marks=needs_torch),
]
"""Every implementation of an equation: the reference, and torch in both dtypes."""

TORCH_DTYPES = [
    pytest.param("float32", marks=needs_torch),
    pytest.param("float64", marks=needs_torch),
]

EPS = {"float32": float(np.finfo(np.float32).eps), "float64": float(np.finfo(np.float64).eps)}


class Implementation:
    """One implementation of an equation, the function itself (:attr:`function`): the NumPy
    reference, or the torch function in one dtype.

    A test parametrised with :func:`implementations` names its parameter after the function, so
    the call under test reads as one: ``(y,) = dqn_td_target(case)`` calls ``function`` with the
    case's arguments converted to its library and dtype (by the registry record) and gives its
    outputs as float64 arrays.
    """

    def __init__(self, name: str, library: str, dtype: str) -> None:
        self.name = name
        self.library = library
        self.dtype = dtype

    @cached_property
    def function(self) -> Callable[..., Any]:
        """``rlverify.reference.<name>`` or ``rlverify.torch.<name>`` (imported on first use, so
        that collecting the tests needs no torch)."""
        return get_equation(self.name).implementation(self.library)  # type: ignore[arg-type]

    def __call__(self, case: Case) -> list[NDArray[np.float64]]:
        equation = get_equation(self.name)
        return equation.run(self.function, case, self.library, self.dtype)  # type: ignore[arg-type]

    def __repr__(self) -> str:
        return f"rlverify.{'reference' if self.library == 'numpy' else 'torch'}.{self.name}"


def implementations(name: str) -> list[Any]:
    """The parameters of a test over every implementation of ``name``: the reference, and torch in
    both dtypes (marked ``needs_torch``), with the ids of :data:`BACKENDS`."""
    return [
        pytest.param(Implementation(name, "numpy", "float64"), id="reference"),
        pytest.param(
            Implementation(name, "torch", "float32"), id="torch-float32", marks=needs_torch
        ),
        pytest.param(
            Implementation(name, "torch", "float64"), id="torch-float64", marks=needs_torch
        ),
    ]


Backendish = tuple[str, str] | Implementation
"""A (library, dtype) pair, or an :class:`Implementation` (its library and dtype)."""


def library_and_dtype(backend: Backendish) -> tuple[str, str]:
    if isinstance(backend, Implementation):
        return backend.library, backend.dtype
    return backend


def run(name: str, backend: Backendish, case: Case) -> list[NDArray[np.float64]]:
    """The outputs of ``name``'s implementation in ``backend`` (a library and dtype) on ``case``."""
    equation = get_equation(name)
    library, dtype = library_and_dtype(backend)
    impl = equation.reference if library == "numpy" else equation.torch
    return equation.run(impl, case, library, dtype)  # type: ignore[arg-type]


def assert_cross_check(name: str, dtype: DType) -> None:
    """The torch implementation agrees with the reference on the registry's strategy."""
    from hypothesis import settings

    profile = settings()  # the profile loaded by conftest
    result = cross_check(
        get_equation(name),
        dtype,
        max_examples=profile.max_examples,
        derandomize=profile.derandomize,
    )
    assert result.passed, f"{result.failure}\nminimal case: {result.minimal_case}"
    assert result.examples > 0


def assert_within_tolerance(
    name: str, backend: Backendish, case: Case, expected: Any, got: Any
) -> None:
    """``got`` agrees with ``expected`` (both lists of outputs) within the record's tolerance for
    ``case`` in ``backend``'s dtype: a property computed by hand in float64 is held to the bound the
    cross-check uses."""
    dtype = library_and_dtype(backend)[1]
    expected = [np.asarray(e, dtype=np.float64) for e in expected]
    got = [np.asarray(g, dtype=np.float64) for g in got]
    comparison = get_equation(name).compare(case, dtype, expected, got)  # type: ignore[arg-type]
    assert comparison.within_tolerance, (
        f"expected {expected}, got {got}: max abs error {comparison.max_abs_error:.3g} exceeds "
        f"the tolerance by {comparison.worst_excess:.3g}"
    )


def taken_values(case: Case) -> NDArray[np.float64]:
    """Q(s_i, a_i): each row's value of the action taken."""
    q, a = case["q_values"], case["action"]
    taken: NDArray[np.float64] = q[np.arange(len(a)), a]
    return taken


def assert_zero_exactly_on_target(name: str, backend: Backendish, case: Case) -> None:
    """A loss on the taken actions is 0 with y_i = Q(s_i, a_i), and positive on ``case`` unless
    every TD error is 0 (or so small that its square underflows in float32)."""
    (on_target,) = run(name, backend, {**case, "target": taken_values(case)})
    assert on_target == 0.0
    (loss,) = run(name, backend, case)
    errors = np.abs(taken_values(case) - case["target"])
    if np.all(errors == 0):
        assert loss == 0.0
    elif np.max(errors) > 1e-15:
        assert loss > 0.0


def assert_untaken_actions_do_not_matter(
    name: str, backend: Backendish, case: Case, value: float
) -> None:
    """A loss on the taken actions is the same after every untaken action's value is set to
    ``value``."""
    q = case["q_values"].copy()
    B, A = q.shape
    untaken = np.ones((B, A), dtype=bool)
    untaken[np.arange(B), case["action"]] = False
    q[untaken] = value
    (loss,) = run(name, backend, case)
    (changed,) = run(name, backend, {**case, "q_values": q})
    assert loss == changed


def close(a: Any, b: Any, dtype: str, scale: float = 1.0, ulps: float = 8.0) -> bool:
    """``a`` and ``b`` agree to ``ulps`` units of ``dtype``'s epsilon, scaled by ``scale``."""
    atol = ulps * EPS[dtype] * max(1.0, scale)
    return bool(np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=0.0, atol=atol))


def _named(argument: str) -> str:
    """A pattern that finds ``argument`` as a whole name (not inside a longer identifier)."""
    return rf"(?<![A-Za-z0-9_]){re.escape(argument)}(?![A-Za-z0-9_])"


def _call_raw(name: str, backend: Backendish, case: Case, replace: dict[str, Any]) -> None:
    """Call ``name`` with the case's converted arguments, some replaced by raw values."""
    equation = get_equation(name)
    library, dtype = library_and_dtype(backend)
    args, kwargs = equation.arguments(case, library, dtype)  # type: ignore[arg-type]
    for argument, value in replace.items():
        if argument in equation.positional:
            args[equation.positional.index(argument)] = value
        else:
            kwargs[argument] = value
    equation.implementation(library)(*args, **kwargs)  # type: ignore[arg-type]


def assert_bad_arguments_are_named(
    name: str,
    backend: Backendish,
    case: Case,
    *,
    batch: tuple[str, ...] = (),
    empty: str | None = None,
) -> None:
    """Every array argument of ``case``, given the wrong rank, the wrong batch length, a value that
    is not finite (reference) or not a tensor (torch), is refused with an error naming it.

    ``batch`` lists the arguments that share the leading batch dimension; ``empty`` names the
    argument the error must name when the whole batch is empty (losses, which take a mean).
    """
    equation = get_equation(name)
    library = library_and_dtype(backend)[0]
    arrays = [
        argument
        for argument in (*equation.positional, *equation.keyword)
        if isinstance(case.get(argument), np.ndarray)
    ]
    for argument in arrays:
        with pytest.raises(ValueError, match=_named(argument)):
            run(name, backend, {**case, argument: case[argument][..., None]})
    for argument in batch if len(batch) > 1 else ():
        longer = np.concatenate([case[argument], case[argument][:1]])
        with pytest.raises(
            ValueError,
            match=r"batch sizes differ: .*" + _named(argument) + re.escape(f" {longer.shape}"),
        ):
            run(name, backend, {**case, argument: longer})
    if empty is not None:
        with pytest.raises(ValueError, match=_named(empty) + " is an empty batch"):
            run(name, backend, {**case, **{argument: case[argument][:0] for argument in batch}})
    if library == "numpy":
        for argument in arrays:
            value = case[argument]
            if value.dtype == np.float64 and value.size:
                bad = value.copy()
                bad.flat[0] = np.nan
                with pytest.raises(ValueError, match=_named(argument) + " must be finite"):
                    run(name, backend, {**case, argument: bad})
    else:
        for argument in arrays:
            raw = case[argument].tolist()  # a list, or a Python number for a 0-d array
            with pytest.raises(
                TypeError,
                match=_named(argument) + f" must be a torch.Tensor, got {type(raw).__name__}",
            ):
                _call_raw(name, backend, case, {argument: raw})


def meta_tensor(shape: tuple[int, ...], dtype: Any = None) -> Any:
    """A tensor on torch's meta device, which stands in for an accelerator (it holds no values:
    any read of one raises)."""
    import torch

    return torch.zeros(shape, dtype=dtype or torch.float32, device="meta")


NOT_A_FILE = {"pipe": "a named pipe", "folder": "a directory", "dev-zero": "a device"}
"""What rlverify's one-line errors call each thing :func:`put_not_a_file` can put in a file's
place."""


def put_not_a_file(path: Path, what: str) -> None:
    """Put a named pipe, a folder or a link to ``/dev/zero`` (``what``: a key of
    :data:`NOT_A_FILE`) where the file ``path`` is or would be: reading the first blocks until
    someone writes, the last never ends."""
    path.unlink(missing_ok=True)
    if what == "pipe":
        os.mkfifo(path)
    elif what == "folder":
        path.mkdir()
    else:
        path.symlink_to("/dev/zero")
