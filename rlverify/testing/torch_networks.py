"""Torch modules built from :class:`~rlverify.registry.MLPParams`: the same network as the
NumPy reference's, in a given dtype (defined in ``rlverify.registry.torch_networks``)."""

from __future__ import annotations

from rlverify.registry.torch_networks import (
    ConcatCritic,
    GaussianActor,
    RecordingCritic,
    torch_actor,
    torch_critic,
    torch_gaussian_actor,
    torch_mlp,
)

__all__ = [
    "ConcatCritic",
    "GaussianActor",
    "RecordingCritic",
    "torch_actor",
    "torch_critic",
    "torch_gaussian_actor",
    "torch_mlp",
]
