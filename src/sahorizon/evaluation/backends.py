"""Where episodes run: local worker processes (the embedded default) or tasks on a Ray cluster.

A :class:`Backend` maps a module-level function over picklable items on ``workers`` processes
of ``threads`` torch threads each, yielding results as they finish (any order). Each process runs
``init(*init_args)`` once and keeps its module state (the episode caches of
:mod:`sahorizon.evaluation.jobs`: policy, forecaster, env) across items:

- ``local``: a ``spawn`` multiprocessing pool, made per call (as before this module).
- ``ray``: ``workers`` actors of ``threads`` CPUs each, kept for the life of the driver so that
  their caches outlive one call (a calibration makes many); a call with other settings (another
  ``init``, worker or thread count) replaces them. ``address`` None starts a Ray on this
  machine (on 127.0.0.1, its workers at the usual priority, not Ray's default nice 15);
  ``"auto"`` or ``HOST:PORT`` joins a running cluster. An actor whose
  process dies is restarted and its unfinished item run again (``max_restarts``,
  ``max_task_retries``): episodes are deterministic in their spec, so a retried one gives the row
  the lost one would have, and the callers append rows as they arrive, so a killed driver loses no
  finished episode either; a re-run skips them.

Ray is the optional extra ``sahorizon[ray]``; without it ``ray`` fails with one line naming the extra.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from sahorizon.config import did_you_mean

KINDS = ("local", "ray")
RAY_EXTRA = "pip install 'sahorizon[ray]'"


@dataclass(frozen=True)
class Backend:
    kind: str = "local"
    address: str | None = None  # ray only: None starts one here; "auto" or HOST:PORT joins a cluster

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown backend {self.kind!r}{did_you_mean(self.kind, KINDS)}; choose from "
                             f"{', '.join(KINDS)}")
        if self.address is not None and self.kind != "ray":
            raise ValueError(f"an address ({self.address!r}) is for the ray backend, not {self.kind!r}")

    @classmethod
    def parse(cls, value: Any, where: str = "backend") -> Backend:
        """From a config value: ``"local"``, ``"ray"`` or ``{kind: ray, address: HOST:PORT}``."""
        if isinstance(value, Backend):
            return value
        if isinstance(value, str):
            return cls(value)
        if isinstance(value, dict) and set(value) <= {"kind", "address"} and isinstance(value.get("kind", "local"), str):
            return cls(value.get("kind", "local"), value.get("address"))
        raise ValueError(f"{where}: expected local, ray or {{kind: ray, address: HOST:PORT}}, got {value!r}")

    def to_dict(self) -> str | dict[str, str]:
        return self.kind if self.address is None else {"kind": self.kind, "address": self.address}

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any], workers: int = 1, threads: int = 1,
            init: Callable[..., None] | None = None, init_args: tuple = ()) -> Iterator[Any]:
        """``fn(item)`` for every item, as each finishes. Local with one worker (or one item): in this
        process, in order."""
        items = list(items)
        if not items:
            return
        if self.kind == "ray":
            yield from _ray_map(self.address, fn, items, workers, threads, init, init_args)
            return
        if workers <= 1 or len(items) <= 1:
            if init is not None:
                init(*init_args)
            yield from map(fn, items)
            return
        pool = mp.get_context("spawn").Pool(min(workers, len(items)), initializer=init, initargs=init_args)
        try:
            yield from pool.imap_unordered(fn, items)
        finally:
            pool.terminate()
            pool.join()


LOCAL = Backend()


# ------------------------------------------------------------------ ray
def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RuntimeError(f"the ray backend needs Ray: {RAY_EXTRA}") from None
    return ray


class _Worker:
    """One Ray actor: ``init`` once, then items one at a time (its module caches persist)."""

    def __init__(self, init: Callable[..., None] | None, init_args: tuple) -> None:
        if init is not None:
            init(*init_args)

    def call(self, fn: Callable[[Any], Any], item: Any) -> Any:
        return fn(item)


_actors: dict[tuple, list[Any]] = {}  # (address, workers, threads, init, init_args) -> the live actors (one set)


LOCAL_RAY_ENV = {
    # one machine: every Ray address on loopback (Ray's switch for a single-node Ray; read when
    # ray is first imported), not the machine's outward address
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    # Ray runs its workers at nice 15 by default: beside any other busy process they starve (a
    # 24-step episode took minutes here); at 0 they share the CPU as local workers do
    "RAY_worker_niceness": "0",
    # Ray 2.61 turns token authentication on by default and refuses to start a cluster without a
    # token; a single-node Ray on loopback that this process starts needs none
    "RAY_AUTH_MODE": "disabled",
}


def connect(address: str | None) -> Any:
    """Ray, initialised in this process (once): a new single-node Ray on 127.0.0.1 (``LOCAL_RAY_ENV``),
    or the cluster at ``address``."""
    if address is None:
        for key, value in LOCAL_RAY_ENV.items():
            os.environ.setdefault(key, value)
    ray = import_ray()
    if not ray.is_initialized():
        # the workers inherit this environment (MUJOCO_GL, thread counts) on a Ray started here
        options: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
        if address is None:
            options.update(num_cpus=os.cpu_count())
        ray.init(address=address, **options)
    return ray


def _ray_map(address: str | None, fn: Callable[[Any], Any], items: list[Any], workers: int, threads: int,
             init: Callable[..., None] | None, init_args: tuple) -> Iterator[Any]:
    ray = connect(address)
    from ray.util import ActorPool

    key = (address, workers, threads, init, init_args)
    if key not in _actors:
        for old in _actors.pop(next(iter(_actors)), []) if _actors else []:
            ray.kill(old)  # one set at a time: a second would wait for the CPUs the first holds
        actor = ray.remote(_Worker).options(num_cpus=threads, max_restarts=-1, max_task_retries=-1)
        _actors[key] = [actor.remote(init, init_args) for _ in range(workers)]
    pool = ActorPool(_actors[key])
    yield from pool.map_unordered(lambda a, item: a.call.remote(fn, item), items)


def shutdown() -> None:
    """Leave Ray (if this process joined or started one); the actors kept go with it."""
    _actors.clear()
    if "ray" in sys.modules and sys.modules["ray"] is not None and sys.modules["ray"].is_initialized():
        sys.modules["ray"].shutdown()
