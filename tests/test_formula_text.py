"""LaTeX formulas as Unicode text for terminal reports (rlverify._formula_text)."""

from __future__ import annotations

import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rlverify._formula_text import to_unicode
from rlverify.registry import EQUATIONS


@pytest.mark.parametrize(
    ("latex", "text"),
    [
        pytest.param(
            r"y_i = r_i + \gamma (1 - d_i) \max_{a'} Q(s'_i, a'; \theta^-)",
            "yᵢ = rᵢ + γ (1 − dᵢ) maxₐ′ Q(s′ᵢ, a′; θ⁻)",
            id="subscripts-primes-minus",
        ),
        pytest.param(
            r"\mathcal{L}(\theta) = \frac{1}{N} \sum_i \bigl(Q(s_i, a_i; \theta) - y_i\bigr)^2",
            "ℒ(θ) = 1/N ∑ᵢ (Q(sᵢ, aᵢ; θ) − yᵢ)²",
            id="fraction-sum-sizing",
        ),
        pytest.param(
            r"\mathcal{L}_{critic}(\theta^Q) = -\frac{1}{N}",
            "ℒ_critic(θ^Q) = −1/N",
            id="scripts-without-unicode-forms",
        ),
        pytest.param(
            r"\theta^{\pi'} \leftarrow \tau \theta + (1 - \tau)\, \theta'",
            "θ^π′ ← τ θ + (1 − τ) θ′",
            id="primed-superscript-and-thin-space",
        ),
        pytest.param(
            r"\nabla_{\theta^{\pi}} \big|_{a = \pi(s)}",
            "∇_(θ^π) |_(a = π(s))",
            id="compound-scripts-in-parentheses",
        ),
        pytest.param(
            r"\min\!\left(\tfrac{t}{T}, 1\right) \frac{a + b}{2 c}",
            "min(t/T, 1) (a + b)/(2 c)",
            id="compound-fraction-parts",
        ),
        pytest.param(
            r"a = \begin{cases} \arg\max_{a'} Q(s, a') & \text{w.p. } 1 - \epsilon \\"
            r" \mathrm{Uniform}\{0, \dots, A - 1\} & \text{w.p. } \epsilon \end{cases}",
            "a = { argmaxₐ′ Q(s, a′), w.p. 1 − ε; Uniform{0, …, A − 1}, w.p. ε }",
            id="cases",
        ),
        pytest.param(r"\text{non-terminal}\ x", "non-terminal x", id="text-keeps-its-hyphen"),
        pytest.param(r"\left. f \right|_{x=0}", "f |ₓ₌₀", id="null-delimiter"),
        pytest.param(r"\sqrt{x^2 + y^{10}}", "√(x² + y¹⁰)", id="sqrt"),
        pytest.param(r"\foo{x}", "foox", id="unknown-command-keeps-its-name"),
    ],
)
def test_formulas_read_as_unicode(latex: str, text: str) -> None:
    assert to_unicode(latex) == text


_LATEX_LEFT = re.compile(r"\\|[_^]\{|\b(frac|tfrac|bigl|bigr|left|right|mathcal|mathrm|text)\b")


@pytest.mark.parametrize(
    ("name", "latex"),
    [
        pytest.param(equation.name, formula, id=f"{equation.name}-{which}")
        for equation in EQUATIONS
        for which, formula in (("formula", equation.formula), ("handout", equation.handout_formula))
        if formula
    ],
)
def test_every_registry_formula_leaves_no_latex(name: str, latex: str) -> None:
    """What a terminal report prints for each equation has no command, brace group or sizing
    word left in it."""
    text = to_unicode(latex)
    assert not _LATEX_LEFT.search(text), f"{name}: {text}"
    assert "\n" not in text
    assert text.count("(") == text.count(")"), f"{name}: {text}"


_PIECES = st.sampled_from(
    ["\\frac", "\\sqrt", "\\left", "\\right", "\\bigl", "\\text", "\\begin{cases}", "\\end{cases}",
     "\\mathcal", "\\alpha", "\\\\", "\\,", "\\{", "\\}", "{", "}", "_", "^", "&", "'", "-", "x",
     "(", ")", " ", "\\unknown", "\\", "1"]
)  # fmt: skip


@given(st.lists(_PIECES, max_size=30).map("".join))
def test_any_input_gives_one_line_without_raising(latex: str) -> None:
    """Malformed LaTeX (unbalanced braces, a command without its argument) still gives text."""
    text = to_unicode(latex)
    assert "\n" not in text
    assert "\x00" not in text
