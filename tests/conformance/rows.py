"""The conformance table: each library's real code against each equation and step it implements.

Each :class:`Row` runs one check (``check_equation`` on a target update, ``check_update`` on a step
adapter) and says what it must give: ``"agrees"``, or ``"deviates"`` with the bugs the kit must name
and why the library does it that way. ``nox -s conformance`` runs every row (tests/conformance/
test_conformance.py) and regenerates ``docs/conformance.json``, from which the docs' conformance
table is built (``python -m tests.conformance.rows --write``; ``--check`` fails if the committed
file is stale).
"""

from __future__ import annotations

import argparse
import functools
import importlib.metadata
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

EXAMPLES = 50
"""Hypothesis examples per check (derandomised: the table is the same on every run)."""

TABLE = Path(__file__).resolve().parents[2] / "docs" / "conformance.json"


@dataclass(frozen=True)
class Row:
    library: str
    package: str | None
    """The distribution whose version the row reports (None: not a package)."""
    component: str
    checked_as: str
    run: Callable[[], tuple[str, tuple[str, ...]]]
    """Runs the check: ``("agrees", ())`` or ``("deviates", bugs named)``."""
    expected: str
    expected_bugs: tuple[str, ...] = ()
    declared: str = ""
    """The library's conventions declared to the check (its layout, loss, clipping)."""
    why: str = ""

    @property
    def id(self) -> str:
        return f"{self.library}-{self.component}-{self.checked_as}"

    def version(self) -> str:
        if self.package is None:
            return "master fe8d8a03 (2026-04-20), written out"
        return importlib.metadata.version(self.package)


def _equation(
    name: str, implementation: Callable[[], Callable[..., Any]]
) -> Callable[[], tuple[str, tuple[str, ...]]]:
    def run() -> tuple[str, tuple[str, ...]]:
        from rlverify.testing import EquationMismatch, check_equation

        try:
            check_equation(name, implementation(), max_examples=EXAMPLES)
        except EquationMismatch as error:
            return "deviates", error.bugs
        return "agrees", ()

    return run


def _step(make: Callable[[], Any]) -> Callable[[], tuple[str, tuple[str, ...]]]:
    def run() -> tuple[str, tuple[str, ...]]:
        from rlverify.testing import UpdateMismatch

        adapter = make()
        try:
            adapter.check(max_examples=EXAMPLES)
        except UpdateMismatch as error:
            return "deviates", error.bugs
        return "agrees", ()

    return run


def _sb3(name: str) -> Any:
    import stable_baselines3

    return getattr(stable_baselines3, name)


def _sb3_dqn() -> Any:
    from rlverify.testing.adapters import sb3

    return sb3.dqn(_sb3("DQN")("MlpPolicy", "CartPole-v1", device="cpu"))


def _sb3_ddpg(name: str) -> Callable[[], Any]:
    def make() -> Any:
        from rlverify.testing.adapters import sb3

        return sb3.ddpg(_sb3(name)("MlpPolicy", "Pendulum-v1", device="cpu"))

    return make


def _sb3_td3() -> Any:
    from rlverify.testing.adapters import sb3

    return sb3.td3(_sb3("TD3")("MlpPolicy", "Pendulum-v1", device="cpu"))


def _sb3_sac(**options: Any) -> Callable[[], Any]:
    def make() -> Any:
        from rlverify.testing.adapters import sb3

        return sb3.sac(_sb3("SAC")("MlpPolicy", "Pendulum-v1", device="cpu", **options))

    return make


def _sb3_sac_undeclared() -> Any:
    """SB3's SAC with its batch layout declared and nothing else."""
    from dataclasses import replace

    from rlverify.testing.adapters import sb3

    adapter = _sb3_sac()()
    return replace(adapter, options={"conventions": sb3.COLUMNS})


def _adapter(module: str, factory: str, **options: Any) -> Callable[[], Any]:
    def make() -> Any:
        return getattr(importlib.import_module(f"rlverify.testing.adapters.{module}"), factory)(
            **options
        )

    return make


def _function(module: str, name: str) -> Callable[[], Callable[..., Any]]:
    return lambda: getattr(importlib.import_module(f"rlverify.testing.adapters.{module}"), name)


SB3_COLUMNS = "[B, 1] float columns"
SB3_SAC = (
    "its critic loss 0.5 · Σ_k MSE (Conventions(critic_loss_scale=0.5)); log(1 − tanh² u + 1e-6) "
    "(log_det_epsilon=1e-6); its target_entropy the kit's (where 'auto' gives −A); the kit's "
    "noise and next_noise for its two rsample draws"
)
TORCHRL_SAC = (
    "its stacked [2, ...] critic parameters loaded from the kit's two critics, their gradients "
    "handed to the kit's critic_optimizer; its TanhNormal on the kit actor's (mean, exp log σ) "
    "(the script's biased-softplus scale is its network's); its log_alpha and target_entropy "
    "the kit's (the script keeps 'auto', −A); the kit's next_noise and noise for its two "
    "rsample draws"
)

ROWS: tuple[Row, ...] = (
    Row(
        "Stable-Baselines3",
        "stable-baselines3",
        "common.utils.polyak_update",
        "soft_update",
        _equation("soft_update", _function("sb3", "soft_update")),
        "agrees",
        declared="online parameters first",
    ),
    Row(
        "Stable-Baselines3",
        "stable-baselines3",
        "polyak_update(τ = 1)",
        "hard_update",
        _equation("hard_update", _function("sb3", "hard_update")),
        "agrees",
        declared="online parameters first",
    ),
    Row(
        "Stable-Baselines3",
        "stable-baselines3",
        "DQN.train",
        "dqn step",
        _step(_sb3_dqn),
        "agrees",
        declared=f"{SB3_COLUMNS}; Huber loss; gradient norm clipped at 10",
        why="Huber loss and clipping are SB3's defaults (declared, not switched off); the target "
        "network is copied in _on_step, outside train",
    ),
    Row(
        "Stable-Baselines3",
        "stable-baselines3",
        "DDPG.train",
        "ddpg step",
        _step(_sb3_ddpg("DDPG")),
        "agrees",
        declared=SB3_COLUMNS,
        why="DDPG is SB3's TD3 with one critic, no policy delay and zero-clipped target noise",
    ),
    Row(
        "Stable-Baselines3",
        "stable-baselines3",
        "TD3.train",
        "ddpg step",
        _step(_sb3_ddpg("TD3")),
        "deviates",
        ("no_optimizer_step",),
        declared=SB3_COLUMNS,
        why="by design (TD3): the actor and the targets update every second step, clipped noise "
        "smooths the target action, and the target is the minimum of two critics",
    ),
    Row(
        "Stable-Baselines3",
        "stable-baselines3",
        "TD3.train",
        "td3 step",
        _step(_sb3_td3),
        "agrees",
        declared=f"{SB3_COLUMNS}; the kit's smoothing noise in place of its normal_ draw",
        why="its policy_delay, target_noise_clip and update counter set from the kit's for each "
        "call",
    ),
    Row(
        "Stable-Baselines3",
        "stable-baselines3",
        "SAC.train (ent_coef='auto', the default)",
        "sac step",
        _step(_sb3_sac()),
        "agrees",
        declared=f"{SB3_COLUMNS}; {SB3_SAC}",
        why="its order: the temperature first (at log π of the actor before its step, with "
        "−log α·(log π + H̄), the reference's form), then the critics, the actor (at the "
        "updated critics) and the targets; α is the one before the temperature's step throughout",
    ),
    Row(
        "Stable-Baselines3",
        "stable-baselines3",
        "SAC.train(ent_coef=0.2)",
        "sac step",
        _step(_sb3_sac(ent_coef=0.2)),
        "agrees",
        declared=f"{SB3_COLUMNS}; {SB3_SAC}; the kit's α as its ent_coef_tensor",
        why="the fixed-temperature form: no log_alpha, no temperature step",
    ),
    Row(
        "Stable-Baselines3",
        "stable-baselines3",
        "SAC.train (ent_coef='auto'), its critic-loss factor and ε undeclared",
        "sac step",
        _step(_sb3_sac_undeclared),
        "deviates",
        ("gradient_halved",),
        declared=SB3_COLUMNS,
        why="its critic loss is 0.5 · Σ_k MSE(Q_k, y) where the reference sums the critics' "
        "MSEs: critic_optimizer applies exactly ½ the reference's gradient (the fix says to "
        "declare Conventions(critic_loss_scale=0.5)); with that absorbed, the second search "
        "judges at 64 times the rounding tolerance, under which its + 1e-6 in the "
        "log-determinant is not seen (declared, as in the rows above, both are checked)",
    ),
    Row(
        "Tianshou",
        "tianshou",
        "utils.lagged_network.polyak_parameter_update",
        "soft_update",
        _equation("soft_update", _function("tianshou", "soft_update")),
        "agrees",
        declared="modules, target first",
    ),
    Row(
        "Tianshou",
        "tianshou",
        "algorithm.DQN(is_double=False)",
        "dqn step",
        _step(_adapter("tianshou", "dqn")),
        "agrees",
        declared="its first update's copy into the target skipped (the loop's job)",
    ),
    Row(
        "Tianshou",
        "tianshou",
        "algorithm.DQN() (is_double=True, the default)",
        "double_dqn step",
        _step(_adapter("tianshou", "dqn", is_double=True)),
        "agrees",
        declared="its first update's copy into the target skipped (the loop's job)",
        why="Tianshou's DQN is Double DQN unless is_double=False",
    ),
    Row(
        "Tianshou",
        "tianshou",
        "algorithm.DQN(huber_loss_delta=1.0)",
        "dqn step",
        _step(_adapter("tianshou", "dqn", huber_loss_delta=1.0)),
        "agrees",
        declared="Huber loss",
    ),
    Row(
        "Tianshou",
        "tianshou",
        "algorithm.TD3",
        "td3 step",
        _step(_adapter("tianshou", "td3")),
        "deviates",
        ("policy_delay_miscounted", "target_action_not_clipped"),
        declared="one optimiser per critic (critic_1_optimizer, critic_2_optimizer); the kit's "
        "noise in place of its torch.randn draw; its actor counter _cnt as its own after "
        "n_updates − 1 updates",
        why="its _cnt counts from 0 and is incremented after the check, so the actor first steps "
        "on call 1, not on call policy_delay; and its _target_q_compute_action adds the clipped "
        "noise to the lagged actor's action and does not clip the sum to the action bounds "
        "[−1, 1]; with both absorbed the kit's model reproduces every gradient and every network "
        "of its update",
    ),
    Row(
        "Tianshou",
        "tianshou",
        "algorithm.SAC(alpha=AutoAlpha(...))",
        "sac step",
        _step(_adapter("tianshou", "sac")),
        "agrees",
        declared="its two critic optimisers as stand-ins for the kit's one critic_optimizer (the "
        "second steps it once, on both critics' gradients); log(1 − tanh² u + ε) with ε = "
        "float32's machine epsilon 1.19e-7 (log_det_epsilon); the kit's next_noise and noise "
        "for its two rsample draws",
        why="its order: the critics (each on its own MSE, one after the other), the actor (at the "
        "updated critics), then AutoAlpha at log π of the actor before its step, with "
        "−log α·(log π + H̄), the reference's form; its ε is below the float32 rounding of log π "
        "here: undeclared, the step agrees too",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.SoftUpdate",
        "soft_update",
        _equation("soft_update", _function("torchrl", "soft_update")),
        "agrees",
        declared="on a loss module's target parameters; eps = 1 − τ",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.DQNLoss",
        "dqn step",
        _step(_adapter("torchrl", "dqn")),
        "agrees",
        declared="one-hot actions; γ from make_value_estimator(TD0)",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.DQNLoss(double_dqn=True)",
        "double_dqn step",
        _step(_adapter("torchrl", "dqn", double_dqn=True)),
        "agrees",
        declared="one-hot actions; γ from make_value_estimator(TD0)",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.DQNLoss(loss_function='smooth_l1')",
        "dqn step",
        _step(_adapter("torchrl", "dqn", loss_function="smooth_l1")),
        "agrees",
        declared="Huber loss; one-hot actions",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.DDPGLoss(delay_actor=True) + SoftUpdate",
        "ddpg step",
        _step(_adapter("torchrl", "ddpg")),
        "agrees",
        declared="one backward through the summed losses (actor gradient at the old critic)",
        why="as TorchRL's own DDPG script configures it",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.DDPGLoss() + SoftUpdate (delay_actor=False, the default)",
        "ddpg step",
        _step(_adapter("torchrl", "ddpg", delay_actor=False)),
        "deviates",
        ("no_target_actor",),
        why="the default keeps no target actor: the critic's target uses the online actor, and "
        "only the critic's target is soft-updated",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.TD3Loss(loss_function='l2') + SoftUpdate",
        "td3 step",
        _step(_adapter("torchrl", "td3")),
        "agrees",
        declared="its stacked [2, ...] critic parameters loaded from the kit's two critics, their "
        "gradients handed to the kit's critic_optimizer; the kit's noise for randn_like",
        why="as TorchRL's own TD3 script runs it: the actor loss and SoftUpdate when n_updates % "
        "policy_delay == 0 (the delay is the loop's in TorchRL)",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.TD3Loss() (loss_function='smooth_l1', the default) + SoftUpdate",
        "td3 step",
        _step(_adapter("torchrl", "td3", loss_function="smooth_l1")),
        "agrees",
        declared="Huber loss; stacked critic parameters as above",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.SACLoss(loss_function='l2') + SoftUpdate",
        "sac step",
        _step(_adapter("torchrl", "sac")),
        "agrees",
        declared=TORCHRL_SAC,
        why="as TorchRL's own SAC script runs it: one backward through loss_actor + loss_qvalue + "
        "loss_alpha, then the three optimisers (the actor's gradient at the old critics, "
        "through detached critic parameters), then SoftUpdate; its temperature loss is "
        "−log α·(log π + H̄), the reference's form; its TanhNormal takes torch's exact "
        "log-determinant 2(log 2 − u − softplus(−2u)): no ε to declare",
    ),
    Row(
        "TorchRL",
        "torchrl",
        "objectives.SACLoss() (loss_function='smooth_l1', the default) + SoftUpdate",
        "sac step",
        _step(_adapter("torchrl", "sac", loss_function="smooth_l1")),
        "agrees",
        declared=f"Huber loss; {TORCHRL_SAC}",
    ),
    Row(
        "CleanRL",
        None,
        "dqn.py update",
        "dqn step",
        _step(_adapter("cleanrl", "dqn")),
        "agrees",
        why="the target network is copied by the loop every target_network_frequency steps",
    ),
    Row(
        "CleanRL",
        None,
        "ddpg_continuous_action.py update",
        "ddpg step",
        _step(_adapter("cleanrl", "ddpg")),
        "agrees",
        why="written with the actor stepped every update; the script's default policy_frequency "
        "= 2 steps it (and the targets) every second update",
    ),
    Row(
        "CleanRL",
        None,
        "td3_continuous_action.py update",
        "td3 step",
        _step(_adapter("cleanrl", "td3")),
        "agrees",
        declared="the kit's noise for randn_like · policy_noise; n_updates for global_step",
        why="the delay kept: the actor and the targets update when n_updates % policy_delay == 0",
    ),
    Row(
        "CleanRL",
        None,
        "sac_continuous_action.py update (autotune)",
        "sac step",
        _step(_adapter("cleanrl", "sac")),
        "agrees",
        declared="the temperature loss −α·(log π + H̄) (temperature_loss='alpha'); "
        "log(1 − tanh² u + 1e-6) (log_det_epsilon=1e-6); the kit's noise, next_noise and "
        "temperature_noise for its three rsample draws; n_updates for global_step",
        why="its order: the critics, then, when n_updates % policy_frequency == 0, the actor (at "
        "the updated critics) and the temperature at a fresh sample of the stepped actor; the "
        "targets every update; written with one actor step on those calls where the script "
        "loops policy_frequency times (the kit judges one step per optimiser a call)",
    ),
)


@functools.cache
def result(row: Row) -> tuple[str, tuple[str, ...]]:
    """The row's check, run once per process (the tests and the table share it)."""
    return row.run()


def render(entries: list[dict[str, Any]]) -> str:
    return json.dumps(entries, indent=2, ensure_ascii=False) + "\n"


def table() -> list[dict[str, Any]]:
    """Run every row: the table as the docs show it."""
    entries = []
    for row in ROWS:
        verdict, bugs = result(row)
        entries.append(
            {
                "library": row.library,
                "version": row.version(),
                "component": row.component,
                "checked_as": row.checked_as,
                "declared": row.declared,
                "verdict": verdict,
                "named": list(bugs),
                "why": row.why,
            }
        )
    return entries


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write {TABLE.name}")
    parser.add_argument("--check", action="store_true", help=f"fail if {TABLE.name} is stale")
    args = parser.parse_args(argv)
    text = render(table())
    if args.write:
        TABLE.write_text(text, encoding="utf-8")
    if args.check and (not TABLE.exists() or TABLE.read_text(encoding="utf-8") != text):
        print(f"{TABLE} is stale: run python -m tests.conformance.rows --write", file=sys.stderr)
        return 1
    if not (args.write or args.check):
        print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
