"""The false-alarm run: every correct implementation the kit's tests and conformance rows hold,
checked at the thorough profile's example count.

``python -m tools.false_alarms [--examples N] [--step-examples N]`` (``nox -s false_alarms``), from
the repository root, checks, with ``check_equation``: rlverify.torch and rlverify.reference for every equation, the independently
written implementations (``tests/testing/independent.py``), the layouts of
``test_equation_conventions.py`` with their ``conventions=``, the rearranged linear schedules and
one-coin-per-call ε-greedy; with ``check_update``: the correct steps of ``test_check_update.py``
(CleanRL-style, SB3-style with ``[B, 1]`` columns, summed losses, Adam), rlverify's own agents
through their adapters (``test_own_agents.py``), and the conformance rows expected to agree whose
library is installed. It prints one line per check and the count of false alarms; exit status 1 if
there is any.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any, Literal

Check = tuple[str, Callable[[], object]]


def _function_checks(examples: int) -> Iterator[Check]:
    import rlverify.reference
    import rlverify.torch
    from rlverify.registry import EQUATIONS
    from rlverify.testing import Conventions, check_equation
    from tests.testing import independent
    from tests.testing import test_epsilon_greedy_calls as eps
    from tests.testing import test_equation_conventions as layouts
    from tests.testing import test_schedule_tolerance as schedules

    def equation(name: str, implementation: Any, **options: Any) -> Callable[[], object]:
        return lambda: check_equation(name, implementation, max_examples=examples, **options)

    for record in EQUATIONS:
        yield (
            f"rlverify.torch.{record.name}",
            equation(record.name, getattr(rlverify.torch, record.name)),
        )
        yield (
            f"rlverify.reference.{record.name}",
            equation(record.name, getattr(rlverify.reference, record.name), backend="numpy"),
        )
    for name, implementation in sorted(independent.TORCH.items()):
        yield f"independent torch {name}", equation(name, implementation)
    for name, implementation in sorted(independent.NUMPY.items()):
        yield f"independent numpy {name}", equation(name, implementation, backend="numpy")
    columns = Conventions(columns=True)
    for label, name, implementation, conventions in (
        ("SB3-style [B,1] target", "dqn_td_target", layouts.sb3_target, layouts.SB3),
        ("SB3-style [B,1] loss", "dqn_loss", layouts.sb3_loss, columns),
        ("done_mask target", "dqn_td_target", layouts.mask_target, layouts.MASK),
        ("module soft update", "soft_update", layouts.module_soft_update, layouts.MODULES),
        ("module hard update", "hard_update", layouts.module_hard_update, layouts.MODULES),
    ):
        yield label, equation(name, implementation, conventions=conventions)
    for form in ("sb3_style", "weighted_mean", "from_the_end"):
        yield f"linear schedule {form}", equation("linear_schedule", schedules.FORMS[form])
    yield "one-coin epsilon-greedy (torch)", equation("epsilon_greedy", eps.one_coin)
    yield (
        "one-coin epsilon-greedy (numpy)",
        equation("epsilon_greedy", eps.one_coin_numpy, backend="numpy"),
    )


def _step_checks(examples: int) -> Iterator[Check]:
    from rlverify.agents import DDPG, DQN
    from rlverify.testing import check_update
    from tests.conformance import rows
    from tests.testing import test_check_update as steps
    from tests.testing import test_own_agents as own

    def correct(
        algorithm: str, step: Callable[..., Any], options: dict[str, Any]
    ) -> Callable[[], object]:
        return lambda: check_update(algorithm, step, max_examples=examples, **options)

    for algorithm, step, options in steps.CORRECT:
        label = f"{algorithm} {step.__name__} {'-'.join(options) or 'default'}"
        yield label, correct(algorithm, step, options)

    def own_dqn(double_q: bool, loss: Literal["mse", "huber"] = "mse") -> Callable[[], object]:
        def run() -> object:
            agent = DQN("CartPole-v1", seed=0)
            agent.config = dataclasses.replace(agent.config, double_q=double_q, loss=loss)
            algorithm = "double_dqn" if double_q else "dqn"
            options = own._options(agent.config)
            return check_update(algorithm, own.dqn_step(agent), max_examples=examples, **options)

        return run

    def own_ddpg() -> object:
        agent = DDPG("Pendulum-v1", seed=0)
        options = own._options(agent.config)
        return check_update("ddpg", own.ddpg_step(agent), max_examples=examples, **options)

    yield "own agent DQN", own_dqn(False)
    yield "own agent Double DQN", own_dqn(True)
    yield "own agent DQN (Huber)", own_dqn(False, "huber")
    yield "own agent DDPG", own_ddpg

    rows.EXAMPLES = examples
    for row in rows.ROWS:
        if row.expected != "agrees":
            continue
        module = row.package.replace("-", "_") if row.package is not None else None
        if module is not None and importlib.util.find_spec(module) is None:
            continue

        def run(row: rows.Row = row) -> object:
            verdict, bugs = row.run()
            if verdict != "agrees":
                raise AssertionError(f"deviates: {bugs}")
            return verdict

        yield f"conformance {row.id} ({row.checked_as})", run


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.false_alarms")
    parser.add_argument("--examples", type=int, default=1000, help="per function check and dtype")
    parser.add_argument("--step-examples", type=int, default=1000, help="per step check")
    parser.add_argument("--only", choices=("functions", "steps"), default=None)
    parser.add_argument(
        "--match", default=None, help="run only the checks whose label contains this (any case)"
    )
    args = parser.parse_args(argv)
    checks: list[Check] = []
    if args.only != "steps":
        checks += list(_function_checks(args.examples))
    if args.only != "functions":
        checks += list(_step_checks(args.step_examples))
    if args.match is not None:
        checks = [(label, run) for label, run in checks if args.match.lower() in label.lower()]
    alarms: list[str] = []
    started = time.perf_counter()
    for label, run in checks:
        began = time.perf_counter()
        try:
            run()
            verdict = "ok"
        except AssertionError as error:
            alarms.append(label)
            verdict = "FALSE ALARM: " + str(error).splitlines()[0]
        print(f"{time.perf_counter() - began:8.1f} s  {label}: {verdict}", flush=True)
    print(
        f"{len(alarms)} false alarms in {len(checks)} checks of correct code "
        f"({args.examples} examples per function check and dtype, {args.step_examples} per step "
        f"check) in {time.perf_counter() - started:.0f} s"
    )
    for label in alarms:
        print(f"  {label}")
    return 1 if alarms else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
