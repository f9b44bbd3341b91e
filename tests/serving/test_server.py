"""The policy server on loopback with a real (tiny) Lift policy and forecaster: metadata, health,
seeded chunks equal to in-process sampling, remote episodes equal to in-process ones, bad requests
answered without disturbing a good client, start-up errors that name what is wrong."""

import json
import socket
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from sahorizon.cli.main import app
from sahorizon.envs.disturbance import make_env
from sahorizon.evaluation.rollout import rollout
from sahorizon.horizon import sa_rate
from sahorizon.policies.checkpoint import load_policy
from sahorizon.rules import FixedSpec, OracleSpec, SASpec
from sahorizon.serving.client import PolicyClient
from sahorizon.serving.protocol import ServerError
from sahorizon.serving.remote import RemotePolicy, ServerHorizon
from sahorizon.serving.server import ServeConfig, ServeError, running_server
from sahorizon.serving.wire import pack, unpack

runner = CliRunner()


@pytest.fixture(scope="module")
def sa_rule(tiny_sa_run):
    """SA with a C_att that ends the first chunk of an episode after about 3 actions, so T_a varies."""
    checkpoint, forecaster = tiny_sa_run
    policy, env = load_policy(checkpoint), make_env("lift")
    obs = env.reset(100000)
    history = {k: np.stack([obs[k]] * 2).astype(np.float32) for k in policy.spec.obs_keys}
    chunk = policy.predict_chunk({k: v[None] for k, v in history.items()}, generator=torch.Generator().manual_seed(0))
    att = SASpec(str(forecaster), 1.0).build().forecast(chunk[0].numpy().astype(np.float64), history)
    return SASpec(str(forecaster), float(sa_rate(att, 0.5)[:3].sum()))


@pytest.fixture(scope="module")
def server(tiny_sa_run, sa_rule):
    checkpoint, _ = tiny_sa_run
    with running_server(ServeConfig(str(checkpoint), sa_rule, task="lift", port=0, max_message_bytes=1 << 16)) as url:
        yield url


def _zeros(meta):
    return {k: np.zeros(s, np.float32) for k, s in meta["obs_shapes"].items()}


def test_metadata_health_and_seeded_chunks(server, tiny_sa_run, sa_rule):
    checkpoint, _ = tiny_sa_run
    assert urllib.request.urlopen(server.replace("ws://", "http://") + "/healthz", timeout=10).read() == b"ok\n"
    with PolicyClient(server) as client:
        meta = client.metadata
        assert meta["task"] == "lift" and meta["pred_horizon"] == 8 and meta["action_dim"] == 7
        assert meta["obs_shapes"]["object"] == [2, 10] and meta["rule"] == sa_rule.to_dict()
        assert set(meta["model_ids"]) == {"checkpoint", "forecaster"}
        a, b = client.infer(_zeros(meta), seed=5), client.infer(_zeros(meta), seed=5)
        assert np.array_equal(a["chunk"], b["chunk"]) and a["chunk"].shape == (8, 7) and 1 <= a["exec_horizon"] <= 8
        assert len(a["info"]["forecast"]) == 8 and a["timing"]["total_ms"] >= a["timing"]["sample_ms"] > 0
        # a generator's state travels: the chunk is the in-process one and the state comes back advanced
        local = torch.Generator().manual_seed(11)
        expected = load_policy(checkpoint).predict_chunk({k: v[None] for k, v in _zeros(meta).items()}, generator=local)
        reply = client.infer(_zeros(meta), generator=torch.Generator().manual_seed(11).get_state().numpy())
        assert np.array_equal(reply["chunk"], expected[0].numpy())
        assert np.array_equal(reply["generator"], local.get_state().numpy())


def test_a_remote_episode_is_the_in_process_episode(server, tiny_sa_run, sa_rule):
    checkpoint, _ = tiny_sa_run
    env = make_env("lift")
    with PolicyClient(server) as client:
        for seed in (100000, 100001):
            remote = rollout(env, RemotePolicy(client), ServerHorizon(), seed, max_steps=40)
            local = rollout(env, load_policy(checkpoint), sa_rule.build(seed), seed, max_steps=40)
            horizons = [c.exec_horizon for c in remote.chunks]
            assert horizons == [c.exec_horizon for c in local.chunks] and len(set(horizons)) > 1
            assert (remote.success, remote.length) == (local.success, local.length)
            assert [c.info["forecast"] for c in remote.chunks] == [c.info["forecast"] for c in local.chunks]
            assert remote.chunks[0].info["server"]["round_trip_ms"] > 0


def test_bad_requests_get_errors_and_the_connection_and_server_stay_up(server):
    with PolicyClient(server) as client:
        meta, good = client.metadata, _zeros(client.metadata)
        ws = client._ws
        bad = [b"\xc1", "a text frame", pack({"obs": {}}), pack({"type": "reset"}),
               pack({"obs": {**good, "object": np.zeros((2, 9), np.float32)}}),
               pack({"obs": {**good, "object": np.full((2, 10), np.nan, np.float32)}}),
               pack({"obs": good, "generator": np.zeros(5056, np.uint8)}),
               pack({"obs": good, "seed": 1, "generator": torch.Generator().get_state().numpy()})]
        for message in bad:
            ws.send(message)
            reply = unpack(ws.recv(timeout=30))
            assert reply["type"] == "error" and reply["error"], reply
        assert client.infer(good, seed=1)["chunk"].shape == (8, 7)
        with pytest.raises(ServerError, match="lacks"):
            client.infer({"object": good["object"]})
    # a message over the limit closes only its own connection (1009), another client is served
    with connect(server, compression=None, proxy=None) as ws:
        unpack(ws.recv(timeout=30))
        ws.send(pack({"obs": {"object": np.zeros(1 << 15, np.float32)}}))
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=30)
        assert closed.value.rcvd.code == 1009
    # a client that leaves before its reply does not disturb the next one
    with connect(server, compression=None, proxy=None) as ws:
        unpack(ws.recv(timeout=30))
        ws.send(pack({"type": "infer", "obs": good}))
    with PolicyClient(server) as client:
        assert client.infer(good, seed=2)["exec_horizon"] >= 1


def test_start_up_errors_name_what_is_wrong(tiny_sa_run, tmp_path):
    checkpoint, forecaster = tiny_sa_run
    with pytest.raises(ServeError, match="nowhere: no such checkpoint"):
        running_server(ServeConfig(str(tmp_path / "nowhere"), FixedSpec(4), port=0)).__enter__()
    with pytest.raises(ServeError, match="not a can policy"):
        running_server(ServeConfig(str(checkpoint), FixedSpec(4), task="can", port=0)).__enter__()
    with pytest.raises(ServeError, match="rule 'fixed'.*the first chunk failed.*16 exceeds the chunk length 8"):
        running_server(ServeConfig(str(checkpoint), FixedSpec(16), port=0)).__enter__()
    shipped = Path(__file__).resolve().parents[2] / "artifacts" / "lift_forecaster"  # T_H 32, the policy's is 8
    with pytest.raises(ServeError, match="forecaster .*lift_forecaster.*the first chunk failed.*shape"):
        running_server(ServeConfig(str(checkpoint), SASpec(str(shipped), 50.0), port=0)).__enter__()
    with pytest.raises(ValueError, match="cannot be served"):
        ServeConfig(str(checkpoint), OracleSpec(), port=0)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ServeError, match=f"127.0.0.1:{port} is in use"):
            running_server(ServeConfig(str(checkpoint), FixedSpec(4), port=port)).__enter__()
        r = runner.invoke(app, ["serve", "--checkpoint", str(checkpoint), "--exec-horizon", "4", "--port", str(port)])
        assert r.exit_code == 2 and "is in use" in r.output and "Traceback" not in r.output
    r = runner.invoke(app, ["serve", "--checkpoint", str(checkpoint), "--forecaster", str(forecaster)])
    assert r.exit_code == 2 and "--c-att" in r.output


def test_eval_remote_gives_the_in_process_eval(tiny_sa_run, tmp_path):
    checkpoint, _ = tiny_sa_run
    local = runner.invoke(app, ["eval", "--checkpoint", str(checkpoint), "--task", "lift", "--exec-horizon", "4",
                                "--episodes", "2", "--max-steps", "60", "--out", str(tmp_path / "local.jsonl")])
    assert local.exit_code == 0, local.output
    with running_server(ServeConfig(str(checkpoint), FixedSpec(4), task="lift", port=0)) as url:
        remote = runner.invoke(app, ["eval", "--remote", url, "--task", "lift", "--episodes", "2", "--max-steps", "60",
                                     "--out", str(tmp_path / "remote.jsonl")])
        assert remote.exit_code == 0, remote.output
        again = runner.invoke(app, ["eval", "--remote", url, "--task", "lift", "--episodes", "2", "--max-steps", "60",
                                    "--out", str(tmp_path / "remote.jsonl")])
        assert again.exit_code == 0 and again.output.splitlines()[-1] == remote.output.splitlines()[-1]
        wrong = runner.invoke(app, ["eval", "--remote", url, "--task", "can", "--out", str(tmp_path / "x.jsonl")])
        assert wrong.exit_code == 2 and "serves a lift policy, not can" in wrong.output
    rows = {name: [json.loads(line) for line in (tmp_path / f"{name}.jsonl").read_text().splitlines()]
            for name in ("local", "remote")}
    assert len(rows["remote"]) == 2
    for a, b in zip(rows["local"], rows["remote"]):
        assert (a["seed"], a["success"], a["length"], a["num_samplings"]) == \
            (b["seed"], b["success"], b["length"], b["num_samplings"])
    r = runner.invoke(app, ["eval", "--remote", "ws://127.0.0.1:9", "--task", "lift", "--out", str(tmp_path / "y.jsonl")])
    assert r.exit_code == 2 and "cannot connect" in r.output


def _abuse(url: str, rng: np.random.Generator, count: int, good: dict) -> tuple[int, int, int]:
    """Send ``count`` generated bad messages; returns (error replies, closes, mutants that stayed valid
    requests and got a chunk). Reconnects after a close."""
    errors = closes = survived = 0
    ws = connect(url, compression=None, proxy=None, max_size=None).__enter__()
    unpack(ws.recv(timeout=30))
    valid = pack({"type": "infer", "obs": good})
    for i in range(count):
        kind = i % 8
        if kind == 0:  # random bytes
            message = rng.bytes(int(rng.integers(0, 200)))
        elif kind == 1:  # a valid request cut short or with flipped bytes
            raw = bytearray(valid)
            if rng.random() < 0.5:
                raw = raw[:int(rng.integers(1, len(raw)))]
            else:
                for j in rng.integers(0, len(raw), 4):
                    raw[j] ^= 0xFF
            message = bytes(raw)
        elif kind == 2:  # a wrong shape
            key = str(rng.choice(sorted(good)))
            message = pack({"obs": {**good, key: np.zeros((2, int(rng.integers(20, 40))), np.float32)}})
        elif kind == 3:  # non-finite values
            message = pack({"obs": {k: np.full(v.shape, rng.choice([np.nan, np.inf, -np.inf]), np.float32)
                                    for k, v in good.items()}})
        elif kind == 4:  # wrong types where arrays, ints and maps belong
            message = pack(rng.choice([{"obs": [1, 2]}, {"obs": good, "seed": "x"}, {"obs": good, "id": {"a": 1}},
                                       {"obs": {k: "text" for k in good}}, {"type": 7, "obs": good}]))
        elif kind == 5:  # a dtype that must not be accepted
            message = msgpack_packb({"obs": {k: {"__ndarray__": True, "dtype": "|O", "shape": [1], "data": b"\0" * 8}
                                             for k in good}})
        elif kind == 6:  # over the size limit
            message = pack({"obs": {"object": np.zeros(1 << 15, np.float32)}})
        else:  # a text frame
            message = "{\"obs\": 1}"
        ws.send(message)
        try:
            reply = unpack(ws.recv(timeout=30))
            if kind == 1 and reply["type"] == "chunk":  # flipped bytes in the array data: still a request
                assert reply["chunk"].shape == (8, 7)
                survived += 1
                continue
            assert reply["type"] == "error", reply
            errors += 1
        except ConnectionClosed:
            closes += 1
            ws = connect(url, compression=None, proxy=None, max_size=None).__enter__()
            unpack(ws.recv(timeout=30))
    ws.close()
    return errors, closes, survived


def msgpack_packb(message):
    import msgpack

    return msgpack.packb(message, use_bin_type=True)


def test_a_thousand_bad_messages_from_four_connections_leave_a_good_episode_unchanged(server, tiny_sa_run, sa_rule):
    from concurrent.futures import ThreadPoolExecutor

    checkpoint, _ = tiny_sa_run
    env = make_env("lift")
    with PolicyClient(server) as client:
        good = _zeros(client.metadata)
        with ThreadPoolExecutor(4) as pool:
            abusers = [pool.submit(_abuse, server, np.random.default_rng(k), 250, good) for k in range(4)]
            remote = rollout(env, RemotePolicy(client), ServerHorizon(), 100002, max_steps=40)
            counts = [a.result(timeout=600) for a in abusers]
    local = rollout(env, load_policy(checkpoint), sa_rule.build(100002), 100002, max_steps=40)
    assert [c.exec_horizon for c in remote.chunks] == [c.exec_horizon for c in local.chunks]
    assert (remote.success, remote.length) == (local.success, local.length)
    assert sum(map(sum, counts)) == 1000 and all(c >= 31 for _, c, _ in counts)
    assert sum(v for _, _, v in counts) < 60  # at most the flipped-byte mutants
    with PolicyClient(server) as client:  # still up
        assert client.infer(good, seed=3)["chunk"].shape == (8, 7)


def test_eight_clients_at_once_each_get_their_own_seeded_chunks(server):
    from concurrent.futures import ThreadPoolExecutor

    def ask(seed: int) -> list[np.ndarray]:
        with PolicyClient(server) as client:
            return [client.infer(_zeros(client.metadata), seed=seed * 10 + i)["chunk"] for i in range(5)]

    with ThreadPoolExecutor(8) as pool:
        together = list(pool.map(ask, range(8)))
    alone = [ask(seed) for seed in range(8)]
    assert all(np.array_equal(a, b) for x, y in zip(together, alone) for a, b in zip(x, y))


def test_driving_a_simulated_robot_sends_the_in_process_actions_late_or_not(server, tiny_sa_run, sa_rule):
    from sahorizon.evaluation.rollout import episode_generator
    from sahorizon.execution import ChunkExecutor
    from sahorizon.serving.robot import SimRobot, drive

    checkpoint, _ = tiny_sa_run
    env = make_env("lift")
    local = ChunkExecutor(load_policy(checkpoint), sa_rule.build(100003), episode_generator(100003))
    obs, expected = env.reset(100003), []
    for _ in range(30):
        expected.append(local.act(obs))
        obs = env.step(expected[-1]).obs
    with PolicyClient(server) as client:
        for hz in (None, 5000.0):  # 0.2 ms ticks: every tick that waits for a reply is late
            robot = SimRobot(env, 100003)
            executor = ChunkExecutor(RemotePolicy(client), ServerHorizon(), episode_generator(100003))
            log = drive(robot, executor.act, 30, hz)
            assert log.steps == 30 and np.array_equal(np.array(log.actions), np.array(expected))
            if hz is not None:
                assert log.late_ticks >= len(executor.records) and log.worst_overrun_ms > 0


def test_a_client_that_does_not_read_its_replies_does_not_hold_up_another(server):
    with connect(server, compression=None, proxy=None) as slow:
        meta = unpack(slow.recv(timeout=30))
        request = pack({"type": "infer", "id": 0, "obs": _zeros(meta), "seed": 0})
        for _ in range(40):
            slow.send(request)
        with PolicyClient(server) as other:  # served while the slow client's replies wait unread
            assert other.infer(_zeros(meta), seed=1)["exec_horizon"] >= 1
        replies = [unpack(slow.recv(timeout=60)) for _ in range(40)]
    assert all(r["type"] == "chunk" and np.array_equal(r["chunk"], replies[0]["chunk"]) for r in replies)


def test_sahorizon_serve_runs_as_its_own_process_and_stops_on_sigterm(tiny_sa_run):
    import os
    import signal
    import subprocess
    import sys

    from sahorizon.serving.client import wait_for_server

    checkpoint, _ = tiny_sa_run
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-c", "from sahorizon.cli.main import main; main()", "serve",
                             "--checkpoint", str(checkpoint), "--exec-horizon", "4", "--task", "lift", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_server(f"ws://127.0.0.1:{port}", alive=lambda: proc.poll() is None)
        with PolicyClient(f"ws://127.0.0.1:{port}") as client:
            assert client.infer(_zeros(client.metadata), seed=0)["exec_horizon"] == 4
    finally:
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and f"on ws://127.0.0.1:{port}" in err and "stopped" in err, err


@pytest.mark.parametrize("steps", [1, 3])
def test_a_consistency_policy_is_served_unchanged(steps):
    """Issue H's CP through the server: the shipped Lift student's CP-1 / CP-3 chunk is the in-process one."""
    student = Path(__file__).resolve().parents[2] / "artifacts" / "lift_cp"
    cfg = ServeConfig(str(student), FixedSpec(16), task="lift", port=0, sampler="cp", num_inference_steps=steps)
    with running_server(cfg) as url, PolicyClient(url) as client:
        assert client.metadata["policy"] == "ConsistencyPolicy"
        obs = _zeros(client.metadata)
        reply = client.infer(obs, generator=torch.Generator().manual_seed(4).get_state().numpy())
    local = load_policy(student).predict_chunk({k: v[None] for k, v in obs.items()}, generator=torch.Generator().manual_seed(4),
                                               sampler="cp", num_inference_steps=steps)
    assert np.array_equal(reply["chunk"], local[0].numpy()) and reply["exec_horizon"] == 16


def test_the_inpaint_coherence_option_travels_and_select_is_refused(server, tiny_sa_run, sa_rule):
    from sahorizon.coherence import CoherenceConfig

    checkpoint, _ = tiny_sa_run
    env, tie = make_env("lift"), CoherenceConfig("inpaint", steps=2, until=0.5)
    with PolicyClient(server) as client:
        remote = rollout(env, RemotePolicy(client), ServerHorizon(), 100004, max_steps=30, coherence=tie)
        with pytest.raises(TypeError, match="one chunk per request"):
            rollout(env, RemotePolicy(client), ServerHorizon(), 100004, max_steps=30,
                    coherence=CoherenceConfig("select", samples=3))
    local = rollout(env, load_policy(checkpoint), sa_rule.build(100004), 100004, max_steps=30, coherence=tie)
    assert [c.exec_horizon for c in remote.chunks] == [c.exec_horizon for c in local.chunks]
    assert [c.jump for c in remote.chunks] == [c.jump for c in local.chunks] and len(remote.chunks) > 2


def test_serve_process_starts_a_server_for_the_block_and_ends_it(tiny_sa_run):
    from sahorizon.serving.client import serve_process

    checkpoint, _ = tiny_sa_run
    with serve_process("--checkpoint", str(checkpoint), "--exec-horizon", "2") as url, PolicyClient(url) as client:
        assert client.infer(_zeros(client.metadata), seed=0)["exec_horizon"] == 2
    with pytest.raises(OSError):
        urllib.request.urlopen(url.replace("ws://", "http://") + "/healthz", timeout=2)
