"""``sahorizon serve``: a websocket policy server that samples chunks and decides T_a (protocol.py).

The robot's computer keeps the executor and its action queue (DESIGN.md); the server only answers
"chunk and T_a for this observation history". Sampling is serialised: one chunk at a time, in one
worker thread with the configured torch threads, while the event loop keeps reading, checking and
answering every connection (a bad request is answered at once, without waiting for a sampling).
So concurrent clients queue for the sampler; ``timing.queue_ms`` says how long each waited.

Robustness: a message that is not msgpack, names unknown keys, has wrong shapes or dtypes or
non-finite values gets an error reply and the connection stays open; a message over
``max_message_bytes`` closes that connection (websocket code 1009); a client that disconnects
mid-request only loses its own reply. Each connection logs its first bad message and, at close,
how many there were. ``GET /healthz`` on the same port answers ``ok``.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import http
import logging
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sahorizon.policies.base import TracedChunk
from sahorizon.rules import RuleSpec
from sahorizon.serving.protocol import PROTOCOL_VERSION, InferRequest, RequestError, error_reply, parse_infer
from sahorizon.serving.wire import WireError, pack, unpack

log = logging.getLogger("sahorizon.serve")
HEALTH_PATH = "/healthz"
# the rules a deployment can use: the oracle and near_far are evaluation bounds (they read the object's true
# position), random is a control matched to another rule's calibration run
SERVABLE_RULES = ("fixed", "sa", "dvac")


class ServeError(RuntimeError):
    """The server cannot start (its text names the checkpoint, forecaster or port)."""


@dataclass(frozen=True)
class ServeConfig:
    checkpoint: str
    rule: RuleSpec
    task: str | None = None  # told to clients in the metadata (checked against the task's observations)
    host: str = "127.0.0.1"
    port: int = 8000  # 0: any free port (tests)
    max_message_bytes: int = 1 << 20
    threads: int = 1  # torch threads of the sampling thread
    sampler: str | None = None
    num_inference_steps: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.rule, RuleSpec):
            raise TypeError(f"ServeConfig.rule must be a RuleSpec, got {type(self.rule).__name__}")
        if self.rule.name not in SERVABLE_RULES:
            raise ValueError(f"rule {self.rule.name!r} cannot be served: the oracle rules are evaluation bounds and "
                             f"random a matched control (serve {', '.join(SERVABLE_RULES)})")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must lie in [0, 65535], got {self.port}")
        for name in ("max_message_bytes", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


class PolicyServer:
    """The loaded policy and rule, and what a connection does with them."""

    def __init__(self, cfg: ServeConfig):
        from sahorizon.evaluation.jobs import SamplerOverride
        from sahorizon.model_dir import model_id
        from sahorizon.policies.checkpoint import load_policy

        self.cfg = cfg
        if not Path(cfg.checkpoint).is_dir():
            raise ServeError(f"{cfg.checkpoint}: no such checkpoint folder")
        try:
            policy = load_policy(cfg.checkpoint)
        except (FileNotFoundError, ValueError) as err:
            raise ServeError(f"{cfg.checkpoint}: {err}") from None
        if cfg.sampler is not None or cfg.num_inference_steps is not None:
            policy = SamplerOverride(policy, cfg.sampler, cfg.num_inference_steps)
        self.policy, self.spec = policy, policy.spec
        self.obs_shapes = {k: (self.spec.obs_horizon, d) for k, d in self.spec.obs_dims}
        size = self.spec.image_size  # a vision policy's frames: (To, H, W, 3) uint8
        self.obs_shapes.update({k: (self.spec.obs_horizon, size, size, 3) for k in self.spec.image_keys})
        if cfg.task is not None:
            self._check_task(cfg.task)
        try:
            self.rule = cfg.rule.build(0)
        except (FileNotFoundError, ValueError) as err:
            raise ServeError(f"rule {cfg.rule.name!r}: {err}") from None
        self.metadata = {
            "type": "metadata", "protocol": PROTOCOL_VERSION, "version": _version(), "task": cfg.task,
            "policy": type(getattr(policy, "policy", policy)).__name__, "checkpoint": Path(cfg.checkpoint).name,
            "checkpoint_id": model_id(cfg.checkpoint),
            "model_ids": {role: model_id(path) for role, path in {"checkpoint": cfg.checkpoint,
                                                                   **cfg.rule.model_paths()}.items()},
            "obs_keys": list(self.spec.obs_keys), "cameras": list(self.spec.cameras),
            "obs_shapes": {k: list(s) for k, s in self.obs_shapes.items()}, "obs_horizon": self.spec.obs_horizon,
            "pred_horizon": self.spec.pred_horizon, "action_dim": self.spec.action_dim,
            "rule": cfg.rule.to_dict(), "max_message_bytes": cfg.max_message_bytes}
        self._sampler = ThreadPoolExecutor(1, thread_name_prefix="sahorizon-sampler",
                                           initializer=torch.set_num_threads, initargs=(cfg.threads,))
        self._warm_up()

    def _check_task(self, task: str) -> None:
        from sahorizon.tasks import get_task

        try:
            spec = get_task(task)
        except (KeyError, ValueError) as err:
            raise ServeError(str(err)) from None
        width = dict(self.spec.obs_dims).get("object")
        if width is not None and width != spec.object_dim:
            raise ServeError(f"{self.cfg.checkpoint}: not a {task} policy (its 'object' observation is {width}-D, "
                             f"{task}'s is {spec.object_dim}-D)")

    def _warm_up(self) -> None:
        """One chunk and one decision on a zero observation in the sampling thread: a forecaster that does
        not fit the policy fails here, at start-up, not on the first client's request."""
        zeros = {k: np.zeros(s, np.float32) for k, s in self.obs_shapes.items()}
        try:
            self._sampler.submit(self.infer, InferRequest(zeros, seed=0), time.perf_counter()).result()
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            self._sampler.shutdown(wait=True)
            raise ServeError(f"{self.cfg.checkpoint} with rule {self.cfg.rule.name!r} "
                             f"({', '.join(f'{k} {v}' for k, v in self.cfg.rule.model_paths().items()) or 'no models'})"
                             f": the first chunk failed ({type(err).__name__}: {err})") from None

    def infer(self, request: InferRequest, received: float) -> dict[str, Any]:
        """One chunk and its T_a (runs in the sampling thread); ``received``: ``perf_counter()`` at arrival."""
        started = time.perf_counter()
        generator = torch.Generator()
        if request.generator is not None:
            try:
                generator.set_state(torch.from_numpy(request.generator.copy()))
            except RuntimeError as err:
                raise RequestError(f"'generator' is not a torch CPU generator state ({err})") from None
        elif request.seed is not None:
            generator.manual_seed(request.seed)
        else:
            generator.seed()
        history = {k: request.obs[k] for k in self.spec.input_keys}  # {key: (To, D)} float32, frames uint8
        kwargs: dict[str, Any] = {}
        if request.prefix is not None:
            kwargs = {"prefix": request.prefix[None], "prefix_until": request.prefix_until}
        needs_trace = bool(getattr(self.rule, "needs_trace", False))
        out = self.policy.predict_chunk({k: v[None] for k, v in history.items()}, generator=generator,
                                        trace=needs_trace, **kwargs)
        trace = None
        if isinstance(out, TracedChunk):
            out, trace = out.actions, out.trace
        chunk = out.detach().cpu().numpy()[0]  # (T_H, 7) float32
        sampled = time.perf_counter()
        decision = self.rule.decide(chunk.astype(np.float64), history, trace)
        decided = time.perf_counter()
        reply = {"type": "chunk", "id": request.id, "chunk": chunk.astype(np.float32),
                 "exec_horizon": decision.checked(len(chunk)), "info": dict(decision.info),
                 "timing": {"queue_ms": (started - received) * 1e3, "sample_ms": (sampled - started) * 1e3,
                            "rule_ms": (decided - sampled) * 1e3, "total_ms": (decided - received) * 1e3}}
        if request.generator is not None:
            reply["generator"] = generator.get_state().numpy()
        return reply

    async def answer(self, data: bytes | str) -> bytes:
        """The reply to one message (errors included); never raises for a bad message."""
        received = time.perf_counter()
        request_id = None
        try:
            message = unpack(data)
            request_id = message.get("id")
            request = parse_infer(message, self.obs_shapes, self.spec.action_dim, self.spec.pred_horizon)
            reply = await asyncio.get_running_loop().run_in_executor(self._sampler, self.infer, request, received)
            return pack(reply)
        except (WireError, RequestError) as err:
            raise _BadMessage(pack(error_reply(request_id, str(err))), str(err)) from None
        except Exception as err:  # the policy or rule failed on a well-formed request (e.g. absurd values)
            text = f"internal error: {type(err).__name__}: {err}"
            raise _Failed(pack(error_reply(request_id, text)), text) from err

    async def handle(self, connection: Any) -> None:
        """One connection: metadata, then a reply per message until the client leaves."""
        from websockets.exceptions import ConnectionClosed

        peer, bad, failed = connection.remote_address, 0, 0
        try:
            await connection.send(pack(self.metadata))
            async for data in connection:
                try:
                    reply = await self.answer(data)
                except _Failed as err:
                    failed += 1
                    if failed == 1:
                        log.error("%s: request failed; later failures are counted", peer, exc_info=err.__cause__)
                    reply = err.reply
                except _BadMessage as err:
                    bad += 1
                    if bad == 1:
                        log.warning("%s: bad request (%s); later ones are counted", peer, err.text)
                    reply = err.reply
                await connection.send(reply)
        except ConnectionClosed:
            pass
        finally:
            if bad or failed:
                log.warning("%s: %d bad and %d failed request(s) on this connection", peer, bad, failed)

    def close(self) -> None:
        self._sampler.shutdown(wait=True)


class _BadMessage(Exception):
    def __init__(self, reply: bytes, text: str):
        super().__init__(text)
        self.reply, self.text = reply, text


class _Failed(_BadMessage):
    pass


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("sahorizon")
    except PackageNotFoundError:
        return "unknown"


def _health(connection: Any, request: Any) -> Any:
    if request.path == HEALTH_PATH:
        return connection.respond(http.HTTPStatus.OK, "ok\n")
    return None


async def _listen(server: PolicyServer, stop: asyncio.Event, on_bound: Callable[[int], None]) -> None:
    """Serve until ``stop`` is set; ``on_bound(port)`` once listening (port 0 picks a free one)."""
    from websockets.asyncio.server import serve

    cfg = server.cfg
    try:
        ws = await serve(server.handle, cfg.host, cfg.port, process_request=_health, max_size=cfg.max_message_bytes,
                         compression=None, ping_interval=None)
    except OSError as err:
        if err.errno == errno.EADDRINUSE:
            raise ServeError(f"{cfg.host}:{cfg.port} is in use by another process; choose another --port") from None
        raise ServeError(f"cannot listen on {cfg.host}:{cfg.port}: {err.strerror or err}") from None
    on_bound(ws.sockets[0].getsockname()[1])
    async with ws:
        await stop.wait()


def serve_forever(cfg: ServeConfig, on_ready: Callable[[str, dict[str, Any]], None] | None = None) -> None:
    """Load, warm up and serve until interrupted (Ctrl-C or SIGTERM end it cleanly); ``on_ready(url, metadata)``
    once listening."""
    server = PolicyServer(cfg)

    def bound(port: int) -> None:
        if on_ready is not None:
            on_ready(f"ws://{cfg.host}:{port}", server.metadata)

    try:
        asyncio.run(_listen(server, asyncio.Event(), bound))
    finally:
        server.close()


@contextlib.contextmanager
def running_server(cfg: ServeConfig) -> Iterator[str]:
    """A server on a background thread for as long as the block runs; yields its ``ws://`` URL."""
    server = PolicyServer(cfg)
    loop = asyncio.new_event_loop()
    stop, ready, bound, failed = asyncio.Event(), threading.Event(), [], []

    def run() -> None:
        try:
            loop.run_until_complete(_listen(server, stop, lambda port: (bound.append(port), ready.set())))
        except BaseException as err:  # reported to the caller below
            failed.append(err)
            ready.set()

    thread = threading.Thread(target=run, name="sahorizon-serve", daemon=True)
    thread.start()
    ready.wait(30)
    try:
        if failed:
            raise failed[0]
        yield f"ws://{cfg.host}:{bound[0]}"
    finally:
        loop.call_soon_threadsafe(stop.set)
        thread.join(30)
        loop.close()
        server.close()
