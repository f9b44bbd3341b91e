"""Issue I: what the network costs. One run measures, on the same observation histories (Lift resets):

- in process: ``predict_chunk`` + the rule's ``decide`` per chunk (batch 1, one torch thread);
- one client: the round trip to ``sahorizon serve`` (started here as its own process on loopback),
  the overhead = round trip − the server's sampling and rule time (encoding, the socket, the event
  loop, the queue) and the transport = round trip − the server's whole time from arrival to decision;
- eight clients at once (threads of this process, one connection and one whole Lift episode each,
  test seeds 100000+): latency, throughput and successes, with sampling serialised on the server.

    .venv/bin/python benchmarks/serve_latency.py [--checkpoint artifacts/lift_policy] [--chunks 200]
        [--forecaster artifacts/lift_forecaster --c-att 300] [--out results/serve_latency]

Rows (one per chunk) go to OUT/rows.jsonl and the summary to OUT/summary.json, with the command.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np


def _histories(task: str, count: int, obs_horizon: int, keys: list[str]) -> list[dict[str, np.ndarray]]:
    from sahorizon.envs.disturbance import make_env

    env, out = make_env(task), []
    for seed in range(count):
        obs = env.reset(400000 + seed)
        out.append({k: np.stack([obs[k]] * obs_horizon).astype(np.float32) for k in keys})
    return out


def _row(mode: str, i: int, t: dict) -> dict:
    """One remote chunk's row from the server's timing plus the round trip (ms)."""
    return {"mode": mode, "i": i, "ms": t["round_trip_ms"], "sample_ms": t["sample_ms"], "rule_ms": t["rule_ms"],
            "queue_ms": t["queue_ms"], "overhead_ms": t["round_trip_ms"] - t["sample_ms"] - t["rule_ms"],
            "transport_ms": t["round_trip_ms"] - t["total_ms"]}


def _stats(values: list[float]) -> dict[str, float]:
    v = np.asarray(values)
    return {"median": round(float(np.median(v)), 3), "p95": round(float(np.percentile(v, 95)), 3),
            "mean": round(float(v.mean()), 3), "n": int(v.size)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="artifacts/lift_policy")
    ap.add_argument("--task", default="lift")
    ap.add_argument("--forecaster", default=None, help="serve SA with this forecaster (default: fixed T_a 16)")
    ap.add_argument("--c-att", type=float, default=None)
    ap.add_argument("--chunks", type=int, default=200, help="chunks per mode")
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--out", default="results/serve_latency")
    args = ap.parse_args()

    import torch

    from sahorizon.policies.checkpoint import load_policy
    from sahorizon.rules import FixedSpec, SASpec
    from sahorizon.serving.client import PolicyClient, serve_process

    torch.set_num_threads(1)
    rule = SASpec(args.forecaster, args.c_att) if args.forecaster else FixedSpec(16)
    policy = load_policy(args.checkpoint)
    decide = rule.build(0).decide
    histories = _histories(args.task, 20, policy.spec.obs_horizon, list(policy.spec.obs_keys))
    rows = []
    for i in range(args.chunks):  # in process
        h = histories[i % len(histories)]
        start = time.perf_counter()
        chunk = policy.predict_chunk({k: v[None] for k, v in h.items()}, generator=torch.Generator().manual_seed(i))
        decide(chunk[0].numpy().astype(np.float64), h)
        rows.append({"mode": "in_process", "i": i, "ms": (time.perf_counter() - start) * 1e3})

    rule_args = ["--forecaster", args.forecaster, "--c-att", repr(args.c_att)] if args.forecaster \
        else ["--exec-horizon", "16"]
    with serve_process("--checkpoint", args.checkpoint, "--task", args.task, *rule_args) as url:
        def ask(client: PolicyClient, mode: str, i: int) -> dict:
            reply = client.infer(histories[i % len(histories)], seed=i)
            return _row(mode, i, {**reply["timing"], "round_trip_ms": reply["round_trip_ms"]})

        with PolicyClient(url) as client:
            ask(client, "warm-up", 0)
            rows += [ask(client, "remote", i) for i in range(args.chunks)]

        def one_episode(c: int) -> list[dict]:  # a whole Lift episode per client, all at once
            from sahorizon.envs.disturbance import make_env
            from sahorizon.evaluation.rollout import rollout
            from sahorizon.serving.remote import RemotePolicy, ServerHorizon

            env = make_env(args.task)
            with PolicyClient(url) as client:
                result = rollout(env, RemotePolicy(client), ServerHorizon(), 100000 + c)
            env.close()
            return [{**_row(f"remote_x{args.clients}", c * 1000 + k, ch.info["server"]), "success": result.success}
                    for k, ch in enumerate(result.chunks)]

        start = time.perf_counter()
        with ThreadPoolExecutor(args.clients) as pool:
            for part in pool.map(one_episode, range(args.clients)):
                rows += part
        wall = time.perf_counter() - start

    summary: dict = {"command": " ".join(["benchmarks/serve_latency.py", *sys.argv[1:]]),
                     "checkpoint": args.checkpoint, "rule": rule.to_dict(), "machine": "2-core CPU, one torch thread"}
    for mode in ("in_process", "remote", f"remote_x{args.clients}"):
        mine = [r for r in rows if r["mode"] == mode]
        summary[mode] = {"ms": _stats([r["ms"] for r in mine])}
        if mode != "in_process":
            summary[mode]["overhead_ms"] = _stats([r["overhead_ms"] for r in mine])
            summary[mode]["queue_ms"] = _stats([r["queue_ms"] for r in mine])
            summary[mode]["transport_ms"] = _stats([r["transport_ms"] for r in mine])
    many = [r for r in rows if r["mode"] == f"remote_x{args.clients}"]
    summary[f"remote_x{args.clients}"]["chunks_per_second"] = round(len(many) / wall, 2)
    summary[f"remote_x{args.clients}"]["episodes"] = args.clients
    summary[f"remote_x{args.clients}"]["successes"] = len({r["i"] // 1000 for r in many if r["success"]})
    summary[f"remote_x{args.clients}"]["wall_s"] = round(wall, 1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
