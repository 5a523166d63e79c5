"""Adapters: other libraries' real update code, in the shape :func:`~rlverify.testing.check_update`
and :func:`~rlverify.testing.check_equation` call.

Each library's adapters live in their own module and import that library when they are used:

- :mod:`rlverify.testing.adapters.sb3`: Stable-Baselines3's ``polyak_update``, and the ``train`` of
  its real ``DQN``, ``DDPG``, ``TD3`` and ``SAC`` classes (``TD3`` as a ``"td3"`` step, with the
  kit's smoothing noise; ``SAC`` with the kit's reparameterisation noise);
- :mod:`rlverify.testing.adapters.tianshou`: Tianshou's ``polyak_parameter_update``, and one update
  of its real ``DQN``, ``TD3`` (in the kit's one-optimiser-per-critic form) and ``SAC``;
- :mod:`rlverify.testing.adapters.torchrl`: TorchRL's ``SoftUpdate``, and one optimiser step of its
  ``DQNLoss``, ``DDPGLoss``, ``TD3Loss`` and ``SACLoss``;
- :mod:`rlverify.testing.adapters.cleanrl`: CleanRL's DQN, DDPG, TD3 and SAC update blocks, written
  out as a worked example (CleanRL is a set of scripts, not a package).

A step adapter is a :class:`StepAdapter`: the step, the algorithm it is checked as, and the options
that declare the library's conventions (its batch layout, its loss, its gradient clipping, SAC's
ε in the log-density), so that
``check_update(adapter.algorithm, adapter.step, **adapter.options)`` checks the library's own code.

The library adapters' steps declare ``context`` (:class:`~rlverify.testing.StepContext`): they build
the library's spaces from it, line up its update counter with the call number, and install the
kit's noise (:meth:`~rlverify.testing.StepNoise.install`) where the library draws its own. The
guide :doc:`/adapters` gives the recipe for each library, with these modules as the worked examples.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["StepAdapter"]


@dataclass(frozen=True)
class StepAdapter:
    """A library's update step in the contract of :func:`~rlverify.testing.check_update`."""

    library: str
    """The library and its version, e.g. ``"stable-baselines3 2.9.2"``."""
    algorithm: str
    """What the step is checked as: ``"dqn"``, ``"double_dqn"``, ``"ddpg"``, ``"td3"`` or
    ``"sac"``."""
    step: Callable[..., None]
    options: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of ``check_update`` that declare the library's conventions."""
    deviations: tuple[str, ...] = ()
    """What the library does differently from the handout by design, if anything (the check is
    then expected to fail, and the docs' conformance table says why)."""

    def check(self, **overrides: Any) -> Any:
        """``check_update(self.algorithm, self.step, **self.options, **overrides)``, with
        ``library`` the adapter's (so that a named bug's fix is in the library's own terms)."""
        from rlverify.registry.steps.common import library_key
        from rlverify.testing import check_update

        declared: dict[str, Any] = {"library": library_key(self.library)} | self.options
        return check_update(self.algorithm, self.step, **(declared | overrides))
