"""Many seeds, many machines: ``rlverify sweep`` on Ray Tune and the report of a sweep.

The layer above :mod:`rlverify.agents`, beside the commands: :mod:`rlverify.sweep.plan` (what runs),
:mod:`rlverify.sweep.engine` (Ray Tune; imported only when a sweep runs), :mod:`rlverify.sweep.stats`
(IQM, bootstrap and exact binomial intervals, with scipy) and :mod:`rlverify.sweep.report` (the
report, rebuilt from the run folders without Ray). Nothing below this package imports it.
"""
