"""One run over two CPU processes (jax.distributed, gloo) on localhost.

A two-process job writes each file once, ends within a bounded time when one of its processes is
killed, resumes from its checkpoint (orbax's multi-process save and restore) with two new processes,
and then gives the per-seed numbers of the same run in one process. With one process's shard of the
newest checkpoint damaged, a new job falls back to the checkpoint before it, in every process. The
run stops after the first training iteration: longer RL runs amplify round-off.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from experiments import run as run_cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# driving1d, SAC, 2 seeds: 2 warm-up iterations then 1 training iteration (150 env steps), in chunks of
# two iterations (eval_every=100): an evaluation and a checkpoint after the warm-up, one at the end.
RUN = ["env=driving1d", "algo=sac", "seeds=2", "num_envs=5", "train_every=50", "loops=2", "min_steps=100",
       "replay_size=2000", "total_steps=150", "eval_every=100", "hidden=[16,16]", "eval_episodes=2",
       "progress=false", "tensorboard=false"]
HEARTBEAT_S = 5


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    env["JAX_PLATFORMS"] = "cpu"
    return env


def _start(args: list[str], log) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "experiments.run", *args], cwd=ROOT, env=_env(),
                            stdout=log, stderr=subprocess.STDOUT)


def _job(args: list[str], tmp_path, name: str) -> list[subprocess.Popen]:
    """Start the two processes of one job; their output goes to tmp_path/<name>-<i>.log."""
    port = _free_port()
    procs = []
    for i in range(2):
        log = open(tmp_path / f"{name}-{i}.log", "w")
        procs.append(_start([*args, "distributed=true", f"coordinator=127.0.0.1:{port}", "num_processes=2",
                             f"process_id={i}", f"heartbeat_timeout_s={HEARTBEAT_S}"], log))
    return procs


def _wait(procs: list[subprocess.Popen], tmp_path, name: str, timeout: float = 400) -> None:
    try:
        codes = [p.wait(timeout=timeout) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    logs = [(tmp_path / f"{name}-{i}.log").read_text()[-3000:] for i in range(len(procs))]
    assert codes == [0] * len(procs), "\n---\n".join(logs)


def _records(run_dir) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def test_two_processes_match_one_kill_and_resume(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    _wait([_start([*RUN, f"run_dir={one}"], open(tmp_path / "one-0.log", "w"))], tmp_path, "one")

    # The job checkpoints after its warm-up evaluation (iteration 2); then one process is killed.
    procs = _job([*RUN, f"run_dir={two}"], tmp_path, "killed")
    try:
        deadline = time.time() + 400
        while not (two / "checkpoints" / "meta-2.json").exists():  # process 0's sidecar: the save is complete
            assert time.time() < deadline and all(p.poll() is None for p in procs), "the job did not checkpoint"
            time.sleep(0.05)
        procs[1].send_signal(signal.SIGKILL)
        killed_at = time.time()
        try:
            code = procs[0].wait(timeout=HEARTBEAT_S + 60)
        except subprocess.TimeoutExpired:
            code = None
        took = time.time() - killed_at
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    log = (tmp_path / "killed-0.log").read_text()
    assert code not in (0, None) and took < HEARTBEAT_S + 60, f"exit code {code} after {took:.0f} s\n{log[-3000:]}"
    assert ("another process of the distributed job stopped" in log
            or "JAX distributed service detected fatal errors" in log), log[-3000:]
    assert len(_records(two)) == 1  # written once, by process 0

    # A new two-process job restores the checkpoint (each process its shards) and finishes the run.
    _wait(_job([*RUN, f"run_dir={two}", "resume=true"], tmp_path, "resumed"), tmp_path, "resumed")
    a, b = json.loads((one / "results.json").read_text()), json.loads((two / "results.json").read_text())
    assert b["completed"] and b["seeds"] == a["seeds"] == [0, 1]
    assert b["device"].startswith("2x cpu") and a["device"].startswith("1x cpu")
    np.testing.assert_allclose(b["eval_returns_per_seed"], a["eval_returns_per_seed"], rtol=1e-5, atol=1e-4)
    assert abs(a["eval_returns_per_seed"][0] - a["eval_returns_per_seed"][1]) > 1e-3  # the seeds differ
    _same_records(one, two)

    # Process 0's sidecar covers every process's files; process 1's shard of the newest checkpoint
    # damaged, every process of a new job finds it, falls back to the one before and redoes iteration 3.
    meta = json.loads((two / "checkpoints" / "meta-3.json").read_text())
    theirs = [name for name in meta["files"] if "process_1" in name]
    assert any("ocdbt.process_1" in name for name in theirs), sorted(meta["files"])
    shard = max((two / "checkpoints" / "3" / name for name in theirs), key=lambda p: p.stat().st_size)
    with open(shard, "r+b") as f:
        f.truncate(shard.stat().st_size // 2)
    _wait(_job([f"run_dir={two}", "resume=true", "progress=false"], tmp_path, "damaged"), tmp_path, "damaged")
    for i in range(2):
        log = (tmp_path / f"damaged-{i}.log").read_text()
        assert "checkpoint step 3 does not restore" in log and "using step 2" in log and str(shard) in log, log[-3000:]
    c = json.loads((two / "results.json").read_text())
    np.testing.assert_allclose(c["eval_returns_per_seed"], a["eval_returns_per_seed"], rtol=1e-5, atol=1e-4)
    _same_records(one, two)


def _same_records(one, two) -> None:
    ra, rb = _records(one), _records(two)
    assert [r["iteration"] for r in rb] == [r["iteration"] for r in ra] == [2, 3]
    for x, y in zip(ra, rb, strict=True):
        for key in ("eval_returns_per_seed", "critic_loss", "actor_loss", "train_return"):
            if key in x:
                np.testing.assert_allclose(y[key], x[key], rtol=1e-5, atol=1e-5, err_msg=key)


@pytest.mark.parametrize("args, message", [
    (["distributed=maybe"], "'distributed' must be true or false"),
    (["coordinator=127.0.0.1:1234"], "without distributed=true"),
    (["distributed=true", "coordinator=localhost"], "HOST:PORT"),
    (["distributed=true", "num_processes=0"], "'num_processes' must be >= 1"),
    (["distributed=true", "coordinator=127.0.0.1:1234", "num_processes=2", "process_id=2"], "below num_processes"),
])
def test_bad_distributed_settings(args, message, capsys, monkeypatch):
    for var in ("SLURM_JOB_ID", "OMPI_MCA_orte_hnp_uri", "KUBERNETES_SERVICE_HOST", "TPU_WORKER_ID"):
        monkeypatch.delenv(var, raising=False)
    assert run_cli.main(["env=driving1d", "algo=sac", *args]) == 2
    assert message in capsys.readouterr().err
