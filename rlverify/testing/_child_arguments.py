"""Inside the ``rlverify check`` child: the arguments of one call, rebuilt from what the parent
described (:mod:`rlverify.testing._arguments` writes them): arrays, tensors and parameters by the
parent's numbering, the kit's networks, recording critics and generators."""

from __future__ import annotations

from typing import Any

import numpy as np

from rlverify.testing._wire import ProtocolError, read_array

__all__ = ["Arguments", "leaf_from"]


class Arguments:
    """The arguments of one call, rebuilt, with what the reply reports on: the leaves (arrays,
    tensors, parameters, by the parent's numbering), recording critics and generators."""

    def __init__(self, leaves: list[Any]) -> None:
        self.leaves = leaves
        self.records: dict[int, Any] = {}
        self.generators: dict[int, Any] = {}

    def build(self, node: Any) -> Any:
        if not isinstance(node, dict):
            return node
        kind = node["t"]
        if kind == "leaf":
            return self.leaves[node["id"]]
        if kind in ("list", "tuple"):
            items = [self.build(item) for item in node["items"]]
            return items if kind == "list" else tuple(items)
        if kind == "module":
            return self._module(node)
        if kind == "torch_generator":
            import torch

            generator = torch.Generator()
            generator.set_state(torch.from_numpy(read_array(node["state"])))
            self.generators[node["id"]] = generator
            return generator
        if kind == "numpy_generator":
            bit_generator = getattr(np.random, node["bit_generator"])()
            bit_generator.state = node["state"]
            drawn = np.random.Generator(bit_generator)
            self.generators[node["id"]] = drawn
            return drawn
        if kind == "np_mlp":
            from rlverify.reference.networks import MLP

            weights = [self.build(w) for w in node["weights"]]
            biases = [self.build(b) for b in node["biases"]]
            network = MLP(
                weights,
                biases,
                hidden_activation=node["hidden"],
                output_activation=node["output"],
            )
            network.weights, network.biases = weights, biases  # the leaves themselves
            return network
        if kind == "np_actor":
            from rlverify.reference.networks import MLPActor

            return MLPActor(self.build(node["network"]))
        if kind == "np_critic":
            from rlverify.reference.networks import MLPCritic

            return MLPCritic(self.build(node["network"]), node["state_features"])
        if kind == "np_gaussian_actor":
            from rlverify.reference.networks import GaussianActor

            return GaussianActor(
                self.build(node["network"]), log_std_min=node["low"], log_std_max=node["high"]
            )
        if kind == "np_recording_critic":
            from rlverify.testing.equation.recording import RecordingNumpyCritic

            critic = RecordingNumpyCritic(self.build(node["critic"]), column=node["column"])
            self.records[node["id"]] = critic
            return critic
        raise ProtocolError(f"unknown argument kind {kind!r}")

    def _module(self, node: dict[str, Any]) -> Any:
        from torch import nn

        from rlverify.registry import torch_networks

        kind = node["kind"]
        if kind == "sequential":
            return nn.Sequential(*(self._module(layer) for layer in node["layers"]))
        if kind == "linear":
            weight, bias = self.leaves[node["weight"]], self.leaves[node["bias"]]
            layer = nn.Linear(weight.shape[1], weight.shape[0], dtype=weight.dtype)
            layer.weight, layer.bias = weight, bias
            return layer
        if kind in ("tanh", "relu", "identity"):
            return {"tanh": nn.Tanh, "relu": nn.ReLU, "identity": nn.Identity}[kind]()
        if kind == "concat_critic":
            return torch_networks.ConcatCritic(self._module(node["network"]))
        if kind == "gaussian_actor":
            return torch_networks.GaussianActor(
                self._module(node["network"]), node["low"], node["high"]
            )
        if kind == "recording_critic":
            critic = torch_networks.RecordingCritic(
                self._module(node["critic"]), squeeze=node["squeeze"]
            )
            self.records[node["id"]] = critic
            return critic
        if kind == "tensor_module":
            module = nn.Module()
            module.tensors = nn.ParameterList([self.leaves[i] for i in node["tensors"]])
            return module
        raise ProtocolError(f"unknown module kind {kind!r}")


def leaf_from(document: dict[str, Any]) -> Any:
    array = read_array(document)
    if document["kind"] == "ndarray":
        return array
    import torch

    tensor = torch.from_numpy(array)
    if document["kind"] == "parameter":
        return torch.nn.Parameter(tensor, requires_grad=document["requires_grad"])
    return tensor.requires_grad_(document["requires_grad"])
