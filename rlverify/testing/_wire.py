"""The plain data that ``rlverify check`` and the process running the user's function exchange.

Messages are JSON documents, each framed by an 8-byte length. Arrays travel as their dtype, shape
and raw bytes in base64; nothing is ever unpickled. The parent side reads what the child sends with
:func:`read_array` and :func:`decode_result`, which accept only arrays of known dtypes whose bytes
fit their shape, lists, tuples and JSON scalars: anything else is a :class:`ProtocolError`, which
the check reports as a failure.

Internal to :mod:`rlverify.testing.commands` and :mod:`rlverify.testing._check_child`.
"""

from __future__ import annotations

import base64
import json
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DTYPES",
    "MAX_MESSAGE",
    "MAX_TIMES",
    "ProtocolError",
    "Unreadable",
    "dumps",
    "frame",
    "loads",
    "read_array",
    "write_array",
]

MAX_MESSAGE = 256 * 2**20
"""The longest message either side accepts, in bytes."""

MAX_TIMES = 100_000
"""The most times one request may have the child call the function on the same arguments (the
kit's repeated calls of a sampler: one exchange for all of them)."""

DTYPES = (
    "bool",
    "uint8",
    "int8",
    "int16",
    "int32",
    "int64",
    "float16",
    "float32",
    "float64",
)
"""The dtypes an array may have on the wire (NumPy's names; torch's tensors use the same)."""


class ProtocolError(Exception):
    """What the child sent is not a message of the protocol."""


class Unreadable:
    """A result the child could not put into plain data (an object of another type): reading
    outputs from it fails, as reading that object would have."""

    def __init__(self, type_name: str) -> None:
        self.type_name = type_name

    def __repr__(self) -> str:
        return f"<a {self.type_name} the check cannot read>"


def frame(document: Any) -> bytes:
    """``document`` as one framed message."""
    body = dumps(document).encode()
    if len(body) > MAX_MESSAGE:
        raise ProtocolError(f"a message of {len(body)} bytes is over the limit")
    return len(body).to_bytes(8, "big") + body


def dumps(document: Any) -> str:
    return json.dumps(document, allow_nan=True, separators=(",", ":"))


def loads(body: bytes) -> Any:
    try:
        return json.loads(body.decode())
    except (UnicodeDecodeError, ValueError, RecursionError) as error:
        raise ProtocolError(f"not a JSON message: {error}") from None


def write_array(array: NDArray[Any]) -> dict[str, Any]:
    """An array as plain data: ``{"dtype", "shape", "data"}``."""
    array = np.asarray(array)
    return {
        "dtype": array.dtype.name,
        "shape": list(array.shape),
        "data": base64.b64encode(array.tobytes(order="C")).decode("ascii"),
    }


def read_array(document: Any) -> NDArray[Any]:
    """The array ``document`` describes, checked: a known dtype, a shape of non-negative ints,
    bytes that fill it exactly. A fresh, writable copy."""
    if not isinstance(document, dict):
        raise ProtocolError(f"expected an array, got {type(document).__name__}")
    dtype, shape, data = document.get("dtype"), document.get("shape"), document.get("data")
    if dtype not in DTYPES:
        raise ProtocolError(f"an array of dtype {dtype!r} is not allowed")
    if (
        not isinstance(shape, list)
        or len(shape) > 32
        or not all(type(n) is int and 0 <= n < 2**40 for n in shape)
    ):
        raise ProtocolError(f"an array's shape must be a list of sizes, got {shape!r}")
    if not isinstance(data, str):
        raise ProtocolError("an array's data must be base64 text")
    try:
        raw = base64.b64decode(data.encode("ascii"), validate=True)
    except (ValueError, UnicodeEncodeError):
        raise ProtocolError("an array's data is not base64") from None
    kind = np.dtype(dtype)
    if len(raw) != math.prod(shape) * kind.itemsize:
        raise ProtocolError(
            f"an array of shape {shape} and dtype {dtype} cannot hold {len(raw)} bytes"
        )
    array: NDArray[Any] = np.frombuffer(raw, dtype=kind).reshape(shape).copy()
    return array
