"""What the agents pay for running on torch's public optimiser API.

The agents step their optimisers through ``torch.optim.Adam(..., fused=True).step()``: the public
call, with its hooks, its profiler annotation and its per-group bookkeeping. Until issue 10 they
called the fused Adam kernel underneath it (``torch._fused_adam_``, undocumented) directly. This
benchmark times one Adam step both ways on the parameters of the networks the agents train in the
throughput benchmark (SB3 zoo's CartPole DQN, 256-256; its Pendulum DDPG critic, 400-300), so the
difference is the public API's cost per gradient step. The direct call is the peer being measured
against, never a path the library takes. Both update the same values: checked here first.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
import torch

from rlverify.agents.networks import Critic, QNetwork

NETWORKS: dict[str, Callable[[], torch.nn.Module]] = {
    "dqn-256-256": lambda: QNetwork(4, 2, (256, 256)),
    "ddpg-critic-400-300": lambda: Critic(3, 1, (400, 300)),
}


def _with_gradients(name: str) -> tuple[list[Any], torch.optim.Adam]:
    torch.manual_seed(0)
    network = NETWORKS[name]()
    parameters = list(network.parameters())
    for parameter in parameters:
        parameter.grad = torch.randn_like(parameter)
    optimizer = torch.optim.Adam(parameters, lr=1e-3, fused=True)
    optimizer.step()  # creates the state
    return parameters, optimizer


def _kernel_step(parameters: list[Any], optimizer: torch.optim.Adam) -> None:
    state = [optimizer.state[p] for p in parameters]
    steps = [s["step"] for s in state]
    torch._foreach_add_(steps, 1)
    torch._fused_adam_(
        parameters,
        [p.grad for p in parameters],
        [s["exp_avg"] for s in state],
        [s["exp_avg_sq"] for s in state],
        [],
        steps,
        amsgrad=False,
        lr=1e-3,
        beta1=0.9,
        beta2=0.999,
        weight_decay=0.0,
        eps=1e-8,
        maximize=False,
    )


@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_the_direct_kernel_call_matches_the_public_step(name: str) -> None:
    public, public_optimizer = _with_gradients(name)
    direct, direct_optimizer = _with_gradients(name)
    public_optimizer.step()
    _kernel_step(direct, direct_optimizer)
    for a, b in zip(public, direct, strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize("impl", ["public", "kernel"])
@pytest.mark.parametrize("name", sorted(NETWORKS))
def test_adam_step_public_against_kernel(benchmark: Any, name: str, impl: str) -> None:
    parameters, optimizer = _with_gradients(name)
    benchmark.group = f"Adam step, {name}: torch.optim.Adam(fused=True).step() vs the fused kernel"
    benchmark.extra_info.update({"impl": impl, "baseline": "kernel"})
    if impl == "public":
        benchmark(optimizer.step)
    else:
        benchmark(_kernel_step, parameters, optimizer)
