"""Each torch function against its NumPy reference, at the sizes its registry record names (float32
torch, float64 reference; the same inputs, from the record's benchmark case), ``soft_update`` against
Stable-Baselines3's ``polyak_update`` and ``clip_grad_norm`` against torch's ``clip_grad_norm_``.

Run with ``nox -s bench``; the summary at the end prints the ratios.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import pytest

from rlverify.registry import EQUATIONS, Backend, Equation


def benchmark_cases(equations: Sequence[Equation]) -> list[Any]:
    """Every equation at every size its record names, as pytest parameters."""
    return [
        pytest.param(equation, B, id=f"{equation.name}-{B}")
        for equation in equations
        for B in equation.benchmark.sizes
    ]


CASES = benchmark_cases(EQUATIONS)

SLOW_CALL = 0.2
"""Seconds: a call slower than this is timed over three rounds instead of calibrated ones."""


def _call(equation: Equation, impl: str, B: int) -> Callable[[], Any]:
    """A zero-argument call of ``equation``'s ``impl`` implementation on its benchmark case."""
    backend: Backend = "numpy" if impl == "reference" else "torch"
    args, kwargs = equation.arguments(equation.benchmark.case(B), backend, "float32")
    fn = equation.implementation(backend)
    return lambda: fn(*args, **kwargs)


@pytest.mark.parametrize("impl", ["reference", "torch"])
@pytest.mark.parametrize(("equation", "B"), CASES)
def test_equation_speed(benchmark: Any, equation: Equation, B: int, impl: str) -> None:
    """Median time of one call; the summary prints reference median / torch median per group."""
    benchmark.group = f"{equation.name} B={B}"
    benchmark.extra_info.update(impl=impl, baseline="reference")
    call = _call(equation, impl, B)
    started = time.perf_counter()
    call()
    if time.perf_counter() - started > SLOW_CALL:
        benchmark.pedantic(call, rounds=3, iterations=1)
    else:
        benchmark(call)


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
    """rlverify.torch.soft_update (its checks, then one ``lerp_`` per tensor) against SB3's
    polyak_update (a Python loop of ``mul_`` and ``add_`` per tensor, unchecked) on the same
    3-400-300-1 MLP, τ = 0.005. Goal: not slower than SB3's.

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
