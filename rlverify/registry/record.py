"""The record of one equation: everything the tests, ``rlverify verify``, the kit, the docs and the
benchmarks need to know about it, in one place.

A record holds the formula (as it should read, and as the handout prints it where the two differ),
what each symbol is called in the code, the citation, the Hypothesis strategy of its inputs, how a
case becomes the arguments of each backend, the tolerance of the cross-check with the reason for it,
the torch contract beyond values, the plausible bugs the kit can name, and the inputs to time it on.
It names its two implementations, ``rlverify.reference.<name>`` and ``rlverify.torch.<name>``, and
loads the torch one only when asked.
"""

from __future__ import annotations

import importlib
import keyword
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from hypothesis import strategies as st

from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case, as_outputs, numpy_value, torch_value
from rlverify.registry.tolerance import Comparison, DType, Outputs, Tolerance

if TYPE_CHECKING:
    import torch

__all__ = [
    "Backend",
    "Benchmark",
    "Contract",
    "Equation",
    "GradientCheck",
    "RepeatedCalls",
    "Symbol",
]

Backend = Literal["numpy", "torch"]
"""Which library an implementation works in: ``"numpy"`` (the reference's) or ``"torch"``."""


@dataclass(frozen=True)
class Symbol:
    """One symbol of a formula and the argument that carries it in the code."""

    latex: str
    argument: str
    meaning: str


@dataclass(frozen=True)
class GradientCheck:
    """The gradient of a scalar result with respect to one argument: a tensor, or the parameters
    of a network (in ``parameters()`` order)."""

    argument: str
    expected: Callable[[Case], Outputs]
    tolerance: Tolerance


@dataclass(frozen=True)
class Contract:
    """The torch contract beyond values, checked by :func:`rlverify.testing.check_equation`.

    Two rules hold for every equation and need no field: arguments other than
    :attr:`Equation.in_place` are not modified, and the in-place argument is written in place (its
    tensors, not a new list).
    """

    result_without_gradient: bool = False
    """The result is a regression target: computed without gradient, so it does not require grad."""
    no_gradient_into: tuple[str, ...] = ()
    """Arguments that no gradient may flow into from the result (the loss's target)."""
    gradient: GradientCheck | None = None
    """The gradient the result must carry, where it is what an optimiser follows."""
    grad_untouched: tuple[str, ...] = ()
    """Network arguments (or sequences of networks) whose ``.grad`` the call leaves as it was."""
    critics: tuple[str, ...] = ()
    """Arguments holding a critic, or a sequence of critics, that the kit feeds to the
    implementation in both layouts the contract allows: returning ``[B]`` and ``[B, 1]``."""
    critic_at: tuple[str, str, str] | None = None
    """``(critic, actor, states)``: the critic must be evaluated at ``(states, actor(states))``."""


@dataclass(frozen=True)
class RepeatedCalls:
    """How a sampler is judged over repeated calls on the same rows, where one call's outputs
    disagree with its distribution: code that draws one random number per call (for the whole
    batch, as Stable-Baselines3's ``predict``) follows the distribution over calls, not within a
    call on tiled rows."""

    calls: int
    """How many calls (the tolerance's number of draws)."""
    case: Callable[[Case], Case]
    """The case of one call: the rows once, not tiled."""
    outputs: Callable[[Case, Sequence[Any]], Outputs]
    """The outputs of the calls' results, in order, comparable with the tiled call's."""


@dataclass(frozen=True)
class Benchmark:
    """Fixed inputs to time both implementations on (``nox -s bench``)."""

    case: Callable[[int], Case]
    """A deterministic input of size ``B``: the batch size, or for parameter lists the width of a
    layer."""
    sizes: tuple[int, ...] = (1, 64, 1024)


@dataclass(frozen=True)
class Equation:
    """One equation, with both implementations, its cross-check and what the kit knows of it.

    The record checks itself when it is made: a missing part (no symbols, no citation, a tolerance
    without its reason, no bugs to name, no benchmark sizes, an argument without a symbol) raises a
    :class:`ValueError` that names the part.
    """

    name: str
    """The function's name in :mod:`rlverify.reference` and :mod:`rlverify.torch`."""
    title: str
    section: str | None
    """Where the handout gives it; ``None`` for an equation added beyond the handout."""
    formula: str
    """LaTeX of the formula as implemented."""
    symbols: tuple[Symbol, ...]
    citation: str
    cases: Callable[[], st.SearchStrategy[Case]]
    """The Hypothesis strategy of inputs."""
    positional: tuple[str, ...]
    """Arguments passed by position, in order."""
    keyword: tuple[str, ...]
    """Keyword-only arguments."""
    tolerance: Tolerance
    bugs: tuple[BugHypothesis, ...]
    """Plausible wrong versions of the formula, by which :mod:`rlverify.testing` names a bug."""
    benchmark: Benchmark
    """The inputs to time the two implementations on."""
    handout_formula: str | None = None
    """LaTeX of the formula as the handout prints it, where that differs from :attr:`formula`."""
    erratum: str | None = None
    """Why the implemented formula differs from the printed one."""
    in_place: str | None = None
    """The argument that the torch implementation updates in place (its output), if any."""
    columns: tuple[str, ...] = ()
    """The per-transition ``[B]`` arguments that code written to ``[B, 1]`` columns (as
    Stable-Baselines3's replay buffer returns them) passes as columns; with them a ``[B]`` result
    may come back as ``[B, 1]``. ``check_equation``'s ``Conventions(columns=True)`` feeds them so."""
    dtypes: tuple[DType, ...] = ("float32", "float64")
    notes: tuple[str, ...] = ()
    oracle: Callable[[Case], Outputs] | None = None
    """The expected outputs of a case; by default, the reference's outputs."""
    prepare: Callable[[Case, Backend, Any], Case] | None = None
    """Turns a case into backend-specific values before conversion (for example a seed into an RNG)."""
    collect: Callable[[Case, Any], Outputs] | None = None
    """Turns an implementation's result into outputs, where :func:`as_outputs` is not enough."""
    related: tuple[str, ...] = field(default=())
    """Names of other records this one builds on."""
    contract: Contract = field(default_factory=Contract)
    """What the torch implementation must do besides returning the right values."""
    repeated_calls: RepeatedCalls | None = None
    """For a sampler: how it is judged over repeated calls when one call disagrees."""

    def __post_init__(self) -> None:
        for problem in self._missing():
            raise ValueError(f"equation {self.name!r}: {problem}")

    def _missing(self) -> list[str]:
        problems = [
            f"the record has no {part}"
            for part in ("title", "formula", "citation")
            if not getattr(self, part).strip()
        ]
        if not self.name.isidentifier() or keyword.iskeyword(self.name):
            problems.append("its name must be a Python identifier (it names two functions)")
        if not self.symbols:
            problems.append("the record has no symbols (what each argument means)")
        named = {symbol.argument for symbol in self.symbols}
        unnamed = [a for a in (*self.positional, *self.keyword) if a not in named]
        if unnamed:
            problems.append(f"no symbol names the argument(s) {', '.join(unnamed)}")
        if not self.tolerance.why.strip():
            problems.append("the tolerance gives no reason (why)")
        if not self.bugs:
            problems.append("the record names no bugs for the kit to diagnose (bugs)")
        if not isinstance(self.benchmark, Benchmark) or not self.benchmark.sizes:
            problems.append("the record has no benchmark sizes (benchmark)")
        if self.in_place is not None and self.in_place not in self.positional:
            problems.append(f"the in-place argument {self.in_place!r} is not a positional one")
        stray = [name for name in self.columns if name not in self.positional]
        if stray:
            problems.append(f"the column(s) {', '.join(stray)} are not positional arguments")
        if (self.handout_formula is None) != (self.erratum is None):
            problems.append("a handout formula and its erratum come together")
        return problems

    @property
    def reference(self) -> Callable[..., Any]:
        """The NumPy reference, ``rlverify.reference.<name>``."""
        fn: Callable[..., Any] = getattr(importlib.import_module("rlverify.reference"), self.name)
        return fn

    @property
    def torch(self) -> Callable[..., Any]:
        """The torch implementation, ``rlverify.torch.<name>`` (imports torch)."""
        fn: Callable[..., Any] = getattr(importlib.import_module("rlverify.torch"), self.name)
        return fn

    def implementation(self, backend: Backend) -> Callable[..., Any]:
        return self.reference if backend == "numpy" else self.torch

    def arguments(
        self, case: Case, backend: Backend, dtype: DType = "float64"
    ) -> tuple[list[Any], dict[str, Any]]:
        """The positional and keyword arguments of ``case`` for ``backend``, freshly built (an
        implementation may modify them without touching the case)."""
        if backend == "torch":
            import torch

            torch_dtype: torch.dtype = getattr(torch, dtype)
            prepared = self.prepare(case, backend, torch_dtype) if self.prepare else case
            convert: Callable[[Any], Any] = lambda value: torch_value(value, torch_dtype)  # noqa: E731
        else:
            prepared = self.prepare(case, backend, np.float64) if self.prepare else case
            convert = numpy_value
        args = [convert(prepared[name]) for name in self.positional]
        kwargs = {name: convert(prepared[name]) for name in self.keyword}
        return args, kwargs

    def outputs(
        self,
        case: Case,
        result: Any,
        args: Sequence[Any],
        kwargs: dict[str, Any],  # noqa: ARG002 (in-place outputs are positional so far)
        backend: Backend = "numpy",
    ) -> Outputs:
        """The outputs of one call: the in-place argument where the call returned nothing, or
        always on torch, where that argument is the output (whatever else the call returns)."""
        if self.in_place is not None and (result is None or backend == "torch"):
            where = self.positional.index(self.in_place)
            result = args[where]
        if self.collect is not None:
            return self.collect(case, result)
        return as_outputs(result)

    def run(
        self,
        implementation: Callable[..., Any],
        case: Case,
        backend: Backend,
        dtype: DType = "float64",
    ) -> Outputs:
        """Call ``implementation`` on ``case`` the way ``backend`` expects and return its outputs."""
        args, kwargs = self.arguments(case, backend, dtype)
        result = implementation(*args, **kwargs)
        return self.outputs(case, result, args, kwargs, backend)

    def expected(self, case: Case) -> Outputs:
        """What a correct implementation returns on ``case`` (within :attr:`tolerance`)."""
        if self.oracle is not None:
            return self.oracle(case)
        return self.run(self.reference, case, "numpy")

    def compare(self, case: Case, dtype: DType, expected: Outputs, got: Outputs) -> Comparison:
        """Compare outputs with the expected ones under this equation's tolerance."""
        if len(got) != len(expected) or any(
            np.shape(g) != np.shape(e) for g, e in zip(got, expected)
        ):
            raise ValueError(
                f"{self.name}: expected outputs of shapes {[np.shape(e) for e in expected]}, "
                f"got {[np.shape(g) for g in got]}"
            )
        bounds = self.tolerance.bound(case, dtype, expected)
        max_abs = max_rel = 0.0
        excess = -math.inf
        for e, g, b in zip(expected, got, bounds):
            if e.size == 0:
                continue
            error = np.abs(g - e)
            error = np.where(np.isnan(error), np.inf, error)
            max_abs = max(max_abs, float(np.max(error)))
            with np.errstate(over="ignore", invalid="ignore"):  # a large error over e = 0 is inf
                rel = error / np.maximum(np.abs(e), np.finfo(np.float64).tiny)
            max_rel = max(max_rel, float(np.max(np.where(error == 0, 0.0, rel))))
            excess = max(excess, float(np.max(error - b)))
        return Comparison(max_abs, max_rel, excess <= 0.0, excess)
