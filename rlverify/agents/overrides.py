"""``--set FIELD=VALUE``: one config field from the command line, parsed by the field's type.

``rlverify train`` and ``rlverify sweep`` share this parser. A value is read as the field's annotation
says (``int``, ``float``, ``bool``, ``None`` where the field allows it, a tuple of integers written
``64,64``, one of a ``Literal``'s strings), then the config's own checks run on the result, so the
command line accepts exactly what :class:`~rlverify.agents.DQNConfig` and
:class:`~rlverify.agents.DDPGConfig` accept. Every refusal is a one-line
:class:`~rlverify.errors.ConfigError` naming the field and what it takes.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import re
import textwrap
import types
import typing
from collections.abc import Sequence
from typing import Any, Literal, Union

from rlverify.agents.config import AgentConfig, DDPGConfig, DQNConfig, SACConfig
from rlverify.errors import ConfigError

_NONE = ("none", "null")
_TRUE = ("true", "yes", "on", "1")
_FALSE = ("false", "no", "off", "0")


def _read(annotation: Any, text: str) -> Any:
    """``text`` as a value of ``annotation``; ValueError says what the annotation takes."""
    origin = typing.get_origin(annotation)
    if origin is Union or origin is types.UnionType:
        members = typing.get_args(annotation)
        if type(None) in members and text.strip().lower() in _NONE:
            return None
        others = [member for member in members if member is not type(None)]
        if len(others) == 1:
            return _read(others[0], text)
        raise ValueError(f"a value of {annotation}")  # pragma: no cover - no such field
    if origin is Literal:
        choices = typing.get_args(annotation)
        if text in choices:
            return text
        raise ValueError(f"one of {', '.join(map(str, choices))}")
    if origin is tuple:
        item = typing.get_args(annotation)[0]
        body = text.strip().strip("()[]")
        parts = [part.strip() for part in body.split(",") if part.strip()]
        if not parts:
            raise ValueError("comma-separated integers, e.g. 64,64")
        try:
            return tuple(_read(item, part) for part in parts)
        except ValueError:
            raise ValueError("comma-separated integers, e.g. 64,64") from None
    if annotation is bool:
        word = text.strip().lower()
        if word in _TRUE:
            return True
        if word in _FALSE:
            return False
        raise ValueError("true or false")
    if annotation is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError("an integer") from None
    if annotation is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError("a real number") from None
    raise ValueError(f"a value of {annotation}")  # pragma: no cover - no such field


def _hints(cls: type[DQNConfig] | type[DDPGConfig] | type[SACConfig]) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def field_type(cls: type[DQNConfig] | type[DDPGConfig] | type[SACConfig], name: str) -> str:
    """The field's annotation as written in the dataclass (``"float | None"``)."""
    for field in dataclasses.fields(cls):
        if field.name == name:
            return str(field.type)
    raise ConfigError(f"{cls.__name__} has no field {name!r}")


def parse_overrides(
    cls: type[DQNConfig] | type[DDPGConfig] | type[SACConfig], items: Sequence[str]
) -> dict[str, Any]:
    """``["gamma=0.9", "hidden_sizes=64,64"]`` → ``{"gamma": 0.9, "hidden_sizes": (64, 64)}``.

    The values are parsed by type only; :func:`apply_overrides` runs the config's checks. A field
    given twice keeps the last value, as with repeated command-line options.

    Raises:
        ConfigError: no ``=``, an unknown field (the message lists the fields), or a value the
            field's type cannot take (the message says what it takes).
    """
    hints = _hints(cls)
    names = [field.name for field in dataclasses.fields(cls)]
    values: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ConfigError(f"--set takes FIELD=VALUE, got {item!r}")
        if name not in names:
            raise ConfigError(
                f"--set {item}: {cls.__name__} has no field {name!r}; fields: {', '.join(names)}"
            )
        try:
            values[name] = _read(hints[name], text)
        except ValueError as error:
            raise ConfigError(
                f"--set {item}: {cls.__name__}.{name} ({field_type(cls, name)}) takes {error}, "
                f"got {text!r}"
            ) from None
    return values


def apply_overrides(
    config: AgentConfig, items: Sequence[str]
) -> tuple[AgentConfig, dict[str, Any]]:
    """``config`` with the ``--set`` items applied and checked, and the parsed values.

    Raises:
        ConfigError: as :func:`parse_overrides`, or the config's own check of the new values
            (prefixed with the ``--set`` items).
    """
    values = parse_overrides(type(config), items)
    if not values:
        return config, values
    try:
        changed: AgentConfig = dataclasses.replace(config, **values)
        return changed, values
    except ConfigError as error:
        given = " ".join(f"--set {item}" for item in items)
        raise ConfigError(f"{given}: {error}") from None


def check_matches(config: AgentConfig, values: dict[str, Any], where: str) -> None:
    """Refuse overrides that contradict a saved run's config (``--resume`` with ``--set``).

    Raises:
        ConfigError: names the first field whose saved value differs.
    """
    for name, value in values.items():
        saved = getattr(config, name)
        if saved != value:
            raise ConfigError(
                f"--set {name}={value!r} contradicts {where}, which was trained with "
                f"{name}={saved!r}; a resumed run keeps its config"
            )


_SENTENCE_END = re.compile(r"(?<!\.)\.\s+(?=[A-Z`:])")


def field_docs(cls: type[DQNConfig] | type[DDPGConfig] | type[SACConfig]) -> dict[str, str]:
    """The first sentence of each field's docstring (the string literal under the field), from
    the class or the nearest base that documents it."""
    docs: dict[str, str] = {}
    for owner in reversed([c for c in cls.__mro__ if dataclasses.is_dataclass(c)]):
        docs.update(_own_field_docs(owner))
    return docs


def _own_field_docs(cls: type) -> dict[str, str]:
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0]
    assert isinstance(body, ast.ClassDef)
    docs: dict[str, str] = {}
    for current, following in zip(body.body, body.body[1:]):
        if (
            isinstance(current, ast.AnnAssign)
            and isinstance(current.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            text = " ".join(following.value.value.split())
            # A sentence ends at a full stop before a capital letter or a code literal, not at
            # one inside "20000, 20001, ..." or "e.g. the".
            first = _SENTENCE_END.split(text, maxsplit=1)[0].rstrip(".").strip()
            docs[current.target.id] = re.sub(r":\w+:`~?([^`]*)`", r"\1", first).replace("``", "")
    return docs
