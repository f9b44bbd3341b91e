"""The robot-side client of ``sahorizon serve``: numpy, msgpack and websockets only (no torch, no
robosuite), so it runs on a robot's own computer.

    with PolicyClient("ws://127.0.0.1:8000") as client:
        client.metadata["obs_keys"], client.metadata["pred_horizon"]
        reply = client.infer({"robot0_eef_pos": history_To_by_3, ...}, seed=0)
        reply["chunk"]          # (T_H, 7) float32, env actions
        reply["exec_horizon"]   # T_a the server's rule chose
        reply["timing"]         # queue / sample / rule / total ms on the server

One request at a time per client (replies come in order); open one client per thread.
"""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from sahorizon.serving.protocol import PROTOCOL_VERSION, ServerError, check_reply
from sahorizon.serving.wire import pack, unpack


class PolicyClient:
    def __init__(self, url: str, open_timeout: float = 10.0, timeout: float | None = 60.0,
                 max_message_bytes: int = 1 << 22):
        from websockets.sync.client import connect

        try:  # entered here, left in close(): a client lives longer than one block
            self._ws = connect(url, open_timeout=open_timeout, compression=None, max_size=max_message_bytes,
                               ping_interval=None, proxy=None).__enter__()
        except (OSError, TimeoutError) as err:
            raise ConnectionError(f"{url}: cannot connect ({err})") from None
        self.url, self.timeout = url, timeout
        self.metadata = unpack(self._ws.recv(timeout=timeout))
        if self.metadata.get("type") != "metadata" or self.metadata.get("protocol") != PROTOCOL_VERSION:
            self._ws.close()
            raise ConnectionError(f"{url}: not a sahorizon policy server of protocol {PROTOCOL_VERSION} "
                                  f"(first message {self.metadata.get('type')!r}, protocol {self.metadata.get('protocol')!r})")
        self._next_id = 0

    def infer(self, obs: Mapping[str, np.ndarray], seed: int | None = None, **extra: Any) -> dict[str, Any]:
        """The server's reply for the history ``obs`` ``{key: (To, D)}`` (frames ``(To, H, W, 3)``): ``chunk``
        (T_H, 7), ``exec_horizon``,
        ``info``, ``timing`` and, here, ``round_trip_ms``. ``extra``: the protocol's other request fields
        (``generator``, ``prefix``, ``prefix_until``). A server error raises :class:`ServerError`."""
        self._next_id += 1
        frames = {k for k, shape in self.metadata.get("obs_shapes", {}).items() if len(shape) == 4}
        message: dict[str, Any] = {"type": "infer", "id": self._next_id,  # frames travel as uint8, the rest float32
                                   "obs": {k: np.asarray(v, dtype=np.uint8 if k in frames else np.float32)
                                           for k, v in obs.items()}}
        if seed is not None:
            message["seed"] = int(seed)
        message.update(extra)
        sent = time.perf_counter()
        self._ws.send(pack(message))
        reply = unpack(self._ws.recv(timeout=self.timeout))
        reply["round_trip_ms"] = (time.perf_counter() - sent) * 1e3
        if reply.get("id") not in (self._next_id, None):
            raise ServerError(f"reply to request {reply.get('id')!r} while waiting for {self._next_id}")
        return check_reply(reply, int(self.metadata["pred_horizon"]), int(self.metadata["action_dim"]))

    def close(self) -> None:
        self._ws.close()

    def __enter__(self) -> PolicyClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_for_server(url: str, timeout: float = 120.0, alive: Callable[[], bool] = lambda: True) -> None:
    """Return once the server at ``ws://HOST:PORT`` answers its health route (it loads and warms up
    first); ``TimeoutError`` after ``timeout`` s, ``ConnectionError`` as soon as ``alive()`` is false
    (e.g. the server's process exited)."""
    health = url.replace("ws://", "http://", 1).rstrip("/") + "/healthz"
    deadline = time.monotonic() + timeout
    while True:
        try:
            urllib.request.urlopen(health, timeout=1).read()
            return
        except OSError:
            if not alive():
                raise ConnectionError(f"{url}: the server stopped before it answered") from None
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url}: no answer on {health} in {timeout:.0f} s") from None
            time.sleep(0.2)


@contextlib.contextmanager
def serve_process(*serve_args: str, host: str = "127.0.0.1", timeout: float = 120.0) -> Iterator[str]:
    """``sahorizon serve SERVE_ARGS`` on a free port of ``host`` as its own process, for as long as the
    block runs; yields its URL once it answers, and ends it with SIGTERM (benchmarks, scripts)."""
    with socket.socket() as s:
        s.bind((host, 0))
        port = s.getsockname()[1]
    command = [sys.executable, "-c", "from sahorizon.cli.main import main; main()", "serve", *serve_args,
               "--host", host, "--port", str(port)]
    server = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        url = f"ws://{host}:{port}"
        wait_for_server(url, timeout, alive=lambda: server.poll() is None)
        yield url
    finally:
        server.terminate()
        server.wait(30)
