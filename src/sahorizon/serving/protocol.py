"""The policy server's messages (after openpi's websocket + msgpack convention), torch-free.

One connection, in order:

1. server -> client, on connect: ``{"type": "metadata", "protocol": 1, "version", "task", "policy",
   "obs_keys", "cameras", "obs_shapes": {key: [To, D]; a camera's frames "<camera>_image": [To, H, W,
   3]}, "obs_horizon", "pred_horizon", "action_dim", "rule":
   {...the horizon rule's spec...}, "max_message_bytes"}``;
2. client -> server, any number of times: ``{"type": "infer", "obs": {key: array (To, D)}}`` (frames:
   uint8 arrays (To, H, W, 3)) with,
   optionally, ``"id"`` (echoed back), ``"seed"`` (an int: the chunk is drawn from a generator seeded
   with it; absent: from fresh entropy), ``"generator"`` (a torch CPU generator's state as a uint8
   array: the chunk is drawn from it and the reply carries the state after the draw, so a client
   that owns a generator gets exactly the chunks an in-process run would), ``"prefix"`` (P, 7) and
   ``"prefix_until"`` (the coherence option ``inpaint``: sahorizon.coherence);
3. server -> client, one reply per request, in order: ``{"type": "chunk", "id", "chunk": (T_H, 7)
   float32, "exec_horizon": T_a, "info": {...the rule's, e.g. "forecast": [T_H]...}, "timing":
   {"queue_ms", "sample_ms", "rule_ms", "total_ms"}}`` (+ ``"generator"``), or ``{"type": "error",
   "id", "error": "<one line>"}``; a bad request gets an error reply and the connection stays open.

Observations are the history ``o_{t-To+1..t}``, oldest first (sahorizon.timeline); actions are the
environment's (un-normalised, ``[pos(3), axis_angle(3), gripper(1)]``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

PROTOCOL_VERSION = 1
GENERATOR_STATE_BYTES = 5056  # a torch CPU (Mersenne Twister) generator's get_state()
_ID_TYPES = (int, str, type(None))


class RequestError(ValueError):
    """A request the server cannot serve; its text (one line) goes back in the error reply."""


@dataclass(frozen=True)
class InferRequest:
    obs: dict[str, np.ndarray]  # {key: (To, D)} float32
    id: int | str | None = None
    seed: int | None = None
    generator: np.ndarray | None = None  # (GENERATOR_STATE_BYTES,) uint8
    prefix: np.ndarray | None = None  # (P, action_dim) float32
    prefix_until: float = 1.0


def _int(message: Mapping[str, Any], key: str, low: int = 0, high: int = 2**63 - 1) -> int | None:
    value = message.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise RequestError(f"{key!r} must be an int in [{low}, {high}], got {value!r}")
    return value


def _float_array(value: Any, what: str, shape: tuple[int, ...]) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise RequestError(f"{what} must be an array, got {type(value).__name__}")
    if value.dtype.kind not in "fiu":
        raise RequestError(f"{what} must be a float array, got dtype {value.dtype}")
    if value.shape != shape:
        raise RequestError(f"{what} must have shape {list(shape)}, got {list(value.shape)}")
    out = value.astype(np.float32)
    if not np.isfinite(out).all():
        raise RequestError(f"{what} holds NaN or inf")
    return out


def _frames(value: Any, what: str, shape: tuple[int, ...]) -> np.ndarray:
    """A camera's frames: a uint8 array of exactly ``shape`` (To, H, W, 3), kept as it is."""
    if not isinstance(value, np.ndarray) or value.dtype != np.uint8:
        got = value.dtype if isinstance(value, np.ndarray) else type(value).__name__
        raise RequestError(f"{what} must be uint8 frames, got {got}")
    if value.shape != shape:
        raise RequestError(f"{what} must have shape {list(shape)}, got {list(value.shape)}")
    return value


def parse_infer(message: Mapping[str, Any], obs_shapes: Mapping[str, tuple[int, ...]], action_dim: int,
                pred_horizon: int) -> InferRequest:
    """The request in ``message`` checked against the served policy's observation shapes, or a
    :class:`RequestError` naming the key, shape, dtype or value that is wrong. Extra keys of ``obs``
    (other sensors) are ignored, as a policy ignores them."""
    kind = message.get("type", "infer")
    if kind != "infer":
        raise RequestError(f"unknown message type {kind!r}; a client sends 'infer'")
    request_id = message.get("id")
    if not isinstance(request_id, _ID_TYPES) or isinstance(request_id, bool):
        raise RequestError(f"'id' must be an int or a string, got {type(request_id).__name__}")
    unknown = set(message) - {"type", "id", "obs", "seed", "generator", "prefix", "prefix_until"}
    if unknown:
        raise RequestError(f"unknown request keys {sorted(map(str, unknown))}")
    obs = message.get("obs")
    if not isinstance(obs, Mapping):
        raise RequestError("'obs' must be a map {key: array (To, D)}")
    missing = [k for k in obs_shapes if k not in obs]
    if missing:
        raise RequestError(f"'obs' lacks {missing}; the policy reads {list(obs_shapes)}")
    arrays = {k: _frames(obs[k], f"obs[{k!r}]", tuple(shape)) if len(shape) == 4
              else _float_array(obs[k], f"obs[{k!r}]", tuple(shape)) for k, shape in obs_shapes.items()}
    generator = message.get("generator")
    if generator is not None:
        if not isinstance(generator, np.ndarray) or generator.dtype != np.uint8 \
                or generator.shape != (GENERATOR_STATE_BYTES,):
            raise RequestError(f"'generator' must be a uint8 array of shape [{GENERATOR_STATE_BYTES}] "
                               f"(a torch CPU generator's state)")
        if message.get("seed") is not None:
            raise RequestError("give 'seed' or 'generator', not both")
    prefix = message.get("prefix")
    if prefix is not None:
        if not isinstance(prefix, np.ndarray) or prefix.ndim != 2 or not 1 <= prefix.shape[0] < pred_horizon:
            raise RequestError(f"'prefix' must be an array (P, {action_dim}) with 1 <= P < {pred_horizon}")
        prefix = _float_array(prefix, "'prefix'", (prefix.shape[0], action_dim))
    until = message.get("prefix_until", 1.0)
    if isinstance(until, bool) or not isinstance(until, (int, float)) or not 0.0 < until <= 1.0:
        raise RequestError(f"'prefix_until' must be a number in (0, 1], got {until!r}")
    return InferRequest(arrays, request_id, _int(message, "seed"), None if generator is None else generator.copy(),
                        prefix, float(until))


def error_reply(request_id: Any, text: str) -> dict[str, Any]:
    return {"type": "error", "id": request_id if isinstance(request_id, _ID_TYPES) else None, "error": text}


class ServerError(RuntimeError):
    """The server answered a request with an error (its text)."""


def check_reply(message: Mapping[str, Any], pred_horizon: int, action_dim: int) -> dict[str, Any]:
    """A chunk reply, checked (client side), or :class:`ServerError` with the server's message."""
    kind = message.get("type")
    if kind == "error":
        raise ServerError(str(message.get("error")))
    if kind != "chunk":
        raise ServerError(f"unexpected reply type {kind!r}")
    chunk = message.get("chunk")
    if not isinstance(chunk, np.ndarray) or chunk.shape != (pred_horizon, action_dim):
        raise ServerError(f"reply chunk must have shape [{pred_horizon}, {action_dim}]")
    t_a = message.get("exec_horizon")
    if isinstance(t_a, bool) or not isinstance(t_a, int) or not 1 <= t_a <= pred_horizon:
        raise ServerError(f"reply exec_horizon must be an int in [1, {pred_horizon}], got {t_a!r}")
    return dict(message)
