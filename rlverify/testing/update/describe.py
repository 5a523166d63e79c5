"""The text of a step check's report: a step case, and expected against got per parameter."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from rlverify.registry.cases import MLPParams
from rlverify.registry.steps.cases import Arrays, BatchArrays, StepCase
from rlverify.registry.steps.model import Alternative

__all__ = ["compare_lines", "format_case", "parameter_names"]


def _array(value: Any) -> str:
    array = np.asarray(value)
    if array.ndim >= 2:
        return "[" + ", ".join(_array(row) for row in array) + "]"
    return np.array2string(array, precision=8, separator=", ", threshold=64, max_line_width=10_000)


def _format_network(params: MLPParams) -> str:
    sizes = [params.in_features, *[w.shape[0] for w in params.weights]]
    layers = ", ".join(
        f"W{i + 1}={_array(w)} b{i + 1}={_array(b)}"
        for i, (w, b) in enumerate(zip(params.weights, params.biases, strict=True))
    )
    hidden = f"{params.hidden_activation} hidden" if len(params.weights) > 1 else "no hidden layer"
    return (
        f"MLP {'→'.join(map(str, sizes))} ({hidden}, {params.output_activation} output): {layers}"
    )


def _format_batch(batch: BatchArrays) -> list[str]:
    return [
        f"    observations      = {_array(batch.observations)}",
        f"    actions           = {_array(batch.actions)}",
        f"    rewards           = {_array(batch.rewards)}",
        f"    next_observations = {_array(batch.next_observations)}",
        f"    terminated        = {_array(batch.terminated)}",
        f"    truncated         = {_array(batch.truncated)}",
    ]


def format_case(case: StepCase) -> list[str]:
    lines = []
    for index, batch in enumerate(case.batches):
        lines.append(f"  batch of call {index + 1}:")
        lines += _format_batch(batch)
    width = max(len(n) for n in case.networks)
    lines += [f"  {n.ljust(width)} = {_format_network(p)}" for n, p in case.networks.items()]
    lines.append(
        f"  gamma = {case.gamma!r}" + (f", tau = {case.tau!r}" if case.tau is not None else "")
    )
    if case.next_noises is not None:
        lines += _format_sac(case)
    elif case.noises is not None:
        lines.append(f"  noise_clip = {case.noise_clip!r}, policy_delay = {case.policy_delay!r}")
        lines += [
            f"  noise of call {index + 1} (n_updates = {index + 1}) = {_array(noise)}"
            for index, noise in enumerate(case.noises)
        ]
    return lines


def _format_sac(case: StepCase) -> list[str]:
    lines = [f"  {name} = {value!r}" for name, value in case.scalars.items()]
    if case.policy_delay is not None:
        lines.append(f"  policy_frequency = {case.policy_delay!r} (n_updates counts calls from 1)")
    lines.append(
        f"  alpha (when declared) = {case.alpha!r}, target_entropy = {case.target_entropy!r}"
    )
    for index in range(len(case.batches)):
        for word, noises in (
            ("noise", case.noises),
            ("next_noise", case.next_noises),
            ("temperature_noise", case.temperature_noises),
        ):
            if noises is not None:
                lines.append(f"  {word} of call {index + 1} = {_array(noises[index])}")
    return lines


def parameter_names(case: StepCase, network: str) -> list[str]:
    if network in case.scalars:
        return [network]
    params = case.networks[network]
    prefix = "network." if params.is_critic else ""
    return [
        f"{network}.{prefix}{2 * layer}.{kind}"
        for layer in range(len(params.weights))
        for kind in ("weight", "bias")
    ]


def compare_lines(
    names: Sequence[str], got: Arrays, want: Alternative, missing: Sequence[int] = ()
) -> list[str]:
    lines = []
    for index, (name, g, e, b) in enumerate(
        zip(names, got, want.expected, want.bound, strict=True)
    ):
        error = np.abs(g - e)
        if not (np.any(np.isnan(error)) or np.any(error > b)):
            continue
        note = " (.grad was None: no gradient reached it)" if index in missing else ""
        lines += [
            f"  {name}: max abs error {float(np.nanmax(error)):.3g} (tolerance "
            f"{float(np.max(b)):.3g}){note}",
            f"    expected {_array(e)}",
            f"    got      {_array(g)}",
        ]
    return lines
