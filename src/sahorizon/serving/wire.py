"""The bytes on the wire: msgpack with numpy arrays encoded explicitly (DESIGN.md, serving).

An array travels as the map ``{"__ndarray__": True, "dtype": "<f4", "shape": [2, 10], "data": <bytes>}``
(openpi's convention: dtype string, shape, raw little-endian bytes). Only plain numeric and bool
dtypes are accepted in either direction: an object, string, void or structured dtype is refused,
nothing is ever unpickled, and a decoded array is a read-only view of the message's own bytes,
checked to hold exactly ``prod(shape)`` items. Imports neither torch nor robosuite, so a robot's
computer can run it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import msgpack
import numpy as np

ARRAY_TAG = "__ndarray__"
_KINDS = "biuf"  # bool, signed and unsigned ints, floats: what observations, actions and states are
MAX_DIMS = 8


class WireError(ValueError):
    """A message that is not well-formed sahorizon msgpack (its text names what is wrong)."""


def _encode_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in _KINDS or obj.dtype.fields is not None:
            raise WireError(f"refusing to send an array of dtype {obj.dtype} (only bool, int and float arrays travel)")
        little = obj.astype(obj.dtype.newbyteorder("<"), copy=False)
        return {ARRAY_TAG: True, "dtype": little.dtype.str, "shape": list(obj.shape),
                "data": np.ascontiguousarray(little).tobytes()}
    if isinstance(obj, np.generic):
        return obj.item()
    raise WireError(f"cannot send a {type(obj).__name__}")


def _decode_array(d: Mapping[str, Any]) -> np.ndarray:
    dtype_str, shape, data = d.get("dtype"), d.get("shape"), d.get("data")
    if not isinstance(dtype_str, str) or not isinstance(data, bytes) or not isinstance(shape, list):
        raise WireError("an array needs a dtype string, a shape list and data bytes")
    if len(shape) > MAX_DIMS or not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
        raise WireError(f"bad array shape {shape!r}")
    try:
        dtype = np.dtype(dtype_str)
    except TypeError:
        raise WireError(f"unknown array dtype {dtype_str!r}") from None
    if dtype.kind not in _KINDS or dtype.fields is not None or dtype.subdtype is not None:
        raise WireError(f"refusing an array of dtype {dtype_str!r} (only bool, int and float arrays are accepted)")
    count = 1
    for n in shape:
        count *= n
    if count * dtype.itemsize != len(data):
        raise WireError(f"array of shape {shape} and dtype {dtype_str} needs {count * dtype.itemsize} bytes, "
                        f"got {len(data)}")
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _object_hook(d: dict[str, Any]) -> Any:
    return _decode_array(d) if d.get(ARRAY_TAG) is True else d


def pack(message: Mapping[str, Any]) -> bytes:
    """A message (maps, lists, str, numbers, bool, None, bytes and numpy arrays) as msgpack bytes."""
    return msgpack.packb(message, default=_encode_default, use_bin_type=True)


def unpack(data: bytes | bytearray | memoryview | str) -> dict[str, Any]:
    """The message a peer sent (a map), or :class:`WireError` naming what is wrong with it."""
    if isinstance(data, str):
        raise WireError("expected a binary msgpack message, got a text frame")
    try:
        message = msgpack.unpackb(bytes(data), object_hook=_object_hook, raw=False, strict_map_key=True,
                                  use_list=True)
    except WireError:
        raise
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as err:
        raise WireError(f"not a msgpack message ({type(err).__name__}{f': {err}' if str(err) else ''})") from None
    if not isinstance(message, dict):
        raise WireError(f"a message must be a map, got {type(message).__name__}")
    return message
