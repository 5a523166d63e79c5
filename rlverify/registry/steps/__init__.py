"""The registry of whole update steps: what a step check runs on and what it can name.

- ``rlverify.registry.steps.record``: :class:`StepAlgorithm`, the record of one algorithm's step,
  and ``rlverify.registry.steps.<algorithm>`` (``dqn``, ``double_dqn``, ``ddpg``, ``td3``), one
  record each, gathered in ``rlverify.registry.steps.algorithms``;
- ``rlverify.registry.steps.cases``: step cases (two replay batches, every network's weights, γ and
  τ) and their Hypothesis strategy;
- ``rlverify.registry.steps.trajectory``, ``wiring`` and ``model``: what the kit records of a step,
  the *wiring* of a step, and the reference's prediction of what a step wired so should do
  (float64, from :mod:`rlverify.reference`);
- ``rlverify.registry.steps.hypotheses``: the step bugs, as wirings with one thing changed, and the
  step bugs that checks find.

NumPy only, like the rest of the registry; :func:`rlverify.testing.check_update` is built on it.
"""
