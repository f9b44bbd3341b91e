"""Data-parallel training (issue L): two real CPU processes launched by torchrun, gloo on loopback."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from sahorizon.training.distributed import Ranks, local_batch, ranks, step_generator

SAHORIZON = shutil.which("sahorizon", path=str(Path(sys.executable).parent)) or "sahorizon"
TORCHRUN = shutil.which("torchrun", path=str(Path(sys.executable).parent)) or "torchrun"


def test_one_process_is_rank_0_of_1_and_changes_nothing(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    assert ranks() == Ranks(0, 1) and ranks().main and not ranks().parallel
    assert local_batch(7) == 7
    shared = torch.Generator().manual_seed(3)
    assert step_generator(shared) is shared  # the single-process draws stay what they were


def test_the_device_option(lift_demos, tmp_path):
    """``--device``: a one-line error where the device is not there; on a machine with a GPU a few
    steps on it, loadable on the CPU (there is none here, so this half runs only where there is)."""
    from sahorizon.policies import load_policy
    from sahorizon.training.distributed import use_device
    from sahorizon.training.policy import TrainConfig, train_policy

    tiny = dict(steps=3, batch_size=8, pred_horizon=8, down_dims=(16, 32), warmup_steps=1, threads=1)
    try:
        with pytest.raises(ValueError, match="choose cpu or cuda"):
            use_device("mps")
        if not torch.cuda.is_available():
            with pytest.raises(ValueError, match=r"--device cuda: torch sees no CUDA GPU"):
                train_policy(TrainConfig(data=str(lift_demos), out=str(tmp_path / "gpu"), device="cuda", **tiny))
        else:
            train_policy(TrainConfig(data=str(lift_demos), out=str(tmp_path / "gpu"), device="cuda", **tiny))
            policy = load_policy(tmp_path / "gpu" / "final")
            assert next(policy.parameters()).device.type == "cpu"
        assert use_device("cpu") == torch.device("cpu")
    finally:
        use_device("cpu")


def test_a_world_without_torchrun_names_the_launcher(monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")
    for key in ("RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(key, raising=False)
    with pytest.raises(RuntimeError, match="torchrun --nproc-per-node N --no-python sahorizon train"):
        ranks()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun(args: list[str], **kw) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [TORCHRUN, "--nnodes=1", "--nproc-per-node=2", "--master-addr=127.0.0.1", f"--master-port={_free_port()}",
           "--no-python", SAHORIZON, *args]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


def _weights(folder: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return load_file(folder / "model.safetensors")


@pytest.mark.slow
def test_two_processes_train_identical_replicas_write_once_and_resume_exactly(lift_demos, tmp_path):
    from sahorizon.policies import load_policy

    args = ["train", "policy", "--data", str(lift_demos), "--steps", "24", "--batch-size", "8", "--warmup-steps", "2",
            "--pred-horizon", "8", "--down-dims", "16,32", "--save-every", "2", "--eval-every", "0", "--threads", "1"]
    whole = _torchrun([*args, "--out", str(tmp_path / "whole")])
    out, _ = whole.communicate(timeout=300)
    assert whole.returncode == 0, out  # the replicas are checked identical at every save and at the end
    run = tmp_path / "whole"
    assert json.loads((run / "config.json").read_text())["batch_size"] == 8  # the global batch, 4 per process
    policy = load_policy(run / "final")  # written once, loadable in one process
    assert policy.spec.pred_horizon == 8

    # killed mid-run (SIGKILL to the launcher's group, no clean-up), then resumed by a new torchrun
    cut = _torchrun([*args, "--out", str(tmp_path / "cut")], start_new_session=True)
    state = tmp_path / "cut" / "state" / "state.json"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and cut.poll() is None:
        if state.exists() and json.loads(state.read_text()).get("step", 0) >= 6:
            break
        time.sleep(0.02)
    os.killpg(cut.pid, signal.SIGKILL)
    cut.wait()
    steps_at_kill = json.loads(state.read_text())["step"]
    assert steps_at_kill < 24, "the run ended before it could be killed; make it longer"
    resumed = _torchrun([*args, "--out", str(tmp_path / "cut"), "--resume"])
    out, _ = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, out
    a, b = _weights(run / "final"), _weights(tmp_path / "cut" / "final")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)  # bit for bit


def _diverge(rank: int, port: int, result: Path) -> None:
    import torch.distributed as dist

    from sahorizon.training.distributed import check_replicas

    os.environ.update(RANK=str(rank), WORLD_SIZE="2", MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    net = torch.nn.Linear(3, 2)
    torch.nn.init.zeros_(net.weight)
    torch.nn.init.zeros_(net.bias)
    check_replicas(net)  # identical: passes
    if rank == 1:
        with torch.no_grad():
            net.weight[0, 0] += 1e-6
    try:
        check_replicas(net)
        result.with_suffix(f".{rank}").write_text("passed")
    except RuntimeError as err:
        result.with_suffix(f".{rank}").write_text(str(err))
    dist.destroy_process_group()


def test_the_replica_check_finds_one_weight_that_differs(tmp_path):
    import torch.multiprocessing as tmp

    port = _free_port()
    tmp.start_processes(_diverge, args=(port, tmp_path / "result"), nprocs=2, start_method="spawn")
    for rank in (0, 1):
        assert "replicas diverged: 1 of 8 weights differ" in (tmp_path / f"result.{rank}").read_text()


@pytest.mark.slow
def test_cross_fitted_score_models_train_on_two_processes(lift_demos, tmp_path):
    from sahorizon.attention.labels import CrossFitScores

    run = _torchrun(["train", "scores", "--data", str(lift_demos), "--out", str(tmp_path / "scores"), "--folds", "2",
                     "--steps", "6", "--batch-size", "16", "--hidden", "16", "--depth", "1", "--threads", "1"])
    out, _ = run.communicate(timeout=300)
    assert run.returncode == 0, out
    assert out.count("labels read at sigma") == 2  # rank 0 reports, once per fold; rank 1 is quiet
    models = CrossFitScores.load(tmp_path / "scores")
    assert len(models.models) == 2
