"""Hypothesis strategies for the inputs of the equations, for properties of your own.

Every float is drawn from float32 values (``width=32``) and handed over as float64, so a float32 run and
a float64 run of the same case see exactly the same numbers, and the reference sees them without
rounding. Floats are bounded, finite and never subnormal. Batch sizes start at 1, where broadcast bugs
hide, and Hypothesis shrinks toward it.

A *case* (:data:`rlverify.registry.Case`) is a plain ``dict`` from argument name to value: float64
arrays, boolean arrays, int64 arrays, Python floats and ints, or :class:`~rlverify.registry.MLPParams`
for a network. The registry turns a case into the arguments of each backend
(:meth:`rlverify.registry.Equation.arguments`).

This module gathers, in one place,

- the building blocks (``rlverify.registry.strategies``): numbers (:func:`floats`,
  :func:`unit_interval` for γ, α, τ, ε, :func:`batch_sizes`, :func:`action_counts`), arrays
  (:func:`float_arrays`, :func:`bool_arrays`, :func:`index_arrays`, :func:`q_value_batches`,
  :func:`gradient_lists`), RL data (:func:`transitions`, a replay-buffer batch), networks
  (:func:`mlp_params`, :func:`actor_critic_params`, :func:`parameter_lists`);
- the strategy of each equation's cases, from its record's topic module
  (:attr:`rlverify.registry.Equation.cases` names the one of each equation): :func:`dqn_target_cases`,
  :func:`q_learning_cases`, ...

For example, a property of your own DQN target, ``y = r`` wherever ``terminated``::

    from hypothesis import given
    from rlverify.testing import strategies as rs

    @given(rs.dqn_target_cases())
    def test_terminal_target_is_the_reward(case):
        y = my_td_target(case["reward"], case["next_q_values"], case["terminated"],
                         gamma=case["gamma"])
        assert (y[case["terminated"]] == case["reward"][case["terminated"]]).all()
"""

from __future__ import annotations

from rlverify.registry import strategies as _blocks
from rlverify.registry.equations import ddpg as _ddpg
from rlverify.registry.equations import dqn as _dqn
from rlverify.registry.equations import exploration as _exploration
from rlverify.registry.equations import gradients as _gradients
from rlverify.registry.equations import policy_gradient as _policy_gradient
from rlverify.registry.equations import q_learning as _q_learning
from rlverify.registry.equations import sac as _sac
from rlverify.registry.equations import target_update as _target_update
from rlverify.registry.equations.ddpg import *  # noqa: F403
from rlverify.registry.equations.dqn import *  # noqa: F403
from rlverify.registry.equations.exploration import *  # noqa: F403
from rlverify.registry.equations.gradients import *  # noqa: F403
from rlverify.registry.equations.policy_gradient import *  # noqa: F403
from rlverify.registry.equations.q_learning import *  # noqa: F403
from rlverify.registry.equations.sac import *  # noqa: F403
from rlverify.registry.equations.target_update import *  # noqa: F403
from rlverify.registry.strategies import *  # noqa: F403

__all__ = sorted(
    {
        *_blocks.__all__,
        *_q_learning.__all__,
        *_dqn.__all__,
        *_ddpg.__all__,
        *_policy_gradient.__all__,
        *_target_update.__all__,
        *_exploration.__all__,
        *_gradients.__all__,
        *_sac.__all__,
    }
)
