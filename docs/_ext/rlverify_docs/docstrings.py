"""Docstring fixes for autodoc.

- Napoleon reads Google-style sections (``Args:``, ``Returns:``) in functions and classes, but it also
  takes the first ``words: more words`` of an attribute's docstring for ``type: description``, and
  would turn "The result is a regression target: computed without gradient" into a type named "The
  result is a regression target". Here it only sees the docstrings of functions, methods and
  classes.
- A value without a docstring of its own (a preset dictionary, say) would be documented by its
  type's docstring, ``dict``'s: such a docstring is dropped, so that the completeness check sees the
  value as undocumented.
"""

from __future__ import annotations

import inspect
import typing
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sphinx.application import Sphinx

_VALUES = ("data", "attribute", "property")


def _words(text: str) -> list[str]:
    return text.split()


def drop_type_docstring(
    _app: Sphinx, _what: str, _name: str, obj: Any, _options: Any, lines: list[str]
) -> None:
    if isinstance(obj, (type, ModuleType)) or inspect.isroutine(obj):
        return
    owners = [type(obj), typing.get_origin(obj)]  # dict[str, Any] forwards dict's docstring
    for owner in owners:
        inherited = inspect.getdoc(owner) if owner is not None else None
        if inherited and _words("\n".join(lines)) == _words(inherited):
            lines.clear()
            return


def setup(app: Sphinx) -> None:
    from sphinx.ext.napoleon import _process_docstring

    app.setup_extension("sphinx.ext.napoleon")
    for listener in list(app.events.listeners.get("autodoc-process-docstring", [])):
        if listener.handler is _process_docstring:
            app.disconnect(listener.id)

    def napoleon_except_values(
        app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]
    ) -> None:
        if what not in _VALUES:
            _process_docstring(app, typing.cast("Any", what), name, obj, options, lines)

    app.connect("autodoc-process-docstring", drop_type_docstring, priority=400)
    app.connect("autodoc-process-docstring", napoleon_except_values)
