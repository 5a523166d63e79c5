"""Math rendered at build time to MathML Core, so that pages need no script and no network.

Every ``:math:`` role and ``.. math::`` directive is converted by ``math_core`` (from PyPI) into a
``<math>`` element that the browser lays out itself. A formula the converter does not understand is a
build warning (an error under ``-W``), never a silently broken page.
"""

from __future__ import annotations

import html
from functools import cache
from typing import TYPE_CHECKING

from docutils import nodes
from sphinx.locale import _
from sphinx.util import logging
from sphinx.util.math import get_node_equation_number

if TYPE_CHECKING:
    from math_core import LatexToMathML
    from sphinx.application import Sphinx
    from sphinx.writers.html5 import HTML5Translator

logger = logging.getLogger(__name__)

NAME = "mathml"
"""The value of ``html_math_renderer`` that selects this renderer."""


@cache
def _converter() -> LatexToMathML:
    from math_core import LatexToMathML

    return LatexToMathML(pretty_print="never")


def to_mathml(latex: str, *, display: bool) -> str:
    """The MathML of ``latex``; raises ``math_core.LatexError`` on LaTeX it cannot convert."""
    return _converter().convert_with_local_state(latex, displaystyle=display)


def _convert(node: nodes.Element, latex: str, display: bool) -> str:
    from math_core import LatexError

    try:
        return to_mathml(latex, display=display)
    except LatexError as error:
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else "unknown error"
        logger.warning(
            "cannot render the formula %r as MathML: %s", latex, first_line, location=node
        )
        return f'<code class="math-error">{html.escape(latex)}</code>'


def visit_math(translator: HTML5Translator, node: nodes.math) -> None:
    translator.body.append(translator.starttag(node, "span", "", CLASS="math notranslate"))
    translator.body.append(_convert(node, node.astext(), display=False))
    translator.body.append("</span>")
    raise nodes.SkipNode


def visit_displaymath(translator: HTML5Translator, node: nodes.math_block) -> None:
    translator.body.append(translator.starttag(node, "div", CLASS="math notranslate"))
    if node.get("number"):
        number = get_node_equation_number(translator, node)
        translator.body.append(f'<span class="eqno">({number})')
        translator.add_permalink_ref(node, _("Link to this equation"))
        translator.body.append("</span>")
    # Like LaTeX's gather: formulas separated by a blank line are stacked, one per line.
    parts = [part for part in node.astext().split("\n\n") if part.strip()]
    for part in parts:
        translator.body.append(_convert(node, part, display=True))
    translator.body.append("</div>\n")
    raise nodes.SkipNode


def setup(app: Sphinx) -> None:
    app.add_html_math_renderer(
        NAME, inline_renderers=(visit_math, None), block_renderers=(visit_displaymath, None)
    )
