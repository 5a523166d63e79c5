"""Gradient clipping by global norm: its record, input strategy and bugs."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

from rlverify.registry.bugs import BugHypothesis
from rlverify.registry.cases import Case, bench_normal
from rlverify.registry.record import Benchmark, Equation, Symbol
from rlverify.registry.strategies import floats, gradient_lists
from rlverify.registry.tolerance import Outputs, UlpTolerance, scale_of

__all__ = ["clip_grad_norm_cases"]


# --- clip_grad_norm ------------------------------------------------------------------------------


@st.composite
def clip_grad_norm_cases(draw: st.DrawFn) -> Case:
    return {
        "gradients": draw(gradient_lists()),
        "max_norm": draw(st.one_of(st.sampled_from([1.0, math.inf]), floats(1e-3, 100.0))),
    }


def _clip(case: Case, how: str) -> Outputs:
    g = [np.asarray(g_k, dtype=np.float64) for g_k in case["gradients"]]
    c = case["max_norm"]
    norms = [float(np.sqrt(np.sum(g_k**2))) for g_k in g]
    if how == "per_tensor":
        return [g_k * min(1.0, c / (n + 1e-6)) for g_k, n in zip(g, norms, strict=True)]
    if how == "by_value":
        return [np.clip(g_k, -c, c) for g_k in g]
    norm = {
        "uncapped": float(np.sqrt(sum(n**2 for n in norms))),
        "squared": float(sum(n**2 for n in norms)),
        "sum_of_norms": float(sum(norms)),
    }[how]
    coefficient = c / (norm + 1e-6)
    if how != "uncapped":
        coefficient = min(1.0, coefficient)
    return [g_k * coefficient for g_k in g]


CLIP_GRAD_NORM_BUGS: tuple[BugHypothesis, ...] = (
    BugHypothesis(
        "per_tensor_norm",
        "clips each gradient by its own norm instead of by the norm of all of them together",
        "compute one total norm sqrt(Σ_k ‖g_k‖²) and scale every gradient by the same coefficient",
        lambda c: _clip(c, "per_tensor"),
    ),
    BugHypothesis(
        "clip_by_value",
        "clamps every entry to [−c, c] (clip_grad_value_) instead of scaling by the global norm",
        "scale every gradient by min(1, c / (‖g‖ + 1e-6)): torch.nn.utils.clip_grad_norm_",
        lambda c: _clip(c, "by_value"),
    ),
    BugHypothesis(
        "scales_up",
        "rescales the gradients to norm c also when they are smaller: the coefficient is not "
        "capped at 1",
        "use min(1, c / (‖g‖ + 1e-6))",
        lambda c: _clip(c, "uncapped"),
    ),
    BugHypothesis(
        "squared_norm",
        "divides by the squared norm Σ_k ‖g_k‖² (a missing square root)",
        "‖g‖ = sqrt(Σ_k ‖g_k‖²)",
        lambda c: _clip(c, "squared"),
    ),
    BugHypothesis(
        "sum_of_norms",
        "adds up the per-gradient norms Σ_k ‖g_k‖ instead of sqrt(Σ_k ‖g_k‖²)",
        "‖g‖ = sqrt(Σ_k ‖g_k‖²), the norm of all gradients as one vector",
        lambda c: _clip(c, "sum_of_norms"),
    ),
)


def _bench_clip_grad_norm(B: int) -> Case:
    # B plays the part of the layer width; the norm is above the cap, so every gradient is scaled.
    rng = np.random.default_rng(0)
    return {"gradients": [bench_normal(rng, (B, B)), bench_normal(rng, B)], "max_norm": 0.5}


def _clip_scale(case: Case) -> float:
    # The norm sums n squares: its relative error, and the coefficient's, is at most about n ulps;
    # the coefficient is at most 1, so each clipped entry is off by n ulps of the largest gradient.
    entries = sum(np.size(g) for g in case["gradients"])
    return (entries + 4) * scale_of(case["gradients"])


CLIP_GRAD_NORM = Equation(
    name="clip_grad_norm",
    title="Gradient clipping by global norm",
    section=None,
    formula=r"g_k \leftarrow g_k \min\Bigl(1, \frac{c}{\lVert g \rVert_2 + \varepsilon}\Bigr),"
    r" \quad \lVert g \rVert_2 = \sqrt{\textstyle\sum_k \lVert g_k \rVert_2^2}",
    symbols=(
        Symbol(
            "g_k",
            "gradients",
            "the gradients, arrays of any shapes; torch scales them in place",
        ),
        Symbol("c", "max_norm", "the largest global norm let through, > 0 (inf: no clipping)"),
        Symbol(r"\varepsilon", "(constant)", "10⁻⁶, torch's, keeps the coefficient finite"),
    ),
    citation="Pascanu, Mikolov & Bengio (2013), On the difficulty of training recurrent neural "
    "networks, Algorithm 1; torch.nn.utils.clip_grad_norm_",
    cases=clip_grad_norm_cases,
    positional=("gradients",),
    keyword=("max_norm",),
    in_place="gradients",
    tolerance=UlpTolerance(
        4,
        _clip_scale,
        "the norm sums the squares of every entry, so it and the coefficient round by up to "
        "about n ulps for n entries; the coefficient is at most 1.",
    ),
    notes=(
        "The reference returns new arrays; the torch implementation scales the tensors in place "
        "and returns the total norm before clipping, as torch.nn.utils.clip_grad_norm_ does, "
        "with the same gradients bit for bit.",
        "One coefficient scales every gradient, so the direction of the whole gradient is kept; "
        "gradients within the cap are left as they are.",
    ),
    bugs=CLIP_GRAD_NORM_BUGS,
    benchmark=Benchmark(_bench_clip_grad_norm),
)


EQUATIONS: tuple[Equation, ...] = (CLIP_GRAD_NORM,)
