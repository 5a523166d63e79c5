"""Each torch function against its NumPy reference, at batch sizes 1, 64 and 1024 (float32 torch,
float64 reference; same inputs), and ``soft_update`` against Stable-Baselines3's ``polyak_update``.

Run with ``nox -s bench``; the summary at the end prints the ratios.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from rlverify.equations import EQUATIONS, Backend, get_equation
from rlverify.testing.strategies import Case, MLPParams

BATCHES = [1, 64, 1024]


def _mlp(
    rng: np.random.Generator,
    sizes: list[int],
    *,
    critic_state: int | None = None,
    tanh_out: bool = False,
) -> MLPParams:
    weights = tuple(rng.uniform(-1, 1, (o, i)) / np.sqrt(i) for i, o in itertools.pairwise(sizes))
    biases = tuple(rng.uniform(-0.1, 0.1, o) for o in sizes[1:])
    return MLPParams(weights, biases, "tanh", "tanh" if tanh_out else "identity", critic_state)


def _case(name: str, B: int) -> Case:
    """A fixed input of batch size B for each equation (F = 3 state features, A = 4 actions or one
    continuous action, 32-unit hidden layers)."""
    rng = np.random.default_rng(0)
    F, A, S = 3, 4, 16

    def f32(shape: int | tuple[int, ...]) -> np.ndarray:
        """Standard normal values, rounded to float32 so both backends see the same numbers."""
        return rng.standard_normal(shape).astype(np.float32).astype(np.float64)

    done = rng.random(B) < 0.1
    if name == "q_learning_update":
        return {
            "q_table": f32((S, A)),
            "state": rng.integers(0, S, B),
            "action": rng.integers(0, A, B),
            "reward": f32(B),
            "next_state": rng.integers(0, S, B),
            "terminated": done,
            "alpha": 0.1,
            "gamma": 0.99,
        }
    if name == "dqn_td_target":
        return {"reward": f32(B), "next_q_values": f32((B, A)), "terminated": done, "gamma": 0.99}
    if name == "double_dqn_td_target":
        return {
            "reward": f32(B),
            "next_q_online": f32((B, A)),
            "next_q_target": f32((B, A)),
            "terminated": done,
            "gamma": 0.99,
        }
    if name == "dqn_loss":
        return {"q_values": f32((B, A)), "action": rng.integers(0, A, B), "target": f32(B)}
    if name == "huber_td_loss":
        return {
            "q_values": f32((B, A)),
            "action": rng.integers(0, A, B),
            "target": f32(B),
            "delta": 1.0,
        }
    if name == "clip_grad_norm":
        # B plays the part of the layer width, as for the target updates; a norm above the cap.
        return {"gradients": [f32((B, B)), f32(B)], "max_norm": 0.5}
    if name == "critic_loss":
        return {"q_values": f32(B), "target": f32(B)}
    actor = _mlp(rng, [F, 32, 32, 1], tanh_out=True)
    critic = _mlp(rng, [F + 1, 32, 32, 1], critic_state=F)
    if name == "ddpg_critic_target":
        return {
            "reward": f32(B),
            "next_state": f32((B, F)),
            "terminated": done,
            "target_actor": actor,
            "target_critic": critic,
            "gamma": 0.99,
        }
    if name in ("actor_loss", "deterministic_policy_gradient"):
        return {"states": f32((B, F)), "actor": actor, "critic": critic}
    if name in ("soft_update", "hard_update"):
        # B plays the part of the layer width: a [B, B] weight and a [B] bias.
        case: Case = {"target": [f32((B, B)), f32(B)], "online": [f32((B, B)), f32(B)]}
        if name == "soft_update":
            case["tau"] = 0.005
        return case
    if name == "epsilon_greedy":
        return {"q_values": f32((B, A)), "epsilon": 0.1}
    raise KeyError(name)


def _call(name: str, impl: str, B: int) -> Callable[[], Any]:
    """A zero-argument call of ``name``'s ``impl`` implementation on the fixed case."""
    equation = get_equation(name)
    case = _case(name, B)
    if name == "epsilon_greedy":
        if impl == "reference":
            rng = np.random.default_rng(0)
            q = case["q_values"]
            return lambda: equation.reference(q, epsilon=0.1, rng=rng)
        import torch

        generator = torch.Generator().manual_seed(0)
        q_t = torch.tensor(case["q_values"], dtype=torch.float32)
        return lambda: equation.torch(q_t, epsilon=0.1, rng=generator)
    backend: Backend = "numpy" if impl == "reference" else "torch"
    args, kwargs = equation.arguments(case, backend, "float32")
    fn = equation.implementation(backend)
    return lambda: fn(*args, **kwargs)


TIMED = [e.name for e in EQUATIONS if e.name != "linear_schedule"]


@pytest.mark.parametrize("B", BATCHES)
@pytest.mark.parametrize("impl", ["reference", "torch"])
@pytest.mark.parametrize("name", TIMED)
def test_equation_speed(benchmark: Any, name: str, impl: str, B: int) -> None:
    """Median time of one call; the summary prints reference median / torch median per group."""
    benchmark.group = f"{name} B={B}"
    benchmark.extra_info.update(impl=impl, baseline="reference")
    if impl == "reference" and B == 1024 and name in ("deterministic_policy_gradient",):
        benchmark.pedantic(_call(name, impl, B), rounds=3, iterations=1)
    else:
        benchmark(_call(name, impl, B))


def _mlp_pair() -> tuple[Any, Any]:
    import torch

    def make() -> torch.nn.Module:
        return torch.nn.Sequential(
            torch.nn.Linear(3, 400),
            torch.nn.ReLU(),
            torch.nn.Linear(400, 300),
            torch.nn.ReLU(),
            torch.nn.Linear(300, 1),
        )

    torch.manual_seed(0)
    return make(), make()


@pytest.mark.parametrize("style", ["lists", "modules"])
@pytest.mark.parametrize("impl", ["rlverify", "sb3"])
def test_soft_update_against_stable_baselines3(benchmark: Any, impl: str, style: str) -> None:
    """rlverify.torch.soft_update (one fused lerp) against SB3's polyak_update (a Python loop of mul_
    and add_ per tensor) on the same 3-400-300-1 MLP, τ = 0.005. Goal: ≥ 2× faster.

    ``lists``: both get pre-gathered parameter lists. ``modules``: each called the way its users
    call it, rlverify on the modules, SB3 on ``.parameters()`` generators.
    """
    target, online = _mlp_pair()
    benchmark.group = f"soft_update 3-400-300-1 MLP, {style}"
    benchmark.extra_info.update(impl=impl, baseline="sb3")
    params, target_params = list(online.parameters()), list(target.parameters())
    if impl == "rlverify":
        from rlverify.torch import soft_update

        if style == "lists":
            benchmark(lambda: soft_update(target_params, params, tau=0.005))
        else:
            benchmark(lambda: soft_update(target, online, tau=0.005))
    else:
        polyak = pytest.importorskip("stable_baselines3.common.utils").polyak_update
        if style == "lists":
            benchmark(lambda: polyak(params, target_params, 0.005))
        else:
            benchmark(lambda: polyak(online.parameters(), target.parameters(), 0.005))


@pytest.mark.parametrize("cap", ["above", "below"])
@pytest.mark.parametrize("impl", ["rlverify", "torch"])
def test_clip_grad_norm_against_torch(benchmark: Any, impl: str, cap: str) -> None:
    """rlverify.torch.clip_grad_norm against torch.nn.utils.clip_grad_norm_ on the gradients of a
    3-400-300-1 MLP, with the norm above the cap (every gradient scaled) and below it."""
    import torch

    _, network = _mlp_pair()
    network(torch.randn(64, 3)).square().mean().backward()
    parameters = list(network.parameters())
    gradients = [p.grad for p in parameters if p.grad is not None]
    max_norm = 1e-3 if cap == "above" else 1e6
    benchmark.group = f"clip_grad_norm 3-400-300-1 MLP, norm {cap} the cap"
    benchmark.extra_info.update(impl=impl, baseline="torch")
    if impl == "rlverify":
        from rlverify.torch import clip_grad_norm

        benchmark(lambda: clip_grad_norm(gradients, max_norm=max_norm))
    else:
        benchmark(lambda: torch.nn.utils.clip_grad_norm_(parameters, max_norm))
