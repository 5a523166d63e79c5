"""One run of an implementation on one case, checked against the contract."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from rlverify.reference.networks import MLPActor, MLPCritic
from rlverify.registry import Backend, BinomialTolerance, DType, Equation, Outputs, Tolerance
from rlverify.registry.bugs import CONTRACT_BUGS
from rlverify.registry.cases import Case
from rlverify.testing.conventions import Conventions
from rlverify.testing.formatting import format_outputs, format_value, shape_list, warned
from rlverify.testing.results import Diagnosis, Layout


class RecordingNumpyCritic:
    """The NumPy side of :class:`rlverify.testing.torch_networks.RecordingCritic`."""

    def __init__(self, critic: MLPCritic, *, column: bool) -> None:
        self.critic = critic
        self.column = column
        self.calls: list[tuple[Any, Any]] = []

    def __call__(self, states: Any, actions: Any) -> NDArray[np.float64]:
        self.calls.append((_as_float(states), _as_float(actions)))
        values = self.critic(states, actions)
        return values[:, None] if self.column else values

    def action_gradient(self, state: Any, action: Any) -> NDArray[np.float64]:
        return self.critic.action_gradient(state, action)


def _as_float(value: Any) -> NDArray[np.float64] | None:
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None


def is_tensor(value: Any) -> bool:
    return type(value).__module__.startswith("torch") and hasattr(value, "detach")


def state_of(value: Any) -> list[NDArray[np.float64]]:
    """Every number an argument holds, copied, to tell later whether it changed."""
    if is_tensor(value):
        return [value.detach().cpu().double().numpy().copy()]
    if hasattr(value, "state_dict") and callable(value.state_dict):  # a torch module
        return [t.detach().cpu().double().numpy().copy() for t in value.state_dict().values()]
    if isinstance(value, RecordingNumpyCritic):
        value = value.critic
    if isinstance(value, (MLPActor, MLPCritic)):
        return [np.array(p, dtype=np.float64) for p in value.network.parameters()]
    if isinstance(value, np.ndarray):
        return [np.array(value, dtype=np.float64)]
    if isinstance(value, (list, tuple)):
        return [array for item in value for array in state_of(item)]
    return []


def changed(before: list[NDArray[np.float64]], after: list[NDArray[np.float64]]) -> bool:
    if len(before) != len(after):
        return True
    return any(
        b.shape != a.shape or not np.array_equal(b, a, equal_nan=True)
        for b, a in zip(before, after, strict=True)
    )


def within(
    tolerance: Tolerance, case: Case, dtype: DType, expected: Outputs, got: Outputs, slack: float
) -> bool:
    if len(expected) != len(got) or any(
        e.shape != g.shape for e, g in zip(expected, got, strict=True)
    ):
        return False
    # A sampler's bound is statistical already; widening it would blur the bug formulas together.
    slack = 1.0 if isinstance(tolerance, BinomialTolerance) else max(slack, 1.0)
    bounds = tolerance.bound(case, dtype, expected)
    for e, g, b in zip(expected, got, bounds, strict=True):
        with np.errstate(invalid="ignore"):  # equal infinities agree, and so do NaNs
            error = np.where((g == e) | (np.isnan(g) & np.isnan(e)), 0.0, np.abs(g - e))
        if np.any(np.isnan(error)) or np.any(error > slack * b):
            return False
    return True


@dataclass
class Outcome:
    """One run of the implementation on one case."""

    expected: Outputs
    got: Outputs | None = None
    problem: str | None = None
    """Why the case fails; None when it passes."""
    diagnosis: list[Diagnosis] = field(default_factory=list)
    """Contract bugs seen on this case."""
    kind: str = "value"
    abs_error: float = 0.0
    warnings: list[Diagnosis] = field(default_factory=list)
    """Hazards seen on this case that are harmless in context (``hazards="warn"``)."""


Hazards = Literal["warn", "fail"]

HAZARDS = ("target_with_gradient", "gradient_into_target")
"""Contract bugs that are harmless in a loop whose target is made under ``torch.no_grad()``
upstream (the usual way): a loss without ``.detach()`` given such a target, and a target function
without ``no_grad`` whose result only meets a loss that detaches it."""

HAZARD_REASON = (
    "harmless where the target is made under torch.no_grad() upstream, or the loss detaches it, "
    "as in most training loops; check_update judges it in the whole step "
    '(hazards="fail" makes it a failure here)'
)


def contract_diagnosis(bug: str, evidence: str) -> Diagnosis:
    known = CONTRACT_BUGS[bug]
    return Diagnosis(bug, known.title, known.fix, evidence)


# Words in an error message that say what kind of mismatch made the implementation raise.
_DTYPE_WORDS = ("dtype", "scalar type", "expected type", "float", "double", "long", "bool", "int64")
_SHAPE_WORDS = ("shape", "size", "dimension", "dim ", "broadcast", "index", "out of range", "match")


def crash_diagnosis(error: Exception, evidence: str) -> Diagnosis:
    """The ``crash`` diagnosis, its fix fitted to the error: a dtype error points at the dtypes of
    the minimal input, a shape or index error at sizes of one (the minimal input is printed above
    the diagnosis in the report)."""
    known = CONTRACT_BUGS["crash"]
    message = f"{type(error).__name__} {error}".lower()
    fix = known.fix
    if isinstance(error, TypeError) or any(word in message for word in _DTYPE_WORDS):
        fix += "; the error is about types: compare the dtypes it expects with the input's"
    elif isinstance(error, IndexError) or any(word in message for word in _SHAPE_WORDS):
        fix += "; a size of one (B = 1, one action, one feature) is a common cause"
    return Diagnosis("crash", known.title, fix, evidence)


class Runner:
    """Runs an implementation on cases and checks each run against the contract."""

    def __init__(
        self,
        equation: Equation,
        implementation: Callable[..., Any],
        backend: Backend,
        hazards: Hazards = "fail",
        conventions: Conventions | None = None,
    ) -> None:
        self.hazards: Hazards = hazards
        self.conventions = conventions or Conventions()
        """The layout the implementation takes its arguments in (rlverify's by default)."""
        self.equation = equation
        self.implementation = implementation
        self.backend: Backend = backend

    # building the arguments

    def arguments(
        self, case: Case, layout: Layout | None, dtype: DType
    ) -> tuple[list[Any], dict[str, Any]]:
        args, kwargs = self.equation.arguments(case, self.backend, dtype)
        one = self._wrap_critic_torch if self.backend == "torch" else self._wrap_critic_numpy

        def wrap(value: Any) -> Any:
            if isinstance(value, list):  # a sequence of critics: each meets the layout
                return [one(item, layout) for item in value]
            return one(value, layout)

        for name in critic_arguments(self.equation):
            if name in kwargs:
                kwargs[name] = wrap(kwargs[name])
            else:
                where = self.equation.positional.index(name)
                args[where] = wrap(args[where])
        return args, kwargs

    def _kept(self, case: Case, dtype: DType, got: Outputs) -> bool:
        """Whether ``got`` is the in-place argument's old value, to rounding."""
        old = [np.asarray(t, dtype=np.float64) for t in case[self.equation.in_place or ""]]
        return within(self.equation.tolerance, case, dtype, old, got, 4.0)

    @staticmethod
    def _wrap_critic_torch(critic: Any, layout: Layout | None) -> Any:
        from rlverify.registry.torch_networks import RecordingCritic

        return RecordingCritic(critic, squeeze=layout == "[B]")

    @staticmethod
    def _wrap_critic_numpy(critic: Any, layout: Layout | None) -> Any:
        return RecordingNumpyCritic(critic, column=layout == "[B, 1]")

    # one run

    def run(self, case: Case, layout: Layout | None, dtype: DType) -> Outcome:
        equation = self.equation
        expected = equation.expected(case)
        outcome = Outcome(expected)
        args, kwargs = self.arguments(case, layout, dtype)
        named = dict(zip(equation.positional, args, strict=True)) | kwargs
        torch_backend = self.backend == "torch"
        if torch_backend:
            self._require_grad(named)
        before = {name: state_of(value) for name, value in named.items()}
        in_place = equation.in_place
        originals = list(named[in_place]) if in_place is not None else None
        # Writes are watched in a target update's target only: clipping may rightly leave a
        # gradient as it was.
        writes = _Writes.on(originals) if torch_backend and in_place == "target" else None

        given_args, given_kwargs = self._given(named)
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                if writes is None:
                    result = self.implementation(*given_args, **given_kwargs)
                else:
                    with writes:
                        result = self.implementation(*given_args, **given_kwargs)
            result = self.conventions.result(equation, result)
        except Exception as error:
            outcome.kind = "crash"
            outcome.problem = f"it raised {type(error).__name__}: {error}{warned(caught)}"
            outcome.diagnosis.append(crash_diagnosis(error, outcome.problem))
            return outcome

        written_in_place = in_place is not None and (torch_backend or result is None)
        if written_in_place:
            where = equation.positional.index(equation.in_place or "")
            call_args = list(args)
            call_args[where] = originals
            result_for_outputs = None
        else:
            call_args, result_for_outputs = list(args), result
            if result is None:
                outcome.kind = "shape"
                outcome.problem = "it returned None"
                outcome.diagnosis.append(contract_diagnosis("returns_nothing", outcome.problem))
                return outcome
        try:
            got = equation.outputs(case, result_for_outputs, call_args, kwargs)
        except Exception as error:
            outcome.kind = "shape"
            outcome.problem = f"its result could not be read: {error}"
            outcome.diagnosis.append(contract_diagnosis("wrong_shape", outcome.problem))
            return outcome
        outcome.got = got

        shape_problem = self._shapes(expected, got)
        if shape_problem is not None:
            outcome.kind = "shape"
            outcome.problem = shape_problem.evidence + warned(caught)
            outcome.diagnosis.append(shape_problem)
            return outcome

        comparison = equation.compare(case, dtype, expected, got)
        over = ""
        if not comparison.within_tolerance and equation.repeated_calls is not None:
            # a sampler may draw one random number per call: judge it over calls instead
            repeated = self._over_calls(case, layout, dtype)
            if repeated is not None:
                got = outcome.got = repeated
                comparison = equation.compare(case, dtype, expected, got)
                over = f" over {equation.repeated_calls.calls} calls on the same rows"
        outcome.abs_error = comparison.max_abs_error
        # The target of an update is its output (NumPy code may also update it in place): only the
        # other arguments must be left alone.
        modified = [
            name
            for name, value in named.items()
            if name != in_place and changed(before[name], state_of(value))
        ]
        if not comparison.within_tolerance:
            outcome.problem = (
                f"max abs error {comparison.max_abs_error:.3g}{over} exceeds the tolerance "
                f"({equation.tolerance.describe()}) by {comparison.worst_excess:.3g}"
            ) + warned(caught)
            written = writes is not None and writes.seen
            if written and not modified and self._kept(case, dtype, got):
                # τθ′ + (1 − τ)θ′ rounds back to about θ′: written, but not moved
                outcome.diagnosis.append(
                    contract_diagnosis(
                        "target_mixed_with_itself",
                        "the target tensors were written in place, but keep their old values "
                        "(to rounding)",
                    )
                )
            elif written_in_place and not changed(before[in_place], state_of(originals)):  # type: ignore[index]
                bug = "updates_online" if modified else "target_not_updated"
                evidence = "after the call the target tensors hold their old values"
                if modified:
                    evidence += f"; {', '.join(modified)} changed"
                outcome.diagnosis.append(contract_diagnosis(bug, evidence))
            outcome.diagnosis += self._critic_probe(case, named)
            return outcome

        outcome.kind = "contract"
        if modified:
            bug = "updates_online" if in_place is not None else "modifies_input"
            outcome.problem = f"it modified {', '.join(modified)} in place"
            outcome.diagnosis.append(contract_diagnosis(bug, outcome.problem))
            return outcome
        if torch_backend:
            problem = self._gradients(case, dtype, named, result, outcome.warnings)
            if problem is not None:
                outcome.problem = problem.evidence
                outcome.diagnosis.append(problem)
        if outcome.problem is None:
            outcome.kind = "value"
        return outcome

    def _given(self, named: dict[str, Any]) -> tuple[list[Any], dict[str, Any]]:
        """The arguments as the implementation receives them, in :attr:`conventions`' layout."""
        given = self.conventions.arguments(self.equation, named)
        return (
            [given[name] for name in self.equation.positional],
            {name: given[name] for name in self.equation.keyword},
        )

    def _over_calls(self, case: Case, layout: Layout | None, dtype: DType) -> Outputs | None:
        """The outputs of :attr:`~rlverify.registry.Equation.repeated_calls` calls on the case's
        rows (one generator, advancing), or ``None`` where a call raises or returns what cannot
        be read: then the one call's verdict stands."""
        equation = self.equation
        repeated = equation.repeated_calls
        assert repeated is not None
        once = repeated.case(case)
        args, kwargs = self.arguments(once, layout, dtype)
        given_args, given_kwargs = self._given(
            dict(zip(equation.positional, args, strict=True)) | kwargs
        )
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the first call's warnings are reported already
                results = [
                    self.conventions.result(
                        equation, self.implementation(*given_args, **given_kwargs)
                    )
                    for _ in range(repeated.calls)
                ]
            return repeated.outputs(case, results)
        except Exception:
            return None

    def _shapes(self, expected: Outputs, got: Outputs) -> Diagnosis | None:
        want = [e.shape for e in expected]
        have = [g.shape for g in got]
        if want == have:
            return None
        evidence = f"the result has shape {shape_list(have)}, the contract's is {shape_list(want)}"
        if len(want) == len(have) == 1 and len(want[0]) == 1:
            (B,) = want[0]
            if have[0] in {(B, B), (B, 1)}:
                return contract_diagnosis("broadcast", evidence)
            if have[0] == ():
                return contract_diagnosis("batch_of_one", evidence)
        return contract_diagnosis("wrong_shape", evidence)

    def _require_grad(self, named: dict[str, Any]) -> None:
        contract = self.equation.contract
        wanted: list[str] = []
        if contract.result_without_gradient:
            wanted += list(named)
        wanted += list(contract.no_gradient_into)
        if contract.gradient is not None:
            wanted.append(contract.gradient.argument)
        for name in wanted:
            value = named[name]
            if is_tensor(value) and value.is_floating_point():
                value.requires_grad_(True)

    def _hazard(self, bug: str, evidence: str, warned_of: list[Diagnosis]) -> Diagnosis | None:
        """A hazard as a failure, or (``hazards="warn"``) as a warning with the reason."""
        if self.hazards == "fail":
            return contract_diagnosis(bug, evidence)
        warned_of.append(contract_diagnosis(bug, f"{evidence}; {HAZARD_REASON}"))
        return None

    def _gradients(
        self,
        case: Case,
        dtype: DType,
        named: dict[str, Any],
        result: Any,
        warned_of: list[Diagnosis],
    ) -> Diagnosis | None:
        import torch

        contract = self.equation.contract
        tensors = [result] if isinstance(result, torch.Tensor) else []
        if isinstance(result, (list, tuple)):
            tensors = [t for t in result if isinstance(t, torch.Tensor)]
        for name in contract.grad_untouched:
            value = named[name]
            modules = value if isinstance(value, (list, tuple)) else [value]
            if any(p.grad is not None for module in modules for p in module.parameters()):
                return contract_diagnosis(
                    "grad_written", f"after the call {name}'s parameters have a .grad"
                )
        if contract.result_without_gradient and any(t.requires_grad for t in tensors):
            hazard = self._hazard(
                "target_with_gradient",
                "the result requires grad although it is a target",
                warned_of,
            )
            if hazard is not None:
                return hazard
        for name in contract.no_gradient_into:
            if tensors and tensors[0].requires_grad:
                (grad,) = torch.autograd.grad(
                    tensors[0].sum(), [named[name]], allow_unused=True, retain_graph=True
                )
                if grad is not None:
                    hazard = self._hazard(
                        "gradient_into_target",
                        f"the result's gradient reaches {name} (d loss / d {name} is not None)",
                        warned_of,
                    )
                    if hazard is not None:
                        return hazard
        check = contract.gradient
        if check is None:
            return None
        target = named[check.argument]
        params = list(target.parameters()) if isinstance(target, torch.nn.Module) else [target]
        if not tensors or not tensors[0].requires_grad:
            return contract_diagnosis(
                "no_gradient", f"the result does not require grad w.r.t. {check.argument}"
            )
        grads = torch.autograd.grad(tensors[0].sum(), params, allow_unused=True)
        if all(g is None for g in grads):
            return contract_diagnosis("no_gradient", f"no gradient reaches {check.argument}")
        got = [
            np.zeros(tuple(p.shape)) if g is None else g.detach().cpu().double().numpy()
            for g, p in zip(grads, params, strict=True)
        ]
        expected = check.expected(case)
        if not within(check.tolerance, case, dtype, expected, got, 1.0):
            return contract_diagnosis(
                "wrong_gradient",
                f"d result / d {check.argument}: expected {format_outputs(expected)}, "
                f"got {format_outputs(got)}",
            )
        return None

    def _critic_probe(self, case: Case, named: dict[str, Any]) -> list[Diagnosis]:
        critic_at = self.equation.contract.critic_at
        if critic_at is None:
            return []
        critic_name, actor_name, states_name = critic_at
        calls = named[critic_name].calls
        states = np.asarray(case[states_name], dtype=np.float64)
        actions = case[actor_name].numpy_actor()(states)
        if not calls:
            return [contract_diagnosis("wrong_action", f"{critic_name} was never called")]
        for s, a in calls:
            if (
                s is not None
                and a is not None
                and s.shape == states.shape
                and a.shape == actions.shape
                and np.allclose(s, states, rtol=1e-3, atol=1e-3)
                and np.allclose(a, actions, rtol=1e-3, atol=1e-3)
            ):
                return []
        s, a = calls[0]
        return [
            contract_diagnosis(
                "wrong_action",
                f"{critic_name} was called with states of shape {np.shape(s)} and actions "
                f"{format_value(a)}; expected {states_name} and {actor_name}({states_name}) = "
                f"{format_value(actions)}",
            )
        ]


def checks_done(equation: Equation, backend: Backend) -> tuple[str, ...]:
    checks = ["values against the reference", "result shapes"]
    checks.append(
        "only the target changes" if equation.in_place is not None else "inputs left unmodified"
    )
    contract = equation.contract
    if critic_arguments(equation):
        checks.append("critics returning [B] and [B, 1]")
    if backend == "torch":
        if contract.result_without_gradient:
            checks.append("result computed without gradient")
        if contract.no_gradient_into:
            checks.append(f"no gradient into {', '.join(contract.no_gradient_into)}")
        if contract.gradient is not None:
            checks.append(f"gradient w.r.t. {contract.gradient.argument}")
        if contract.grad_untouched:
            checks.append(f".grad of {', '.join(contract.grad_untouched)} untouched")
    return tuple(checks)


@contextlib.contextmanager
def single_threaded(backend: Backend) -> Iterator[None]:
    """Run torch on one thread while checking: the inputs are tiny, and on a loaded machine waking
    a pool of threads costs a thousand times more than the work itself."""
    if backend != "torch":
        yield
        return
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def equation_inputs(equation: Equation) -> st.SearchStrategy[tuple[Case, Layout | None]]:
    """The equation's cases, each with the layout its critics return (``None`` without critics)."""
    layouts: st.SearchStrategy[Layout | None] = (
        st.sampled_from(("[B, 1]", "[B]")) if _has_critics(equation) else st.none()
    )
    return st.tuples(equation.cases(), layouts)


def critic_arguments(equation: Equation) -> tuple[str, ...]:
    """The arguments that hold critics (or sequences of them), which the kit feeds in both layouts:
    :attr:`~rlverify.registry.Contract.critics`, else the critic that ``critic_at`` names."""
    contract = equation.contract
    if contract.critics:
        return contract.critics
    return (contract.critic_at[0],) if contract.critic_at is not None else ()


def _has_critics(equation: Equation) -> bool:
    return bool(critic_arguments(equation))


class _Writes:
    """Whether a call wrote into the target's tensors (an in-place torch op on their storage, also
    through ``.data``), whatever it wrote: a target mixed with itself is written but keeps its
    values, a rebound one is not written at all."""

    def __init__(self, pointers: set[int]) -> None:
        from torch.overrides import TorchFunctionMode

        self.pointers = pointers
        self.seen = False
        outer = self

        class Mode(TorchFunctionMode):
            def __torch_function__(
                self, func: Any, types: Any, args: Any = (), kwargs: Any = None
            ) -> Any:
                name = getattr(func, "__name__", "")
                in_place = name.endswith("_") and not name.endswith("__")
                if (in_place or name.startswith("__i")) and args:
                    outer.note(args[0])
                return func(*args, **(kwargs or {}))

        self.mode = Mode()

    @classmethod
    def on(cls, tensors: list[Any] | None) -> _Writes | None:
        """A watch on ``tensors``' storage, or ``None`` where nothing can be watched (no tensors,
        or torch's function modes failed the self-check: then no write is ever seen, and the
        values alone decide, as without this watch)."""
        import torch

        if not tensors or not all(isinstance(t, torch.Tensor) for t in tensors):
            return None
        if not _writes_can_be_watched():
            return None
        return cls({t.untyped_storage().data_ptr() for t in tensors})

    @classmethod
    def on_storage(cls, tensor: Any) -> _Writes:
        return cls({tensor.untyped_storage().data_ptr()})

    def note(self, written: Any) -> None:
        import torch

        for t in written if isinstance(written, (list, tuple)) else (written,):
            if isinstance(t, torch.Tensor) and t.untyped_storage().data_ptr() in self.pointers:
                self.seen = True

    def __enter__(self) -> _Writes:
        self.mode.__enter__()  # type: ignore[no-untyped-call]
        return self

    def __exit__(self, *exc: object) -> None:
        self.mode.__exit__(*exc)  # type: ignore[no-untyped-call]


_WATCH_WORKS: list[bool] = []  # the self-check's verdict, once per process


def _writes_can_be_watched() -> bool:
    """Once per process: torch.overrides.TorchFunctionMode is not in torch's ``__all__``, so check
    that a mode sees an in-place write into a watched tensor (``Tensor.mul_`` and ``.data.copy_``)
    and not one into another tensor; on any difference or error warn once and watch nothing."""
    if not _WATCH_WORKS:
        try:
            import torch

            watched, other = torch.zeros(2), torch.zeros(2)
            direct, through_data, elsewhere = (_Writes.on_storage(watched) for _ in range(3))
            with direct:
                watched.mul_(1.0)
            with through_data:
                watched.data.copy_(watched)
            with elsewhere:
                other.add_(1.0)
            works = direct.seen and through_data.seen and not elsewhere.seen
            reason = "it missed a write or saw one into another tensor"
        except Exception as error:  # a missing class, another signature
            works, reason = False, f"{type(error).__name__}: {error}"
        if not works:
            warnings.warn(
                "check_equation cannot watch in-place writes with torch.overrides.TorchFunctionMode "
                f"({reason}); a target update that mixes the target with itself is then reported "
                "by its values only",
                RuntimeWarning,
                stacklevel=2,
            )
        _WATCH_WORKS.append(works)
    return _WATCH_WORKS[0]
