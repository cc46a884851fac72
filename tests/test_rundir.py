"""The run directory: resume and extend from the folder alone, damaged and missing checkpoints, a
kill during a checkpoint write, every setting's range check, and quiet imports."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from arc_jax import checkpoint
from arc_jax.config import CHECKS, ConfigError, TrainConfig
from experiments import run as run_cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# SAC on the driving toy: an evaluation every 200 env steps (and, today, one at the end of the
# warm-up, 100) and a checkpoint after each; iteration = env steps / 50.
TOY = ["env=driving1d", "algo=sac", "seeds=2", "num_envs=5", "train_every=50", "loops=2", "min_steps=100",
       "replay_size=2000", "hidden=[16,16]", "eval_episodes=2", "eval_every=200", "progress=false",
       "tensorboard=false"]
HALF, FULL = 400, 800


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _evaluations(run_dir) -> list[list[float]]:
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [json.loads(x)["eval_returns_per_seed"] for x in lines]


def _same_run(a, b) -> None:
    """Every evaluation of every seed, and the results, equal to 1e-5."""
    ev_a, ev_b = _evaluations(a), _evaluations(b)
    assert len(ev_a) == len(ev_b) >= FULL // 200  # an evaluation every eval_every env steps at least
    np.testing.assert_allclose(np.array(ev_b), np.array(ev_a), rtol=1e-5, atol=1e-5)
    res_a, res_b = (json.loads((d / "results.json").read_text()) for d in (a, b))
    np.testing.assert_allclose(res_b["eval_returns_per_seed"], res_a["eval_returns_per_seed"], rtol=1e-5, atol=1e-5)
    assert res_b["completed"] and res_b["total_env_steps"] == FULL and res_b["config_hash"] == res_a["config_hash"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """One uninterrupted run of FULL env steps: what every interrupted run must reproduce."""
    run_dir = tmp_path_factory.mktemp("full") / "run"
    assert run_cli.main([*TOY, f"total_steps={FULL}", f"run_dir={run_dir}"]) == 0
    assert checkpoint.all_steps(str(run_dir)) == [12, 16]  # the two newest are kept
    return run_dir


def test_resume_from_the_folder_alone_and_extend(uninterrupted, tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert run_cli.main([*TOY, f"total_steps={HALF}", f"run_dir={run_dir}"]) == 0
    capsys.readouterr()
    # Settings that differ from run.json are named with both values; an equal list is no difference.
    assert run_cli.main([f"run_dir={run_dir}", "resume=true", "alpha=0.5", "hidden=[16,16]", "seeds=3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot resume" in err[0], err
    assert "alpha (run.json: 0.2, given: 0.5)" in err[0] and "seeds (run.json: [0, 1], given: [0, 1, 2])" in err[0]
    assert "hidden" not in err[0]
    assert run_cli.main([f"run_dir={run_dir}", "resume=true", f"total_steps={HALF // 2}"]) == 2
    assert "total_steps (run.json: 400, given: 200)" in capsys.readouterr().err

    # The README's line: env, algo, seeds and every setting from run.json; the budget grows.
    assert run_cli.main([f"run_dir={run_dir}", "resume=true", f"total_steps={FULL}", "progress=false"]) == 0
    _same_run(uninterrupted, run_dir)
    info = json.loads((run_dir / "run.json").read_text())
    assert info["config"]["total_steps"] == FULL and info["algo"] == "sac" and info["seeds"] == [0, 1]
    # A finished run resumed as it is: evaluated once more, the same numbers.
    assert run_cli.main([f"run_dir={run_dir}", "resume=true", "progress=false"]) == 0
    _same_run(uninterrupted, run_dir)


def _data_file(step_dir) -> str:
    """The largest file of a checkpoint: the array data."""
    files = [os.path.join(r, n) for r, _, names in os.walk(step_dir) for n in names]
    return max(files, key=os.path.getsize)


def test_damaged_newest_checkpoint_falls_back_to_the_one_before(uninterrupted, tmp_path, capsys):
    run_dir = tmp_path / "run"
    shutil.copytree(uninterrupted, run_dir)
    bad = _data_file(run_dir / "checkpoints" / "16")
    with open(bad, "r+b") as f:
        f.truncate(os.path.getsize(bad) // 2)
    assert run_cli.main([f"run_dir={run_dir}", "resume=true", "progress=false"]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and bad in warnings[0] and "step 16" in warnings[0] and "using step 12" in warnings[0]
    _same_run(uninterrupted, run_dir)  # it went on from iteration 12 and wrote 16 again
    assert checkpoint.all_steps(str(run_dir)) == [12, 16]


def test_no_checkpoint_to_resume_is_one_line(uninterrupted, tmp_path, capsys):
    run_dir = tmp_path / "run"
    shutil.copytree(uninterrupted, run_dir)
    for step in (12, 16):  # every checkpoint damaged
        bad = _data_file(run_dir / "checkpoints" / str(step))
        with open(bad, "r+b") as f:
            f.truncate(1)
    assert run_cli.main([f"run_dir={run_dir}", "resume=true"]) == run_cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: cannot resume") and "restores" in err[0], err
    assert "step 16" in err[0] and "step 12" in err[0]

    shutil.rmtree(run_dir / "checkpoints")  # every checkpoint deleted
    assert run_cli.main([f"run_dir={run_dir}", "resume=true"]) == run_cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    logged = len(_evaluations(run_dir))
    assert len(err) == 1 and "no complete checkpoint" in err[0] and f"{logged} evaluation(s) logged" in err[0], err


# Run experiments.run with orbax's last step of a checkpoint write (the rename of its temporary
# folder) slowed down at the second checkpoint: the test kills the process there.
SLOW_WRITE = """
import os, sys, time
from orbax.checkpoint._src.path import atomicity
marker, writes, finalize = sys.argv[1], [], atomicity.AtomicRenameTemporaryPath.finalize
async def slow_finalize(self, *args, **kwargs):
    if self.get().name.split(".")[0].isdigit():  # a step folder (not an item inside it)
        writes.append(self.get().name)
        if len(writes) == 2:
            open(marker, "w").write(str(self.get()))
            time.sleep(600)
    return await finalize(self, *args, **kwargs)
atomicity.AtomicRenameTemporaryPath.finalize = slow_finalize
from experiments.run import main
sys.exit(main(sys.argv[2:]))
"""


def test_killed_during_a_checkpoint_write_resumes(uninterrupted, tmp_path):
    run_dir, marker = tmp_path / "run", tmp_path / "writing"
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_WRITE, str(marker), *TOY, f"total_steps={FULL}", f"run_dir={run_dir}"],
        cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and not marker.exists():
        time.sleep(0.1)
    assert proc.poll() is None, proc.stderr.read()[-2000:]
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    tmp_dir = marker.read_text()
    assert os.path.isdir(tmp_dir) and ".orbax-checkpoint-tmp" in tmp_dir  # killed half-way through the write
    assert len(checkpoint.all_steps(str(run_dir))) == 1  # the first; the second was being written

    out = subprocess.run([sys.executable, "-m", "experiments.run", f"run_dir={run_dir}", "resume=true",
                          "progress=false"], cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    _same_run(uninterrupted, run_dir)
    assert not os.path.exists(tmp_dir)


# -- every setting is checked before anything runs ---------------------------------------------------
def test_every_setting_has_a_range_check():
    """Each TrainConfig field has its row in CHECKS: its default passes, and the row's invalid value is
    refused with one line naming the setting, the value and the valid range. A field added without
    a row fails here."""
    names = [f.name for f in dataclasses.fields(TrainConfig)]
    assert set(CHECKS) == set(names), f"rows missing for {sorted(set(names) - set(CHECKS))}"
    for algo in ("sac", "arc_gail", "bc"):
        TrainConfig(algo=algo).validate()
    base = TrainConfig(algo="sac")
    for name in names:
        check = CHECKS[name]
        with pytest.raises(ConfigError) as e:
            base.replace(**{name: check.bad}).validate()
        message = str(e.value)
        assert "\n" not in message and f"'{name}' = {check.bad!r}" in message, message
        assert check.describe(base) in message, message
    # the bounds that depend on other settings
    with pytest.raises(ConfigError, match=r"'batch_size' = 300 .* 1 \.\. replay_size \(200\)"):
        base.replace(replay_size=200, min_steps=20, train_every=20, batch_size=300).validate()
    with pytest.raises(ConfigError, match="'train_every' = 7 .* multiple of num_envs"):
        base.replace(num_envs=2, train_every=7).validate()


def test_command_line_values():
    from experiments.args import parse_value

    assert parse_value("3e-4") == 3e-4 and parse_value("-1e-3") == -1e-3 and parse_value("1E4") == 1e4
    assert parse_value("[256,256]") == [256, 256] and parse_value("relu") == "relu" and parse_value("null") is None
    cfg = run_cli.compose(["env=driving1d", "algo=sac", "actor_lr=3e-4", "replay_size=2e4", "hidden=[8,8]"]).config
    assert (cfg.actor_lr, cfg.replay_size, cfg.hidden) == (3e-4, 20000, (8, 8))


@pytest.mark.parametrize("env", ["driving1d", "fetch_reach", "hopper"])
def test_every_algorithm_composes_to_valid_settings(env):
    from arc_jax.algorithms import ALGORITHMS

    for algo in ALGORITHMS:
        if algo == "sarc" and env != "driving1d":
            continue
        run_cli.compose([f"env={env}", f"algo={algo}"]).config.validate()


# -- quiet output --------------------------------------------------------------------------------------
def test_optional_warp_backend_is_not_reported_but_other_import_messages_are(tmp_path):
    code = "import envs.registry; print('imported')"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(), capture_output=True, text=True)
    assert out.returncode == 0 and "imported" in out.stdout, out.stderr[-2000:]
    assert "Failed to import" not in out.stdout + out.stderr
    # A Warp that is there but fails to import is a real problem: its message still shows.
    (tmp_path / "warp.py").write_text("raise ImportError('warp needs a newer driver')\n")
    env = _env()
    env["PYTHONPATH"] = env["PYTHONPATH"] + os.pathsep + str(tmp_path)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
    assert out.returncode == 0 and "Failed to import warp: warp needs a newer driver" in out.stdout, out.stdout
