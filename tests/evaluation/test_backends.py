"""Backends (issue L): the same episodes on local processes and on a real local Ray cluster.

The Ray tests start a single-node cluster with ``ray start --head`` on 127.0.0.1 and join it by
address, as a user joins a cluster; they are skipped where Ray is not installed.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sahorizon.evaluation.backends import Backend
from sahorizon.evaluation.evaluate import EvalConfig, evaluate
from sahorizon.evaluation.jobs import EpisodeSpec, run_specs
from sahorizon.rules import FixedSpec

MAX_STEPS = 24  # a few chunks of the tiny policy (T_H 8): outcomes, not success, are compared


def test_backend_settings_are_checked():
    assert Backend.parse("local") == Backend()
    assert Backend.parse({"kind": "ray", "address": "127.0.0.1:6379"}) == Backend("ray", "127.0.0.1:6379")
    assert Backend.parse(Backend("ray").to_dict()) == Backend("ray")
    with pytest.raises(ValueError, match="unknown backend 'rai'.*did you mean 'ray'"):
        Backend("rai")
    with pytest.raises(ValueError, match="address .* is for the ray backend"):
        Backend("local", "127.0.0.1:6379")
    with pytest.raises(ValueError, match="expected local, ray"):
        Backend.parse({"kind": "ray", "adress": "x"})


def test_without_ray_the_message_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(RuntimeError, match=r"needs Ray: pip install 'sahorizon\[ray\]'"):
        list(Backend("ray").map(abs, [1]))


def _outcome(row) -> tuple:
    """What an episode did (not how long it took): seed, success, length, every chunk's T_a and its
    jump from the previous chunk (which differs if any sampled action does)."""
    return row.seed, row.success, row.length, tuple((c.exec_horizon, c.jump) for c in row.chunks)


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """A real single-node Ray started on 127.0.0.1 (2 CPUs); yields its address, stopped afterwards."""
    from sahorizon.evaluation.backends import LOCAL_RAY_ENV, shutdown

    # the cluster and this driver on loopback only, the workers at the usual priority (set before
    # ray is first imported)
    for key, value in LOCAL_RAY_ENV.items():
        os.environ.setdefault(key, value)
    pytest.importorskip("ray")

    ray_cli = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    subprocess.run([ray_cli, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
                    "--include-dashboard=false", "--disable-usage-stats"], check=True, env=env,
                   capture_output=True, timeout=180)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        shutdown()
        subprocess.run([ray_cli, "stop", "--force"], env=env, capture_output=True, timeout=120)


@pytest.mark.slow
def test_local_and_ray_give_the_same_episodes_and_a_killed_worker_loses_nothing(ray_cluster, tiny_sa_run, tmp_path):
    checkpoint, _ = tiny_sa_run
    base = EpisodeSpec("lift", str(checkpoint), FixedSpec(4), max_steps=MAX_STEPS)
    seeds = list(range(100_000, 100_004))
    local = sorted(_outcome(r) for r in run_specs([base.with_seed(s) for s in seeds], workers=1))

    # the ray backend through `evaluate`, whose rows are appended as they arrive; one worker is killed
    # after the first row, mid-sweep: its episode is retried on a restarted actor
    killed = []

    def kill_one_worker(event) -> None:
        if event.name == "eval" and event.done == 1 and not killed:
            pids = subprocess.run(["pgrep", "-f", "ray::_Worker"], capture_output=True, text=True).stdout.split()
            assert pids, "no Ray worker process found"
            os.kill(int(pids[0]), signal.SIGKILL)
            killed.append(int(pids[0]))

    cfg = EvalConfig(checkpoint, "lift", 4, episodes=len(seeds), workers=2, max_steps=MAX_STEPS,
                     backend=Backend("ray", ray_cluster))
    out = tmp_path / "ray.jsonl"
    summary, rows = evaluate(cfg, out, kill_one_worker)
    assert killed and summary.episodes == len(seeds)
    assert sorted(_outcome(r) for r in rows) == local  # identical outcomes on both backends
    # every finished episode is in the file once; a re-run finds them all and runs nothing
    lines = out.read_text().splitlines()
    assert len(lines) == len(seeds)
    started = time.perf_counter()
    again, rows_again = evaluate(cfg, out)
    assert again.episodes == len(seeds) and out.read_text().splitlines() == lines
    assert time.perf_counter() - started < 30


def test_ray_calls_with_other_settings_replace_the_actors_not_wait_for_cpus(ray_cluster):
    """Two CPUs: a second set of 2 actors (another init) could never start while the first held them."""
    import threading

    backend = Backend("ray", ray_cluster)
    assert sorted(backend.map(abs, [-1, -2, -3], workers=2)) == [1, 2, 3]
    got: list[int] = []
    worker = threading.Thread(target=lambda: got.extend(backend.map(abs, [-4, -5], workers=2, init=time.sleep,
                                                                    init_args=(0,))), daemon=True)
    worker.start()
    worker.join(timeout=120)
    assert sorted(got) == [4, 5], "the second set of actors never ran (waiting for the first set's CPUs?)"
