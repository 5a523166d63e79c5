"""The step model's NumPy predictions, against numbers worked out by hand on two-row batches.

Each test builds linear networks (no hidden layer) whose outputs can be computed on paper, one
batch of two rows (one that bootstraps, one terminal), and asks the algorithm's record what one call
of a right step should do: the gradient each optimiser applies, and every target network after the
call. The derivation of every number is in the test's comments. The recorded call has no optimiser
step, so the "updated" online networks are the starting ones.
"""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from rlverify.registry.cases import MLPParams
from rlverify.registry.steps.cases import BatchArrays, StepCase
from rlverify.registry.steps.ddpg import DDPG, DDPGWiring
from rlverify.registry.steps.double_dqn import DOUBLE_DQN, DoubleDQNWiring
from rlverify.registry.steps.dqn import DQN, DQNWiring
from rlverify.registry.steps.model import CallPrediction
from rlverify.registry.steps.record import StepAlgorithm
from rlverify.registry.steps.trajectory import CallRecord
from rlverify.registry.steps.wiring import Wiring


def _linear(
    weight: list[list[float]],
    bias: list[float],
    output: str = "identity",
    state_features: int | None = None,
) -> MLPParams:
    return MLPParams(
        (np.array(weight, dtype=np.float64),),
        (np.array(bias, dtype=np.float64),),
        "tanh",
        output,  # type: ignore[arg-type]
        state_features,
    )


def _one_call(record: StepAlgorithm, case: StepCase, wiring: Wiring) -> CallPrediction:
    start = {name: list(params.parameters()) for name, params in case.networks.items()}
    return record.predict_call(case, 0, CallRecord(start=start), None, wiring)


# Q(s) = W s + b with one feature and two actions. Online: W = [[1], [2]], b = [0, 0]; target:
# W' = [[0.5], [-1]], b' = [0, 1]. Rows: s = 1, a = 0, r = 1, s' = 2, running on; s = 2, a = 1,
# r = 0, s' = 1, terminated. γ = 0.5.
Q_NETWORK = _linear([[1.0], [2.0]], [0.0, 0.0])
TARGET_NETWORK = _linear([[0.5], [-1.0]], [0.0, 1.0])
DISCRETE = BatchArrays(
    observations=np.array([[1.0], [2.0]]),
    actions=np.array([0, 1], dtype=np.int64),
    rewards=np.array([1.0, 0.0]),
    next_observations=np.array([[2.0], [1.0]]),
    terminated=np.array([False, True]),
    truncated=np.array([False, False]),
)


def _dqn_case(name: str) -> StepCase:
    networks = {"q_network": Q_NETWORK, "target_network": TARGET_NETWORK}
    return StepCase(name, (DISCRETE,), networks, 0.5)


def test_dqn_predicts_the_gradient_of_the_hand_worked_td_loss() -> None:
    """Q'(s' = 2) = [1, -1], so y_0 = 1 + 0.5·1 = 1.5; row 1 is terminal, y_1 = 0. The taken
    values are Q(1)[0] = 1 and Q(2)[1] = 4, so ∂L/∂q = 2(q − y)/2 = [-0.5, 4]. Each row's
    derivative lands on its action's row of W (times s) and of b: ∂W = [[-0.5·1], [4·2]],
    ∂b = [-0.5, 4]. The target network is left alone."""
    prediction = _one_call(DQN, _dqn_case("dqn"), DQNWiring())
    (gradient,) = prediction.gradients["optimizer"]
    assert_allclose(gradient.expected[0], [[-0.5], [8.0]])
    assert_allclose(gradient.expected[1], [-0.5, 4.0])
    target = prediction.targets["target_network"].expected
    assert_allclose(target[0], [[0.5], [-1.0]])
    assert_allclose(target[1], [0.0, 1.0])


def test_dqn_predicts_the_no_terminal_mask_bug_by_hand() -> None:
    """Without the mask, row 1 bootstraps too: Q'(1) = [0.5, 0], y_1 = 0 + 0.5·0.5 = 0.25, so
    ∂L/∂q_1 = 4 − 0.25 = 3.75: ∂W = [[-0.5], [7.5]], ∂b = [-0.5, 3.75]."""
    prediction = _one_call(DQN, _dqn_case("dqn"), DQNWiring(mask="none"))
    (gradient,) = prediction.gradients["optimizer"]
    assert_allclose(gradient.expected[0], [[-0.5], [7.5]])
    assert_allclose(gradient.expected[1], [-0.5, 3.75])


def test_double_dqn_picks_with_the_online_network_and_values_with_the_target() -> None:
    """The online network at s' = 2 gives [2, 4] and picks action 1, valued by the target as
    Q'(2)[1] = -1: y_0 = 1 + 0.5·(-1) = 0.5 and ∂L/∂q_0 = 1 − 0.5 = 0.5, so ∂W = [[0.5], [8]],
    ∂b = [0.5, 4] (row 1 as for DQN)."""
    prediction = _one_call(DOUBLE_DQN, _dqn_case("double_dqn"), DoubleDQNWiring())
    (gradient,) = prediction.gradients["optimizer"]
    assert_allclose(gradient.expected[0], [[0.5], [8.0]])
    assert_allclose(gradient.expected[1], [0.5, 4.0])


# An actor π(s) = tanh(w s + c) with w = c = 0 (so π = 0 and ∂π/∂(w, c) = (s, 1)); a critic
# Q(s, a) = u s + v a + d with (u, v, d) = (1, 2, 0); the target actor the same as the actor, the
# target critic (1, 1, 0.5). Rows: s = 1, a = 0.5, r = 1, s' = 2, running on; s = 2, a = -0.5,
# r = 0, s' = 1, terminated. γ = 0.5, τ = 0.5.
CONTINUOUS = BatchArrays(
    observations=np.array([[1.0], [2.0]]),
    actions=np.array([[0.5], [-0.5]]),
    rewards=np.array([1.0, 0.0]),
    next_observations=np.array([[2.0], [1.0]]),
    terminated=np.array([False, True]),
    truncated=np.array([False, False]),
)


def _ddpg_case() -> StepCase:
    networks = {
        "actor": _linear([[0.0]], [0.0], "tanh"),
        "critic": _linear([[1.0, 2.0]], [0.0], state_features=1),
        "actor_target": _linear([[0.0]], [0.0], "tanh"),
        "critic_target": _linear([[1.0, 1.0]], [0.5], state_features=1),
    }
    return StepCase("ddpg", (CONTINUOUS,), networks, 0.5, 0.5)


def test_ddpg_predicts_the_hand_worked_critic_gradient() -> None:
    """π'(s' = 2) = 0, Q'(2, 0) = 2 + 0 + 0.5 = 2.5, so y_0 = 1 + 0.5·2.5 = 2.25; y_1 = 0. The
    critic gives q = [1 + 1, 2 − 1] = [2, 1], so ∂L/∂q = 2(q − y)/2 = [-0.25, 1] and
    ∂(u, v) = -0.25·(1, 0.5) + 1·(2, -0.5) = (1.75, -0.625), ∂d = 0.75."""
    prediction = _one_call(DDPG, _ddpg_case(), DDPGWiring())
    (critic,) = prediction.gradients["critic_optimizer"]
    assert_allclose(critic.expected[0], [[1.75, -0.625]])
    assert_allclose(critic.expected[1], [0.75])


def test_ddpg_predicts_the_hand_worked_actor_gradient() -> None:
    """The actor loss is −mean Q(s, π(s)); ∂Q/∂a = v = 2 and ∂π/∂(w, c) = (s, 1) at π = 0, so
    ∂w = −(2·1 + 2·2)/2 = -3 and ∂c = −(2 + 2)/2 = -2, at the updated and at the old critic
    alike (they are the same here)."""
    prediction = _one_call(DDPG, _ddpg_case(), DDPGWiring())
    alternatives = prediction.gradients["actor_optimizer"]
    assert [a.label for a in alternatives] == ["updated", "old"]
    for actor in alternatives:
        assert_allclose(actor.expected[0], [[-3.0]])
        assert_allclose(actor.expected[1], [-2.0])


def test_ddpg_predicts_the_hand_worked_soft_update() -> None:
    """θ' ← τθ + (1 − τ)θ' with τ = 0.5: the target critic goes to (0.5·(1, 2) + 0.5·(1, 1),
    0.5·0 + 0.5·0.5) = ((1, 1.5), 0.25); the target actor stays at 0 (both are 0)."""
    prediction = _one_call(DDPG, _ddpg_case(), DDPGWiring())
    critic = prediction.targets["critic_target"].expected
    assert_allclose(critic[0], [[1.0, 1.5]])
    assert_allclose(critic[1], [0.25])
    actor = prediction.targets["actor_target"].expected
    assert_allclose(actor[0], [[0.0]])
    assert_allclose(actor[1], [0.0])


def test_ddpg_predicts_the_tau_swapped_bug_by_hand() -> None:
    """With τ and 1 − τ swapped and τ = 0.25, the target critic's bias goes to
    0.75·0 + 0.25·0.5 = 0.125 instead of 0.25·0 + 0.75·0.5 = 0.375."""
    case = _ddpg_case()
    case = StepCase(case.algorithm, case.batches, case.networks, case.gamma, 0.25)
    right = _one_call(DDPG, case, DDPGWiring()).targets["critic_target"].expected
    swapped = _one_call(DDPG, case, DDPGWiring(soft="swapped")).targets["critic_target"].expected
    assert_allclose(right[1], [0.375])
    assert_allclose(swapped[1], [0.125])
