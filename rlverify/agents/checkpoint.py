"""Checkpoint files: a ``torch.save`` archive of tensors, numbers, strings, lists and dicts only.

They are read with ``torch.load(weights_only=True)``, which refuses to build any other object, so
loading a checkpoint never runs code from the file. NumPy arrays travel as tensors and come back as
arrays. Every file carries a format name and version; anything else gets a one-line
:class:`~rlverify.errors.CheckpointError`.
"""

from __future__ import annotations

import os
import pickle
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rlverify.errors import CheckpointError

FORMAT = "rlverify-agent-checkpoint"
"""The value of the ``format`` key every checkpoint carries."""

FORMAT_VERSION = 1
"""Bumped whenever the layout changes; a file of another version is refused, not misread."""

_NUMPY = "__numpy__"


def encode(value: Any) -> Any:
    """Turn NumPy arrays (at any depth of dicts, lists and tuples) into tagged tensors."""
    if isinstance(value, np.ndarray):
        return {_NUMPY: torch.from_numpy(np.ascontiguousarray(value).copy())}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {key: encode(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [encode(item) for item in value]
    return value


def decode(value: Any) -> Any:
    """Undo :func:`encode`: tagged tensors become NumPy arrays again."""
    if isinstance(value, dict):
        if set(value) == {_NUMPY} and isinstance(value[_NUMPY], torch.Tensor):
            return value[_NUMPY].numpy().copy()
        return {key: decode(item) for key, item in value.items()}
    if isinstance(value, list):
        return [decode(item) for item in value]
    return value


def write(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    """Write ``payload`` atomically: to a temporary file first, then renamed over ``path``.

    A run killed while saving leaves the previous checkpoint intact.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    document = {"format": FORMAT, "format_version": FORMAT_VERSION, **encode(payload)}
    temporary = target.with_name(f".{target.name}.tmp-{os.getpid()}")
    try:
        torch.save(document, temporary)
        os.replace(temporary, target)
    finally:
        if temporary.exists():
            temporary.unlink()
    return target


def read(path: str | os.PathLike[str], *, algo: str | None) -> dict[str, Any]:
    """Read a checkpoint written by :func:`write` for ``algo``: ``"dqn"``, ``"ddpg"`` or ``None``
    (either).

    Raises:
        CheckpointError: the file is missing, truncated, not a checkpoint, of another format
            version, or made by the other algorithm.
    """
    source = Path(path)
    if not source.is_file():
        raise CheckpointError(f"no checkpoint file at {str(source)!r}")
    try:
        document = torch.load(source, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        if not zipfile.is_zipfile(source):
            raise CheckpointError(
                f"{str(source)!r} is not a readable checkpoint (not a torch archive)"
            ) from None
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(error))
        what = f": {found.group(1)}" if found else ""
        raise CheckpointError(
            f"{str(source)!r} holds objects a checkpoint never contains and was not loaded{what}"
        ) from None
    except Exception as error:  # torch.load on arbitrary bytes can raise almost anything
        raise CheckpointError(
            f"{str(source)!r} is not a readable checkpoint (truncated or not a torch archive: "
            f"{type(error).__name__})"
        ) from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise CheckpointError(f"{str(source)!r} is not an rlverify agent checkpoint")
    version = document.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"{str(source)!r} has checkpoint format version {version!r}; this rlverify reads "
            f"version {FORMAT_VERSION}"
        )
    found = document.get("algo")
    if found not in ("dqn", "ddpg"):
        raise CheckpointError(f"{str(source)!r} names an unknown algorithm {found!r}")
    if algo is not None and found != algo:
        raise CheckpointError(
            f"{str(source)!r} is a {str(found).upper()} checkpoint, not a {algo.upper()} one"
        )
    decoded: dict[str, Any] = decode(document)
    return decoded
