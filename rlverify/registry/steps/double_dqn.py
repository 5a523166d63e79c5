"""Double DQN's update step (van Hasselt et al. 2016): the record the kit checks it by.

The step is DQN's (:mod:`rlverify.registry.steps.dqn`: the same networks, optimiser, signature and
prediction), with the bootstrap action picked by the online network at ``s'`` and valued by the
target network: ``y = r + γ(1 − terminated)·Q'(s', argmax_a' Q(s', a'))``.

This module uses NumPy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hypothesis import assume
from hypothesis import strategies as st

from rlverify.registry.steps.cases import BatchArrays, Shape, StepCase, no_near_ties
from rlverify.registry.steps.common import StepBug
from rlverify.registry.steps.dqn import (
    FORMS,
    MISSING_ZERO_GRAD,
    NETWORKS,
    TARGET_WITH_GRADIENT,
    TARGETS,
    VALUE_BUGS,
    DQNWiring,
    draw_dqn_case,
    keywords,
    predict_dqn_call,
    stored_dqn_case,
)
from rlverify.registry.steps.record import StepAlgorithm, with_common

__all__ = ["DOUBLE_DQN", "DoubleDQNWiring"]


@dataclass(frozen=True)
class DoubleDQNWiring(DQNWiring):
    """DQN's wiring, with the bootstrap action picked by the online network at ``s'``."""

    selector: Literal["evaluator", "online_next", "target_next", "online_current"] = "online_next"


SELECTS_WITH_TARGET_NETWORK = StepBug(
    "selects_with_target_network",
    "picks the next action with the target network: that is DQN's target, not Double DQN's",
    "argmax over q_network(next_observations), valued by target_network",
    {"selector": "target_next"},
)


SELECTS_AT_CURRENT_STATE = StepBug(
    "selects_at_current_state",
    "picks the bootstrap action by the online network at the current observations s "
    "instead of the next ones s'",
    "argmax over q_network(batch.next_observations)",
    {"selector": "online_current"},
)


EVALUATES_WITH_ONLINE_NETWORK = StepBug(
    "evaluates_with_online_network",
    "values the picked next action with the online network instead of the target network",
    "value the action with target_network(next_observations)",
    {"evaluator": "online"},
)


def draw_double_dqn_case(draw: st.DrawFn, shape: Shape) -> StepCase:
    """A DQN case whose online network has no near tie in its next values: one could be broken
    one way in float32 and the other in float64, and the picked action, and the target, would
    differ by no bug."""
    case = draw_dqn_case(draw, shape, "double_dqn")
    online = case.networks["q_network"].numpy_network()
    for batch in case.batches:
        assume(no_near_ties(online.forward(batch.next_observations)))
    return case


def stored_double_dqn_case(arrays: BatchArrays) -> StepCase:
    return stored_dqn_case(arrays, "double_dqn")


DOUBLE_DQN = StepAlgorithm(
    name="double_dqn",
    networks=NETWORKS,
    targets=TARGETS,
    forms=FORMS,
    hyperparameters=("gamma",),
    keywords=keywords,
    wiring=DoubleDQNWiring,
    predict_call=predict_dqn_call,
    bugs=with_common(
        MISSING_ZERO_GRAD,
        TARGET_WITH_GRADIENT,
        SELECTS_WITH_TARGET_NETWORK,
        SELECTS_AT_CURRENT_STATE,
        EVALUATES_WITH_ONLINE_NETWORK,
        *VALUE_BUGS,
    ),
    checks=("the target network left alone",),
    draw_case=draw_double_dqn_case,
    stored_case=stored_double_dqn_case,
    siblings=("dqn",),
)
"""Double DQN's step."""
