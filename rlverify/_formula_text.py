"""LaTeX formulas as plain Unicode text, for terminals: ``\\gamma (1 - d_i)`` becomes ``γ (1 − dᵢ)``.

The registry writes each formula in LaTeX for the docs, which render it as MathML. A terminal report
shows the same formula through :func:`to_unicode`: Greek letters and operators become their Unicode
characters, sub- and superscripts become Unicode sub- and superscript characters where every one of
their characters has one (``s'_i`` → ``s′ᵢ``, ``\\theta^-`` → ``θ⁻``) and ``_x`` / ``^x`` otherwise
(``\\theta^Q`` → ``θ^Q``), fractions are written with a slash, and sizing commands (``\\bigl``,
``\\left``) are dropped. It covers the LaTeX that math formulas use; an unknown command is written as
its name, so nothing is lost and nothing raises.
"""

from __future__ import annotations

import re

__all__ = ["to_unicode"]

_SYMBOLS = {
    # Greek
    "alpha": "α", "beta": "β", "gamma": "γ", "delta": "δ", "epsilon": "ε", "varepsilon": "ε",
    "zeta": "ζ", "eta": "η", "theta": "θ", "vartheta": "ϑ", "iota": "ι", "kappa": "κ",
    "lambda": "λ", "mu": "μ", "nu": "ν", "xi": "ξ", "pi": "π", "rho": "ρ", "sigma": "σ",
    "tau": "τ", "upsilon": "υ", "phi": "φ", "varphi": "φ", "chi": "χ", "psi": "ψ", "omega": "ω",
    "Gamma": "Γ", "Delta": "Δ", "Theta": "Θ", "Lambda": "Λ", "Xi": "Ξ", "Pi": "Π", "Sigma": "Σ",
    "Phi": "Φ", "Psi": "Ψ", "Omega": "Ω",
    # operators and relations
    "leftarrow": "←", "gets": "←", "rightarrow": "→", "to": "→", "mapsto": "↦",
    "Leftarrow": "⇐", "Rightarrow": "⇒", "le": "≤", "leq": "≤", "ge": "≥", "geq": "≥",
    "ne": "≠", "neq": "≠", "approx": "≈", "sim": "∼", "equiv": "≡", "propto": "∝", "cdot": "·",
    "times": "×", "pm": "±", "mp": "∓", "infty": "∞", "in": "∈", "notin": "∉", "subset": "⊂",
    "cup": "∪", "cap": "∩", "sum": "∑", "prod": "∏", "int": "∫", "nabla": "∇", "partial": "∂",
    "forall": "∀", "exists": "∃", "neg": "¬", "land": "∧", "lor": "∨", "circ": "∘",
    "dots": "…", "ldots": "…", "cdots": "⋯", "vert": "|", "lvert": "|", "rvert": "|",
    "mid": "|", "Vert": "‖", "lVert": "‖", "rVert": "‖", "langle": "⟨", "rangle": "⟩",
    "lfloor": "⌊", "rfloor": "⌋", "lceil": "⌈", "rceil": "⌉",
    # named functions, written as words
    "max": "max", "min": "min", "arg": "arg", "argmax": "argmax", "argmin": "argmin",
    "sup": "sup", "inf": "inf", "lim": "lim", "log": "log", "ln": "ln", "exp": "exp",
    "sin": "sin", "cos": "cos", "tanh": "tanh", "det": "det", "sgn": "sgn",
    # spacing
    ",": " ", ";": " ", ":": " ", " ": " ", "quad": " ", "qquad": " ", "!": "",
    # escaped characters
    "{": "{", "}": "}", "|": "‖", "%": "%", "&": "&", "_": "_", "#": "#", "$": "$",
}  # fmt: skip

# Sizing commands: the delimiter that follows is kept, the command is not ("." is no delimiter).
_SIZES = frozenset(
    f"{size}{side}" for size in ("big", "Big", "bigg", "Bigg") for side in ("", "l", "r", "m")
) | {"left", "right", "middle"}

# Commands whose one argument is text (or a name) to copy as it is.
_TEXT = frozenset({"text", "textrm", "textit", "mathrm", "mathit", "mathbf", "operatorname"})

_FRACTIONS = frozenset({"frac", "tfrac", "dfrac", "cfrac"})

_CALLIGRAPHIC = dict(zip("ABCDEFGHIJKLMNOPQRSTUVWXYZ", "𝒜ℬ𝒞𝒟ℰℱ𝒢ℋℐ𝒥𝒦ℒℳ𝒩𝒪𝒫𝒬ℛ𝒮𝒯𝒰𝒱𝒲𝒳𝒴𝒵"))

_SUBSCRIPTS = dict(
    zip("0123456789+−=()aehijklmnoprstuvxβγρφχ", "₀₁₂₃₄₅₆₇₈₉₊₋₌₍₎ₐₑₕᵢⱼₖₗₘₙₒₚᵣₛₜᵤᵥₓᵦᵧᵨᵩᵪ")
)
_SUPERSCRIPTS = dict(
    zip(
        "0123456789+−=()abcdefghijklmnoprstuvwxyzABDEGHIJKLMNOPRTUVWβγδθφχ",
        "⁰¹²³⁴⁵⁶⁷⁸⁹⁺⁻⁼⁽⁾ᵃᵇᶜᵈᵉᶠᵍʰⁱʲᵏˡᵐⁿᵒᵖʳˢᵗᵘᵛʷˣʸᶻᴬᴮᴰᴱᴳᴴᴵᴶᴷᴸᴹᴺᴼᴾᴿᵀᵁⱽᵂᵝᵞᵟᶿᵠᵡ",
    )
)
_PRIME = "′"
_CELL = "\x00"  # an `&` (a column break), until the environment around it is known

_TOKEN = re.compile(r"\\[A-Za-z]+|\\.|\s+|.", re.DOTALL)


def to_unicode(latex: str) -> str:
    """``latex`` (a math-mode formula) as one line of Unicode text."""
    return _Parser(_TOKEN.findall(latex)).render()


class _Parser:
    def __init__(self, tokens: list[str]) -> None:
        self.tokens = tokens
        self.at = 0

    def render(self) -> str:
        text = self._sequence(stop=()).replace(_CELL, " ")
        text = re.sub(r" {2,}", " ", text)
        return re.sub(r" ([;,)])", r"\1", text).strip()

    def _next(self) -> str | None:
        if self.at >= len(self.tokens):
            return None
        token = self.tokens[self.at]
        self.at += 1
        return token

    def _peek(self) -> str | None:
        return self.tokens[self.at] if self.at < len(self.tokens) else None

    def _sequence(self, stop: tuple[str, ...]) -> str:
        """Render tokens up to (and consuming) the first one in ``stop``, or to the end."""
        out: list[str] = []
        while (token := self._next()) is not None:
            if token in stop:
                break
            if token in ("_", "^"):
                out.append(_script(self._argument(), superscript=token == "^"))
            else:
                out.append(self._token(token))
        return "".join(out)

    def _argument(self) -> str:
        """One argument: a braced group, a command, or a single character."""
        while (token := self._peek()) is not None and token.isspace():
            self.at += 1
        token = self._next()
        if token is None:
            return ""
        if token == "{":
            return self._sequence(stop=("}",))
        return self._token(token)

    def _raw_argument(self) -> str:
        """A braced group's source text as it is (for ``\\text`` and environment names)."""
        while (token := self._peek()) is not None and token.isspace():
            self.at += 1
        if self._peek() != "{":
            return self._next() or ""
        self.at += 1
        depth, parts = 0, []
        while (token := self._next()) is not None:
            if token == "}" and depth == 0:
                break
            depth += {"{": 1, "}": -1}.get(token, 0)
            parts.append(token[1:] if token in ("\\{", "\\}", "\\_", "\\%", "\\&") else token)
        return "".join(parts)

    def _token(self, token: str) -> str:
        if token == "{":
            return self._sequence(stop=("}",))
        if token.isspace():
            return " "
        if token == "-":
            return "−"
        if token == "'":
            return _PRIME
        if token == "&":
            return _CELL
        if token == "~":
            return " "
        if not token.startswith("\\"):
            return token
        name = token[1:]
        if name == "\\":
            return "; "
        if name in _SYMBOLS:
            return _SYMBOLS[name]
        if name in _SIZES:
            delimiter = self._argument()
            return "" if delimiter == "." else delimiter
        if name in _FRACTIONS:
            numerator, denominator = self._argument(), self._argument()
            return f"{_operand(numerator)}/{_operand(denominator)}"
        if name == "sqrt":
            return f"√{_operand(self._argument())}"
        if name in _TEXT:
            return self._raw_argument()
        if name == "mathcal":
            letters = self._argument()
            return "".join(_CALLIGRAPHIC.get(c, c) for c in letters)
        if name == "begin":
            environment = self._raw_argument()
            body = self._sequence(stop=("\\end",))
            self._raw_argument()  # the environment's name again
            rows = re.sub(r"[\s;]+$", "", body.strip())
            if environment.startswith("cases"):  # value & condition \\ value & condition
                return "{ " + re.sub(rf"\s*{_CELL}\s*", ", ", rows) + " }"
            return rows
        return name  # an unknown command: its name, so that nothing is lost


def _is_atom(text: str) -> bool:
    """A single symbol, optionally primed or scripted: needs no parentheses."""
    return bool(re.fullmatch(r"[^\W_]+[′]*", text)) or len(text.rstrip(_PRIME)) <= 1


def _operand(text: str) -> str:
    text = text.strip()
    return text if _is_atom(text) else f"({text})"


def _script(text: str, *, superscript: bool) -> str:
    text = text.strip()
    table = _SUPERSCRIPTS if superscript else _SUBSCRIPTS
    if text and all(c in table or c == _PRIME for c in text):
        return "".join(table.get(c, c) for c in text)
    return ("^" if superscript else "_") + _operand(text)
