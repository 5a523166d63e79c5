"""Target-network updates (handout §2.3 step 9 and §3.4.3), the NumPy reference."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rlverify.reference import _checks
from rlverify.reference._checks import FloatArray

__all__ = ["hard_update", "soft_update"]


def soft_update(target: Sequence[Any], online: Sequence[Any], *, tau: float) -> list[FloatArray]:
    r"""Polyak averaging of the target parameters toward the online ones.

    .. math::
        \theta' \leftarrow \tau \theta + (1 - \tau)\, \theta'

    Lillicrap et al. (2016), Algorithm 1. ``τ = 1`` copies the online parameters, ``τ = 0`` leaves the
    target as it is. Spinning Up writes the same update with ``ρ = 1 − τ``.

    A target that holds one array twice, whose arrays overlap, or that shares memory with an online
    array is refused with a ``ValueError`` naming the two positions: the formula is per parameter,
    and an update through such a list would apply it twice or read what it writes.

    Args:
        target: ``θ'``, a sequence of arrays. Not modified.
        online: ``θ``, arrays of the same shapes, in the same order.
        tau: ``τ`` in [0, 1].

    Returns:
        The new target parameters, a list of new float64 arrays.
    """
    tau = _checks.unit_interval("tau", tau)
    theta_target, theta_online = _checks.parameter_lists(target, online)
    return [
        tau * theta + (1.0 - tau) * theta_prime
        for theta_prime, theta in zip(theta_target, theta_online)
    ]


def hard_update(target: Sequence[Any], online: Sequence[Any]) -> list[FloatArray]:
    r"""Copy the online parameters into the target: :math:`\theta' \leftarrow \theta`.

    Mnih et al. (2015): the target network is reset to the online network every ``C`` steps.

    A target that holds one array twice, whose arrays overlap, or that shares memory with an online
    array is refused with a ``ValueError`` naming the two positions: the formula is per parameter,
    and an update through such a list would apply it twice or read what it writes.

    Args:
        target: ``θ'``, a sequence of arrays (only their shapes are used). Not modified.
        online: ``θ``, arrays of the same shapes, in the same order.

    Returns:
        Copies of the online parameters, a list of new float64 arrays.
    """
    _, theta_online = _checks.parameter_lists(target, online)
    return [theta.copy() for theta in theta_online]
