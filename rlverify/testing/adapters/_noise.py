"""The kit's reparameterisation noise in place of a library's ``Normal.rsample`` draw, for the SAC
adapters: Stable-Baselines3, Tianshou and TorchRL all sample their squashed Gaussian through
``torch.distributions.Normal.rsample`` (``loc + ε·scale``, ε standard normal), at the current and
at the next observations, in an order each library's update fixes."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from typing import Any

import torch
from torch import Tensor

__all__ = ["kit_rsample"]


@contextlib.contextmanager
def kit_rsample(noises: Sequence[Tensor]) -> Iterator[None]:
    """While the block runs, the i-th ``Normal.rsample()`` returns ``loc + noises[i]·scale``: the
    kit's draws, in the order the library samples. A draw beyond them, or of another shape, or
    fewer draws than given, is an error (the adapter's order would be wrong)."""
    normal = torch.distributions.Normal
    original = normal.rsample
    queue = list(noises)

    def rsample(self: Any, sample_shape: Any = torch.Size()) -> Tensor:  # noqa: B008 (torch's)
        if tuple(sample_shape) != () or not queue:
            raise RuntimeError(
                f"an rsample beyond the {len(noises)} the adapter hands in (or with a sample shape)"
            )
        noise = queue.pop(0)
        if tuple(noise.shape) != tuple(self.loc.shape):
            raise RuntimeError(
                f"rsample of shape {tuple(self.loc.shape)}; the kit's noise is {tuple(noise.shape)}"
            )
        out: Tensor = self.loc + noise.to(self.loc.dtype) * self.scale
        return out

    setattr(normal, "rsample", rsample)  # noqa: B010 (a torch method, put back below)
    try:
        yield
    finally:
        setattr(normal, "rsample", original)  # noqa: B010
    if queue:
        raise RuntimeError(f"the update drew {len(noises) - len(queue)} of {len(noises)} samples")
