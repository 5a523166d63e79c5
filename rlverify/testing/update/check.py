"""``check_update``: drive a user's whole update step against the reference.

Hypothesis draws step cases (:mod:`rlverify.registry.steps.cases`); the kit builds the networks and
optimisers, calls the user's step twice (on two batches: the second call shows gradients left over
from the first), records every optimiser step (:mod:`rlverify.testing.update.runner`) and judges,
in float64 against the reference (:mod:`rlverify.registry.steps.model`):

1. the structure: each optimiser stepped exactly once per call, and no other optimiser;
2. the gradient each optimiser applied: the reference loss's gradient with respect to its own
   parameters (the critic's first; the actor's at the updated or at the old critic, both accepted);
3. that the online networks changed only by their optimiser's step;
4. the target networks after each call: untouched by a DQN step, the soft update of the *updated*
   online networks after a DDPG step;
5. that nothing else was written: the batch, the optimisers' settings.

A failure is shrunk to a minimal case and diagnosed by the step hypotheses
(:mod:`rlverify.registry.steps.hypotheses`) that reproduce everything the step did. A named bug is
then absorbed in the model and the search runs again, to name what else differs (up to
:data:`MAX_DEVIATIONS` in all).
"""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from rlverify.errors import ConfigError
from rlverify.registry.steps.algorithms import STEP_ALGORITHMS, step_algorithm
from rlverify.registry.steps.cases import StepCase, calls_per_case
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.wiring import TargetUpdate, Wiring
from rlverify.testing._core import signature_mismatch, single_threaded
from rlverify.testing.conventions import Conventions
from rlverify.testing.update.context import CONTEXT
from rlverify.testing.update.declared import (
    check_critic_scale,
    check_target_update,
    declared_clauses,
    declared_library,
    declared_log_det,
    declared_temperature,
)
from rlverify.testing.update.diagnose import (
    Finding,
    absorb_structure,
    diagnose,
    diagnose_case,
)
from rlverify.testing.update.expectation import Expectation
from rlverify.testing.update.judge import Verdict, judge
from rlverify.testing.update.report import (
    Deviation,
    Problem,
    StepDiagnosis,
    UpdateMismatch,
    UpdateReport,
    contract,
    in_library,
)
from rlverify.testing.update.runner import (
    OptimizerFactory,
    SteppedElsewhere,
    default_optimizer,
    run_step,
)
from rlverify.testing.update.search import Counterexample, Options, Search, search_cases

__all__ = [
    "MAX_DEVIATIONS",
    "check_on_case",
    "check_update",
    "critic_optimizers",
    "form_of",
    "look_again_examples",
]

MAX_DEVIATIONS = 4
"""The most deviations one check names: each one after the first costs another search."""


def look_again_examples(max_examples: int) -> int:
    """The examples of each search after a bug is absorbed: a third of the first search's (at least
    20), since a step that passes it costs them all, and a bug is found within the first few."""
    return min(max_examples, max(20, max_examples // 3))


def form_of(record: StepAlgorithm, step: Callable[..., Any]) -> int:
    """The optimiser layout ``step`` declares: read from its signature (the default for a step
    whose signature cannot be read or takes ``**kwargs`` only)."""
    try:
        parameters = frozenset(inspect.signature(step).parameters)
    except (TypeError, ValueError):
        return 0
    return record.form_of(parameters)


def critic_optimizers(algorithm: str, step: Callable[..., Any]) -> int:
    """How many critic optimisers ``step`` declares for ``algorithm``: 2 for TD3's one-optimiser-
    per-critic form, else 1 (the number of the form, from 1)."""
    return form_of(step_algorithm(algorithm), step) + 1


def _warm_up() -> None:
    """Building the first optimiser of a process imports torch's compiler stack (seconds): do it
    before the clock starts, so that the time to a counterexample is the search's."""
    import torch

    torch.optim.SGD([torch.zeros(1, requires_grad=True)], lr=0.1)


@dataclass
class _Outcome:
    """What a check found: the passing runs' verdicts, or the first problem and its diagnosis."""

    examples: int
    verdicts: list[Verdict] = field(default_factory=list)
    problem: Problem | None = None
    case: StepCase | None = None
    diagnosis: list[StepDiagnosis] = field(default_factory=list)
    note: str | None = None
    first_failure: float | None = None
    flaky: bool = False
    deviations: list[Deviation] = field(default_factory=list)


Explore = Callable[[StepAlgorithm, int, Wiring, float], _Outcome]
"""Runs the step (on drawn cases, or on one case) for the record, the step's form, the right wiring
and the time the check started."""


def _check(
    algorithm: str,
    step: Callable[..., Any],
    *,
    loss: Literal["mse", "huber"],
    max_grad_norm: float | None,
    layout: str,
    explore: Explore,
    target_update: TargetUpdate | None = None,
    declared: dict[str, Any] | None = None,
    library: str | None = None,
) -> tuple[UpdateReport | None, UpdateMismatch | None]:
    """The one sequence of a step check: the record, the signature, the runs, then the report or
    the mismatch with its diagnosis."""
    record = step_algorithm(algorithm)
    if not isinstance(step, SteppedElsewhere):  # elsewhere, no optimiser is built here
        _warm_up()
    started = time.perf_counter()
    form = form_of(record, step)
    mismatch = signature_mismatch(
        step, ("batch",), record.signature(form), adapter_name="step", optional=(CONTEXT,)
    )
    if mismatch is not None:
        return None, UpdateMismatch(
            algorithm=record.name,
            kind="signature",
            problem=mismatch.message(),
            case=None,
            details=(),
            diagnosis=[contract("signature", mismatch.reason), *_sibling_signature(record, step)],
            examples=0,
            seconds_to_counterexample=0.0,
            seconds=time.perf_counter() - started,
            conventions=layout,
        )
    wiring = record.wiring(
        loss=loss, clip=max_grad_norm, target_update=target_update, **(declared or {})
    )
    with single_threaded():
        outcome = explore(record, form, wiring, started)
    problem = outcome.problem
    if problem is None:
        return UpdateReport(
            algorithm=record.name,
            examples=outcome.examples,
            seconds=time.perf_counter() - started,
            checks=(*record.what_is_checked(wiring, form), *declared_clauses(declared or {})),
            conventions=layout,
            order=_order(outcome.verdicts),
            actor_gradient_at=_actor_at(outcome.verdicts) if record.actors else None,
            warnings=_warnings(outcome.verdicts),
        ), None
    elapsed = time.perf_counter() - started
    return None, UpdateMismatch(
        algorithm=record.name,
        kind=problem.kind,
        problem=problem.text,
        case=outcome.case,
        details=problem.details,
        diagnosis=in_library([*outcome.diagnosis, *problem.named], library),
        examples=outcome.examples,
        seconds_to_counterexample=(
            elapsed if outcome.first_failure is None else outcome.first_failure
        ),
        seconds=elapsed,
        conventions=layout,
        flaky=outcome.flaky,
        note=outcome.note,
        deviations=[
            replace(d, diagnosis=tuple(in_library(d.diagnosis, library)))
            for d in outcome.deviations
        ],
    )


def _sibling_signature(record: StepAlgorithm, step: Callable[..., Any]) -> list[StepDiagnosis]:
    """A sibling record whose step signature the step has (a DDPG step checked as TD3)."""
    found = []
    for name in record.siblings:
        sibling = STEP_ALGORITHMS.get(name)
        if sibling is None:
            continue
        form = form_of(sibling, step)
        if (
            signature_mismatch(step, ("batch",), sibling.signature(form), optional=(CONTEXT,))
            is None
        ):
            found.append(
                StepDiagnosis(
                    "wrong_algorithm",
                    f"this step has the signature of a {name} step, not of a {record.name} step",
                    f'check it as check_update("{name}", ...)',
                    f"its keywords are {name}'s: {', '.join(sibling.signature(form))}",
                )
            )
    return found


def _looked_again(
    options: Options,
    outcome: _Outcome,
    counterexample: Counterexample,
    findings: list[Finding],
    max_examples: int,
    started: float,
    shrink: bool,
) -> None:
    """Absorb the first bug named in the model, search again, and add what else differs to
    ``outcome.deviations``, until nothing does, or nothing more is named, or
    :data:`MAX_DEVIATIONS` are found."""
    absorbed = _absorbed_names(findings, counterexample.problem)
    model = _absorb(options, options.expectation, counterexample, findings)
    while model is not None and 1 + len(outcome.deviations) < MAX_DEVIATIONS:
        again = replace(options, absorbed=model)
        search: Search = search_cases(again, look_again_examples(max_examples), started, shrink)
        outcome.examples += search.examples
        if not search.minimal:
            return
        found = search.minimal[0]
        problem = found.problem
        named: list[Finding] = []
        if problem.kind == "value":
            named, _ = diagnose(again, found, search.failures)
        diagnosis = (*(f.diagnosis for f in named), *problem.named)
        outcome.deviations.append(
            Deviation(
                problem.kind, problem.text, diagnosis, tuple(problem.details), tuple(absorbed)
            )
        )
        absorbed += _absorbed_names(named, problem)
        model = _absorb(again, model, found, named)


def _absorbed_names(findings: list[Finding], problem: Problem) -> list[str]:
    """The bugs the next model absorbs: the first finding's (and those absorbed with it), else the
    first bug the problem names."""
    if findings:
        return [f.diagnosis.bug for f in findings if f.model is findings[0].model]
    return [d.bug for d in problem.named[:1]]


def _absorb(
    options: Options, model: Expectation, found: Counterexample, findings: list[Finding]
) -> Expectation | None:
    """The model with the first bug named absorbed; ``None`` when it names none the model can
    take in."""
    if findings:
        return findings[0].model
    return absorb_structure(options.record, model, found.case, found.run, found.problem)


def check_update(
    algorithm: str,
    step: Callable[..., Any],
    *,
    max_examples: int = 100,
    loss: Literal["mse", "huber"] = "mse",
    max_grad_norm: float | None = None,
    conventions: Conventions | None = None,
    optimizer: OptimizerFactory | None = None,
    shrink: bool = True,
    target_update: TargetUpdate | None = None,
    temperature_loss: Literal["log_alpha", "alpha"] | None = None,
    log_det_epsilon: float | None = None,
    library: str | None = None,
) -> UpdateReport:
    """Check a whole update step of ``algorithm`` against rlverify's reference.

    The step does one update, called as (the batch positionally, the rest by keyword):

    - ``"dqn"``, ``"double_dqn"``: ``step(batch, *, q_network, target_network, optimizer, gamma)``:
      one gradient step of the mean squared TD error (or Huber, with ``loss="huber"``) on the
      batch; the target network is not updated.
    - ``"ddpg"``: ``step(batch, *, actor, critic, actor_target, critic_target, actor_optimizer,
      critic_optimizer, gamma, tau)``: the critic's step, the actor's step, and the soft update of
      both targets.
    - ``"sac"``: ``step(batch, *, actor, critic_1, critic_2, critic_1_target, critic_2_target,
      log_alpha, actor_optimizer, alpha_optimizer, critic_optimizer, gamma, tau, target_entropy,
      noise, next_noise)``: the critics on ``y = r + γ(1 − terminated)(min_k Q'_k(s', a') −
      α log π(a'|s'))`` with ``a'`` from the online actor at ``next_noise``, the actor on
      ``mean(α log π(ã|s) − min_k Q_k(s, ã))`` at ``noise``, ``log_alpha`` on
      ``−log α·(log π + H̄)`` (``temperature_loss="alpha"``: CleanRL's ``−α·(log π + H̄)``), the
      soft update of both critic targets; α is ``exp(log_alpha)`` as the call found it. The
      actor is a :class:`~rlverify.registry.torch_networks.GaussianActor` (``s ↦ (mean,
      log_std)``); ``noise`` and ``next_noise`` are standard normal ``[B, A]`` draws of the kit
      (use ``rlverify.torch.squashed_gaussian``). The temperature's log π may be the actor's
      before its step at ``noise`` (Stable-Baselines3's order) or after it (CleanRL's), at
      ``noise`` or, for a step that declares ``temperature_noise``, at that fresh draw. A step
      that declares ``alpha`` in place of ``log_alpha``, ``alpha_optimizer`` and
      ``target_entropy`` has a fixed temperature.
    - ``"td3"``: ``step(batch, *, actor, critic_1, critic_2, actor_target, critic_1_target,
      critic_2_target, actor_optimizer, critic_optimizer, gamma, tau, noise, noise_clip,
      policy_delay, n_updates)``: the critic step on the sum of both critics' squared errors to
      ``y = r + γ(1 − terminated)·min_k Q'_k(s', clip(π'(s') + clip(noise, −c, c), −1, 1))``
      (``critic_optimizer`` owns both critics); then, when ``n_updates % policy_delay == 0``, the
      actor step on ``−Q_1(s, π(s)).mean()`` and the soft update of the three targets. ``noise``
      is the smoothing noise ``σ·N(0, 1)``, ``[B, A]``, drawn by the kit (use it where the step
      would call ``randn``); ``n_updates`` counts the calls from 1, as Stable-Baselines3's
      ``_n_updates``. The kit calls a TD3 step ``2 · policy_delay`` times. A TD3 step that
      declares ``critic_1_optimizer`` and ``critic_2_optimizer`` in place of
      ``critic_optimizer`` gets one optimiser per critic (Tianshou's form; read from the
      signature), each judged on its own critic's loss.

    ``batch`` is a :class:`~rlverify.testing.Batch`; the networks are ordinary
    :class:`torch.nn.Module`\\ s (a Q-network maps ``[B, F]`` to ``[B, A]``, an actor ``[B, F]`` to
    ``[B, A]`` in [-1, 1], a critic ``(observations, actions)`` to ``[B, 1]``), the optimisers are
    ordinary torch optimisers over the online networks' parameters.

    Args:
        algorithm: ``"dqn"``, ``"double_dqn"``, ``"ddpg"``, ``"td3"`` or ``"sac"``.
        step: the update step.
        max_examples: Hypothesis examples (each calls the step twice).
        loss: the TD loss the step minimises: ``"mse"`` (the handout's) or ``"huber"`` (smooth L1
            with δ = 1, as Stable-Baselines3's DQN).
        max_grad_norm: the step clips the (critic's) gradient norm to this value before the step
            (``torch.nn.utils.clip_grad_norm_``); ``None``: no clipping. An element-wise clamp
            (``p.grad.clamp_(-c, c)``, ``clip_grad_value_``) is declared as
            ``conventions=Conventions(clip_grad_value=c)``.
        conventions: the batch layout the step expects (default: :class:`~rlverify.testing.Batch`'s),
            and what the step makes of its gradients by design: an element-wise clamp
            (``clip_grad_value``), a factor in front of its critics' loss
            (``critic_loss_scale``, Stable-Baselines3's SAC's ``0.5``).
        optimizer: builds the optimiser of each online network from its parameters (default: SGD,
            lr = 0.1). Any torch optimiser works: the kit judges the gradient each one applied.
        shrink: shrink a failing case to a minimal one (the default).
        target_update: for ``"dqn"`` and ``"double_dqn"``, the target update a step makes
            inside itself (:class:`~rlverify.testing.TargetUpdate`: soft with τ on every call,
            a copy every N calls, after or before the gradient step); the kit predicts the target
            network after each call and calls the step a multiple of N times per example.
            ``None``: the step leaves its target alone.

        temperature_loss: for ``"sac"``, the temperature loss the step minimises:
            ``"log_alpha"`` (``−log α·(log π + H̄)``, the default) or ``"alpha"``
            (``−α·(log π + H̄)``, CleanRL's).
        log_det_epsilon: for ``"sac"``, the ε of a step that writes the tanh correction of its
            log-density as ``log(1 − tanh² u + ε)`` (Stable-Baselines3's and CleanRL's ``1e-6``,
            Tianshou's float32 machine epsilon) instead of the exact ``2(log 2 − u −
            softplus(−2u))``; the kit computes log π the same way. ``None`` (the default): the
            exact form; an undeclared ε is named ``epsilon_in_log_det``.
        library: the library the step comes from (``"stable-baselines3"``, ``"tianshou"``,
            ``"torchrl"``, ``"cleanrl"``; the adapters of :mod:`rlverify.testing.adapters` say
            theirs): where a named bug's record has a fix in that library's own terms (a setting,
            a line), the report gives that fix instead of the general one.

    Returns:
        An :class:`UpdateReport` when every example agrees.

    Raises:
        UpdateMismatch: on the first disagreement (or a step whose signature does not fit), with
            the minimal case, expected against got per parameter group, and a diagnosis.
        rlverify.errors.ConfigError: for an unknown algorithm, a step that is not callable, or a
            bad option.
    """
    __tracebackhide__ = True  # pytest shows the report, not the kit's frames and locals
    step_algorithm(algorithm)
    if not callable(step):
        raise ConfigError(f"step must be callable, got {type(step).__name__}")
    if loss not in ("mse", "huber"):
        raise ConfigError(f"loss must be 'mse' or 'huber', got {loss!r}")
    if max_grad_norm is not None and not (max_grad_norm > 0):
        raise ConfigError(f"max_grad_norm must be positive or None, got {max_grad_norm!r}")
    if max_examples < 1:
        raise ConfigError(f"max_examples must be at least 1, got {max_examples!r}")
    check_target_update(algorithm, target_update)
    key = declared_library(library)
    declared = declared_temperature(algorithm, temperature_loss)
    declared |= declared_log_det(algorithm, log_det_epsilon)
    calls = 2 if target_update is None else max(2, target_update.every)
    layout = conventions or Conventions()
    check_critic_scale(algorithm, layout)

    def explore(record: StepAlgorithm, form: int, wiring: Wiring, started: float) -> _Outcome:
        options = Options(record, step, wiring, optimizer or default_optimizer, layout, form)
        with calls_per_case(calls):
            search = search_cases(options, max_examples, started, shrink)
        outcome = _Outcome(search.examples, search.verdicts)
        if search.minimal:
            counterexample = search.minimal[0]
            outcome.problem = counterexample.problem
            outcome.case = counterexample.case
            outcome.first_failure = search.first_failure or math.nan
            outcome.flaky = search.flaky
            findings: list[Finding] = []
            if counterexample.problem.kind == "value":
                findings, outcome.note = diagnose(options, counterexample, search.failures)
                outcome.diagnosis = [f.diagnosis for f in findings]
            _looked_again(options, outcome, counterexample, findings, max_examples, started, shrink)
        return outcome

    report, mismatch = _check(
        algorithm,
        step,
        loss=loss,
        max_grad_norm=max_grad_norm,
        layout=layout.describe(),
        explore=explore,
        target_update=target_update,
        declared=declared,
        library=key,
    )
    if mismatch is not None:
        raise mismatch
    assert report is not None
    return report


def check_on_case(
    algorithm: str,
    step: Callable[..., Any],
    case: StepCase,
    batches: Sequence[Any],
    *,
    loss: Literal["mse", "huber"] = "mse",
    max_grad_norm: float | None = None,
    optimizer: OptimizerFactory | None = None,
) -> tuple[UpdateReport | None, UpdateMismatch | None]:
    """Run ``step`` on ``batches`` as given (one per call) and judge it by ``case``, whose batches
    are the truth: the report, or the mismatch (not raised), diagnosed on this one case."""

    def explore(record: StepAlgorithm, form: int, wiring: Wiring, _started: float) -> _Outcome:
        judged = replace(case, form=form)
        run = run_step(
            record, judged, step, optimizer=optimizer or default_optimizer, batches=batches
        )
        model = Expectation(wiring)
        verdict = judge(record, judged, run, model)
        if verdict.problem is None:
            return _Outcome(1, [verdict])
        outcome = _Outcome(1, problem=verdict.problem, case=judged)
        if verdict.problem.kind == "value":
            outcome.diagnosis = diagnose_case(record, judged, run, model)
        return outcome

    return _check(
        algorithm,
        step,
        loss=loss,
        max_grad_norm=max_grad_norm,
        layout="as stored",
        explore=explore,
    )


def _order(verdicts: Sequence[Verdict]) -> str:
    orders = dict.fromkeys(v.order for v in verdicts)
    return "; or ".join(", then ".join(order) for order in orders) or "none"


def _actor_at(verdicts: Sequence[Verdict]) -> str:
    labels = [m for v in verdicts for m in v.actor_labels]
    if labels and all("updated" in m for m in labels) and any(m == {"updated"} for m in labels):
        return "the updated critic"
    if labels and all("old" in m for m in labels) and any(m == {"old"} for m in labels):
        return "the old critic"
    if labels and all(m == {"updated", "old"} for m in labels):
        return "either critic (it moved too little to tell)"
    return "the updated critic on some cases and the old one on others"


def _warnings(verdicts: Sequence[Verdict]) -> tuple[str, ...]:
    written = dict.fromkeys(t for v in verdicts for t in v.target_grads)
    return tuple(
        f"{target}'s parameters hold a .grad after the step: harmless here, since no optimiser "
        "owns them and the updates were right, but the target was computed with gradient; under "
        "torch.no_grad() it costs less memory and time"
        for target in written
    )
