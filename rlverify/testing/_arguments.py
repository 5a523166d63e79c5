"""Arguments out, for ``rlverify check``: the kit's arguments for one call of the user's function
as plain data the child can rebuild (arrays, tensors and parameters numbered as leaves; networks,
recording critics and generators described)."""

from __future__ import annotations

from typing import Any

import numpy as np

from rlverify.testing._wire import write_array

__all__ = ["Encoder"]


class Encoder:
    """The kit's arguments for one call as plain data; the leaves (arrays, tensors, parameters)
    are numbered, and so are the recording critics and the generators."""

    def __init__(self) -> None:
        self.leaves: list[Any] = []
        self.documents: list[dict[str, Any]] = []
        self.numbers: dict[int, int] = {}
        self.records: list[Any] = []
        self.generators: list[Any] = []

    def leaf(self, value: Any) -> int:
        if id(value) in self.numbers:
            return self.numbers[id(value)]
        if isinstance(value, np.ndarray):
            document = {"kind": "ndarray", **write_array(value)}
        else:
            import torch

            kind = "parameter" if isinstance(value, torch.nn.Parameter) else "tensor"
            document = {
                "kind": kind,
                "requires_grad": bool(value.requires_grad),
                **write_array(value.detach().cpu().numpy()),
            }
        self.numbers[id(value)] = len(self.leaves)
        self.leaves.append(value)
        self.documents.append(document)
        return self.numbers[id(value)]

    def encode(self, value: Any) -> Any:
        from rlverify.reference.networks import MLP, GaussianActor, MLPActor, MLPCritic
        from rlverify.testing.equation.recording import RecordingNumpyCritic, is_tensor

        if value is None or isinstance(value, (bool, int, float, str)):
            return value
        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, np.ndarray) or is_tensor(value):
            return {"t": "leaf", "id": self.leaf(value)}
        if isinstance(value, (list, tuple)):
            kind = "list" if isinstance(value, list) else "tuple"
            return {"t": kind, "items": [self.encode(item) for item in value]}
        if isinstance(value, np.random.Generator):
            self.generators.append(value)
            return {
                "t": "numpy_generator",
                "id": len(self.generators) - 1,
                "bit_generator": type(value.bit_generator).__name__,
                "state": value.bit_generator.state,
            }
        if isinstance(value, RecordingNumpyCritic):
            self.records.append(value)
            return {
                "t": "np_recording_critic",
                "id": len(self.records) - 1,
                "critic": self.encode(value.critic),
                "column": value.column,
            }
        if isinstance(value, MLP):
            return {
                "t": "np_mlp",
                "weights": [self.encode(w) for w in value.weights],
                "biases": [self.encode(b) for b in value.biases],
                "hidden": value.hidden_activation,
                "output": value.output_activation,
            }
        if isinstance(value, MLPActor):
            return {"t": "np_actor", "network": self.encode(value.network)}
        if isinstance(value, MLPCritic):
            return {
                "t": "np_critic",
                "network": self.encode(value.network),
                "state_features": value.state_features,
            }
        if isinstance(value, GaussianActor):
            return {
                "t": "np_gaussian_actor",
                "network": self.encode(value.network),
                "low": value.log_std_min,
                "high": value.log_std_max,
            }
        import torch

        if isinstance(value, torch.Generator):
            self.generators.append(value)
            return {
                "t": "torch_generator",
                "id": len(self.generators) - 1,
                "state": write_array(value.get_state().numpy()),
            }
        if isinstance(value, torch.nn.Module):
            return {"t": "module", **self.module(value)}
        raise TypeError(f"rlverify check cannot send a {type(value).__name__} to the child")

    def module(self, value: Any) -> dict[str, Any]:
        from torch import nn

        from rlverify.registry import torch_networks

        if isinstance(value, torch_networks.RecordingCritic):
            self.records.append(value)
            return {
                "kind": "recording_critic",
                "id": len(self.records) - 1,
                "critic": self.module(value.critic),
                "squeeze": value.squeeze,
            }
        if isinstance(value, torch_networks.ConcatCritic):
            return {"kind": "concat_critic", "network": self.module(value.network)}
        if isinstance(value, torch_networks.GaussianActor):
            return {
                "kind": "gaussian_actor",
                "network": self.module(value.network),
                "low": value.log_std_min,
                "high": value.log_std_max,
            }
        if type(value) is nn.Sequential:
            return {"kind": "sequential", "layers": [self.module(layer) for layer in value]}
        if type(value) is nn.Linear:
            return {
                "kind": "linear",
                "weight": self.leaf(value.weight),
                "bias": self.leaf(value.bias),
            }
        for kind, layer in (("tanh", nn.Tanh), ("relu", nn.ReLU), ("identity", nn.Identity)):
            if type(value) is layer:
                return {"kind": kind}
        tensors = getattr(value, "tensors", None)
        if type(value) is nn.Module and isinstance(tensors, nn.ParameterList):
            return {"kind": "tensor_module", "tensors": [self.leaf(t) for t in tensors]}
        raise TypeError(f"rlverify check cannot send a {type(value).__name__} to the child")
