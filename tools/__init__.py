"""Scripts run by nox sessions (``nox -s catalogue``, ``nox -s false_alarms``), not tests."""
