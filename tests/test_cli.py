"""The command line: a tiny end-to-end run, kill and resume, bad input, NaN handling, suite and table."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from arc_jax.runs import read_metrics
from experiments import action_profile as action_profile_cli
from experiments import report
from experiments import run as run_cli
from experiments import suite as suite_cli
from experiments import table as table_cli
from experiments.analyses import reward_probe as reward_probe_cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Small networks and budgets: these tests check plumbing, not learning.
TINY = ["hidden=[16,16]", "disc_hidden=[16,16]", "eval_episodes=2", "progress=false", "tensorboard=false"]
TOY = ["env=driving1d", "num_envs=5", "train_every=50", "loops=2", "min_steps=100", "replay_size=2000", *TINY]
RESULT_KEYS = {
    "env", "algo", "seeds", "total_env_steps", "eval_return_mean", "eval_return_std", "eval_returns_per_seed",
    "expert_return_mean", "wall_clock_s", "env_steps_per_s", "device",
}


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(args: list[str], **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "experiments.run", *args], cwd=ROOT, env=_env(), capture_output=True, text=True,
        timeout=600, **kwargs,
    )


def test_fetch_reach_run_writes_every_file(tmp_path):
    run_dir = tmp_path / "reach"
    argv = ["env=fetch_reach", "algo=arc_gail", "seeds=2", "total_steps=200", "eval_every=100", "loops=2",
            "critic_steps=2", "expert_episodes=2", f"run_dir={run_dir}", *TINY]  # 2 of the file's 64 demos
    assert run_cli.main(argv) == 0
    for name in ("run.json", "metrics.jsonl", "curves.png", "actions.png", "results.json", "table.md"):
        assert (run_dir / name).is_file(), name
    assert any((run_dir / "checkpoints").iterdir())
    results = json.loads((run_dir / "results.json").read_text())
    assert RESULT_KEYS <= set(results)
    assert results["env"] == "fetch_reach" and results["algo"] == "arc_gail" and results["seeds"] == [0, 1]
    assert results["total_env_steps"] == 200
    assert len(results["eval_returns_per_seed"]) == 2
    assert results["eval_return_mean"] == pytest.approx(np.mean(results["eval_returns_per_seed"]), rel=1e-6)
    assert results["eval_return_std"] == pytest.approx(np.std(results["eval_returns_per_seed"]), rel=1e-5, abs=1e-9)
    assert results["expert_return_mean"] < 0  # the demos' return: -distance summed
    info = json.loads((run_dir / "run.json").read_text())
    with np.load(info["demo"]) as demo_file:  # the file the run imitated, its first expert_episodes
        used = demo_file["returns"][: info["config"]["expert_episodes"]]
    assert results["imitated_return_mean"] == pytest.approx(float(used.mean()), rel=1e-6)
    assert results["imitated_return_mean"] != pytest.approx(results["expert_return_mean"], rel=1e-6)
    lines = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [x["env_steps"] for x in lines] == [100, 200]
    assert info["config"]["critic_steps"] == 2 and info["config"]["actor_lr"] == 1e-4  # CLI over algo file

    # The action-magnitude analysis reads the same run back: 20-step profiles, the expert's front-loaded.
    out = tmp_path / "profile.json"
    assert action_profile_cli.main([str(run_dir), "--json", str(out), "--out", str(tmp_path / "p.png")]) == 0
    prof = json.loads(out.read_text())
    run = prof["runs"][0]
    assert len(run["profile"]) == 20 and len(prof["expert_profile"]) == 20 and run["seeds"] == 2
    assert all(0 <= x <= 1 for x in run["profile"]) and (tmp_path / "p.png").is_file()
    assert action_profile_cli.front_loading(np.asarray(prof["expert_profile"])) > 3  # saturated, then ~0

    # The reward probe reads it too: one row per seed, every figure finite.
    assert reward_probe_cli.main([str(run_dir), "batches=1"]) == 0
    rows = json.loads((run_dir / "reward_probe.json").read_text())
    assert [r["seed"] for r in rows] == [0, 1] and all(r["env_steps"] == 200 for r in rows)
    assert all(np.isfinite(v) for r in rows for v in r.values())
    assert all(0 <= r[f"clipped_{m}"] <= 1 for r in rows for m in ("alone", "mixed", "running"))
    assert all({"expert_running", "expert_states_policy_sampled", "expert_states_policy_deterministic"} <= set(r)
               for r in rows)
    for r in rows:  # the action landscape at the policy's states: the best of the draws tops their mean
        assert 0 <= r["uniform_above_deterministic"] <= 1
        assert r["own_states_uniform_best"] > r["own_states_uniform"]
    for r in rows:  # SARC's actor step split into its three terms: together they are the learner's loss
        assert r["actor_total_norm"] == pytest.approx(r["actor_loss_grad_norm"], rel=1e-4)
        assert sum(r[f"actor_{t}_share"] for t in reward_probe_cli.ACTOR_TERMS) == pytest.approx(1.0, abs=1e-4)
        assert all(r[f"actor_{t}_norm"] > 0 for t in reward_probe_cli.ACTOR_TERMS)
        assert -1 <= r["action_cos_reward_critic"] <= 1 and 0 <= r["objective_uniform_above_deterministic"] <= 1


def test_killed_run_resumes_to_the_same_numbers(tmp_path):
    args = ["algo=arc_gail", "seeds=2", "total_steps=1500", "eval_every=250", "critic_steps=2", *TOY]
    full = tmp_path / "full"
    assert _cli([*args, f"run_dir={full}"]).returncode == 0

    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "experiments.run", *args, f"run_dir={killed}"],
        cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        ckpt = killed / "checkpoints"
        if ckpt.is_dir() and any(n.startswith("meta-") for n in os.listdir(ckpt)):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed; give it a longer budget"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (killed / "results.json").exists()
    metas = sorted((killed / "checkpoints").glob("meta-*.json"), key=lambda p: int(p.stem[5:]))
    saved_history = json.loads(metas[-1].read_text())["history"]

    resumed = _cli([*args, f"run_dir={killed}", "resume=true"])
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    a = json.loads((full / "results.json").read_text())
    b = json.loads((killed / "results.json").read_text())
    assert b["eval_returns_per_seed"] == a["eval_returns_per_seed"]
    steps_a = [json.loads(x)["eval_returns_per_seed"] for x in (full / "metrics.jsonl").read_text().splitlines()]
    steps_b = [json.loads(x)["eval_returns_per_seed"] for x in (killed / "metrics.jsonl").read_text().splitlines()]
    assert steps_b == steps_a and len(steps_a) == 6  # every evaluation, none duplicated
    # It continued from the checkpoint rather than starting over: the evaluations made before the
    # kill keep the killed process's own wall-clock stamps.
    lines_b = [json.loads(x) for x in (killed / "metrics.jsonl").read_text().splitlines()]
    assert [x["wall_clock_s"] for x in lines_b[: len(saved_history)]] == [x["wall_clock_s"] for x in saved_history]


BAD_INPUTS = [
    (["env=mars"], "unknown env 'mars'", "driving1d"),
    (["algo=ppo"], "unknown algo 'ppo'", "arc_gail"),
    (["env=driving1d", "algo=gail", "learning_rate=3"], "unknown setting 'learning_rate'", "actor_lr"),
    (["env=driving1d", "algo=gail", "total_steps=lots"], "'total_steps' must be an integer", ""),
    (["env=driving1d", "algo=gail", "hidden=wide"], "'hidden' must be a list of integers", ""),
    (["env=fetch_reach", "algo=sarc"], "differentiable function of (obs, action)", "driving1d"),
    (["env=driving1d", "algo=gail", "demo=/nonexistent/demos.npz"], "demo file not found", "experiments.expert"),
    (["env=driving1d", "algo=gail", "train_every=7", "num_envs=2"], "multiple of num_envs", ""),
    (["env=driving1d", "algo=gail", "disc_bn=sometimes"], "batch-norm mode", "running"),
    # impossible settings that used to train (to a NaN, or without complaint): refused before compiling
    (["env=driving1d", "algo=sac", "batch_size=0"], "setting 'batch_size' = 0 is out of range", "1 .. replay_size"),
    (["env=driving1d", "algo=sac", "alpha=-1"], "setting 'alpha' = -1.0 is out of range", ">= 0"),
    (["env=driving1d", "algo=sac", "gamma=1.5"], "setting 'gamma' = 1.5 is out of range", "[0, 1)"),
    (["env=driving1d", "algo=sac", "resume=true"], "holds no run to resume", ""),
]


@pytest.mark.parametrize("argv,message,choice", BAD_INPUTS)
def test_bad_input_is_one_clear_line_and_writes_nothing(tmp_path, capsys, argv, message, choice):
    run_dir = tmp_path / "run"
    assert run_cli.main([*argv, f"run_dir={run_dir}"]) == run_cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert message in err[0] and choice in err[0]
    assert not run_dir.exists()


def test_bad_input_exit_code_from_the_shell(tmp_path):
    out = _cli(["env=mars", f"run_dir={tmp_path / 'r'}"])
    assert out.returncode == run_cli.EXIT_BAD_INPUT and "known envs" in out.stderr


def test_wrong_demo_shape_is_refused(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    from arc_jax.demos import save_demos

    save_demos(str(bad), obs=np.zeros((2, 5, 3)), actions=np.zeros((2, 5, 1)), next_obs=np.zeros((2, 5, 3)),
               dones=np.zeros((2, 5)), returns=np.zeros(2), env="driving1d", source="test")
    assert run_cli.main(["env=driving1d", "algo=gail", f"demo={bad}", f"run_dir={tmp_path / 'r'}"]) == 2
    err = capsys.readouterr().err
    assert "'obs' must have shape [2, 5, 1]" in err


def test_resume_with_another_config_is_refused(tmp_path, capsys):
    run_dir = tmp_path / "r"
    args = ["algo=sac", "seeds=1", "total_steps=200", "eval_every=100", *TOY, f"run_dir={run_dir}"]
    assert run_cli.main(args) == 0
    capsys.readouterr()
    assert run_cli.main([*args, "alpha=0.5", "resume=true"]) == run_cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    # the one difference, both values; the lists equal to run.json's (hidden=[16,16]) are none
    assert len(err) == 1 and "cannot resume" in err[0] and "in alpha (run.json: 0.2, given: 0.5);" in err[0], err
    assert run_cli.main(args) == run_cli.EXIT_BAD_INPUT  # an existing run is not overwritten
    assert run_cli.main(["env=driving1d", "algo=sac", "resume=true"]) == run_cli.EXIT_BAD_INPUT
    assert "resume=true needs run_dir" in capsys.readouterr().err


def test_expert_from_a_sac_runs_checkpoint(tmp_path, capsys):
    """`experiments.expert from_run=DIR step=N` scores every seed of checkpoint N, keeps the best, and
    writes its demos and policy; the policy acts as that checkpoint's actor, not the latest one's."""
    import jax

    from arc_jax import checkpoint
    from arc_jax.bridge import load_policy
    from arc_jax.demos import load_demos
    from arc_jax.runs import load_run
    from experiments import expert as expert_cli

    run_dir = tmp_path / "sac"
    assert run_cli.main(["algo=sac", "seeds=2", "total_steps=600", "eval_every=300", *TOY, f"run_dir={run_dir}"]) == 0
    steps = checkpoint.all_steps(str(run_dir))
    assert len(steps) == 2
    demo_out, policy_out = tmp_path / "demos.npz", tmp_path / "policy.npz"
    expert_cli.main([f"from_run={run_dir}", f"step={steps[0]}", "episodes=3", f"out={demo_out}",
                     f"policy_out={policy_out}"])
    printed = capsys.readouterr().out
    assert "driving1d expert: deterministic return" in printed

    policy = load_policy(str(policy_out))
    assert policy.meta["step"] == steps[0] and "per seed" in policy.meta["chosen_because"]
    demos = load_demos(str(demo_out), 1, 1, env="driving1d")
    assert demos.num_episodes == 3
    # Best first (the imitation runs take the first episode), each episode kept whole.
    assert np.all(np.diff(demos.returns) <= 0) and "best first" in demos.metadata["source"], demos.returns
    ends = demos.dones[np.arange(3), demos.lengths - 1]
    assert np.all((ends == 1) | (demos.lengths == demos.obs.shape[1])), (demos.lengths, ends)
    assert demos.metadata["expert_deterministic_return_mean"] == pytest.approx(policy.meta["deterministic_return_mean"])
    index = policy.meta["seed_index"]
    obs = demos.obs[:, 0]
    for step, same in ((steps[0], True), (steps[1], False)):
        loaded = load_run(str(run_dir), step)
        one = jax.tree_util.tree_map(lambda x: x[index], loaded.state)
        want = np.asarray(loaded.trainer.agent.act_deterministic(one.agent.actor_params,
                                                                 (obs - one.obs_mean) / one.obs_std))
        assert np.allclose(policy(obs), want, atol=1e-5) == same, step

    with pytest.raises(SystemExit, match=rf"no checkpoint 12345 in .*it holds \[{steps[0]}, {steps[1]}\]"):
        expert_cli.main([f"from_run={run_dir}", "step=12345"])
    with pytest.raises(SystemExit, match="takes step, episodes, out, policy_out"):
        expert_cli.main([f"from_run={run_dir}", "total_steps=5"])


def test_expert_trainer_settings_are_checked_before_anything_runs(tmp_path):
    from experiments import expert as expert_cli

    for argv, words in (
        (["env=ant", "trainer=ddpg"], "unknown trainer 'ddpg'; valid: sac, ppo"),
        (["env=fetch_reach", "trainer=ppo"], "trainer= is for the Mujoco tasks"),
        (["env=ant", "trainer=ppo", "learning_rat=0.1"], "unknown settings ['learning_rat']; valid: total_steps,"),
        (["env=ant", "trainer=ppo", "resume=true", f"run_dir={tmp_path / 'none'}"], "holds no saved networks"),
        (["env=ant", "trainer=ppo", "num_envs=100"], "batch_size x num_minibatches must be a multiple of num_envs"),
        (["env=ant", "trainer=ppo", "total_steps=1e6"], "total_steps must be an integer > 0, got 1000000.0"),
        (["env=ant", "trainer=ppo", "time_budget_s=soon"], "time_budget_s must be seconds > 0"),
    ):
        with pytest.raises(SystemExit, match=re.escape(words)):
            expert_cli.main(argv)
    assert not (tmp_path / "none").exists()


def test_nan_stops_the_run_naming_seed_and_step_and_keeps_the_checkpoint(tmp_path, capsys, monkeypatch):
    from arc_jax.config import TrainConfig

    run_dir = tmp_path / "nan"
    # A NaN reward scale poisons the first critic step (the warm-up chunk before it is finite). The
    # range checks refuse it, so they are switched off here: this tests what happens at run time.
    monkeypatch.setattr(TrainConfig, "validate", lambda self: None)
    args = ["algo=sac", "seeds=2", "total_steps=400", "eval_every=100", "reward_scale=.nan", *TOY,
            f"run_dir={run_dir}"]
    assert run_cli.main(args) == run_cli.EXIT_NOT_FINITE
    err = capsys.readouterr().err
    assert "NaN or inf" in err and "seed(s) [0, 1]" in err and "env step 200" in err
    from arc_jax import checkpoint

    assert checkpoint.latest_step(str(run_dir)) == 2  # the warm-up chunk's, still restorable
    assert not (run_dir / "results.json").exists()


def test_suite_trains_groups_side_by_side_with_the_numbers_they_have_in_turn(tmp_path, monkeypatch):
    """concurrent=true trains the groups at once, one thread each, with each group's own numbers."""
    import threading

    from arc_jax.loop import Trainer

    threads = {}  # the algorithms whose chunks ran in each thread
    method = Trainer._run_chunk

    def logged(self, *a, **k):
        threads.setdefault(threading.get_ident(), set()).add(self.cfg.algo)
        return method(self, *a, **k)

    monkeypatch.setattr(Trainer, "_run_chunk", logged)
    args = ["env=driving1d", "algos=[arc_gail,gail]", "seeds=2", "total_steps=200", "eval_every=100", *TOY[1:]]
    assert suite_cli.main([*args, f"out={tmp_path / 'turn'}"]) == 0
    assert list(threads.values()) == [{"arc_gail", "gail"}]  # in turn: one thread trains both
    threads.clear()
    assert suite_cli.main([*args, f"out={tmp_path / 'side'}", "concurrent=true"]) == 0
    assert sorted(map(sorted, threads.values())) == [["arc_gail"], ["gail"]]  # side by side: a thread each
    assert threading.get_ident() not in threads
    for algo in ("arc_gail", "gail"):
        turn, side = (read_metrics(str(tmp_path / way / algo)) for way in ("turn", "side"))
        np.testing.assert_allclose([r["eval_returns_per_seed"] for r in side],
                                   [r["eval_returns_per_seed"] for r in turn], rtol=1e-6)
        assert json.loads((tmp_path / "side" / algo / "results.json").read_text())["completed"]
    assert suite_cli.main([*args, f"out={tmp_path / 'bad'}", "concurrent=sometimes"]) == run_cli.EXIT_BAD_INPUT
    assert not (tmp_path / "bad").exists()


def test_suite_and_table(tmp_path, capsys, monkeypatch):
    from arc_jax.loop import Trainer

    events = []  # every group's programs are compiled (at once) before the first chunk trains

    def logged(name):
        method = getattr(Trainer, name)
        return lambda self, *a, **k: (events.append(name), method(self, *a, **k))[1]

    for name in ("compile", "_run_chunk"):
        monkeypatch.setattr(Trainer, name, logged(name))
    out = tmp_path / "suite"
    args = ["env=driving1d", "algos=[bc,gail,f_max_rkl]", "seeds=2", f"out={out}", "total_steps=200",
            "eval_every=100", *TOY[1:]]
    assert suite_cli.main(args) == 0
    assert '"gail+f_max_rkl"' in capsys.readouterr().out  # the pair ran as one program
    assert events[:2] == ["compile", "compile"] and events.count("compile") == 2
    for algo in ("bc", "gail", "f_max_rkl"):  # what was compiled ahead is what ran: nothing compiled again
        assert json.loads((out / algo / "results.json").read_text())["compiled_programs"] == 3, algo
    # ... with the numbers of f_max_rkl run alone (two training iterations: round-off stays small)
    alone = tmp_path / "alone"
    assert run_cli.main([*TOY, "algo=f_max_rkl", "seeds=2", "total_steps=200", "eval_every=100",
                         f"run_dir={alone}"]) == 0
    together = [r["eval_returns_per_seed"] for r in read_metrics(str(out / "f_max_rkl"))]
    np.testing.assert_allclose(together, [r["eval_returns_per_seed"] for r in read_metrics(str(alone))], rtol=1e-3)
    table = (out / "table.md").read_text()
    assert (out / "curves.png").stat().st_size > 0
    assert "| expert |" in table and "| gail |" in table and "| bc |" in table
    assert table.index("| gail |") < table.index("| bc |")  # the paper's row order
    capsys.readouterr()
    assert table_cli.main([str(out / "gail"), str(out / "bc")]) == 0
    assert "| gail |" in capsys.readouterr().out

    # GAIL's MLP discriminator has no batch norm: the probe's three reward modes must agree.
    assert reward_probe_cli.main([str(out / "gail"), "batches=1", f"out={tmp_path / 'probe.json'}"]) == 0
    row = json.loads((tmp_path / "probe.json").read_text())[0]
    for key in ("policy_", "clipped_", "grad_{}_per_sample", "grad_{}_batch_mean"):
        a, b, c = (row[key.format(m) if "{}" in key else key + m] for m in ("alone", "mixed", "running"))
        assert a == pytest.approx(b, rel=1e-4, abs=1e-5) and a == pytest.approx(c, rel=1e-4, abs=1e-5), key
    assert row["disc_expert"] == pytest.approx(row["expert_alone"], rel=1e-4, abs=1e-5)
    # SAC's actor follows its critic and entropy alone: no reward term, and the two are its whole loss.
    assert row["actor_reward_norm"] == 0 and "action_cos_reward_critic" not in row
    assert row["actor_total_norm"] == pytest.approx(row["actor_loss_grad_norm"], rel=1e-4)
    assert reward_probe_cli.main([str(out / "bc")]) == 2 and "no discriminator" in capsys.readouterr().err


def test_suite_refuses_run_dir(tmp_path, capsys):
    """run_dir= would send every algorithm's run into one folder; the suite names out= instead."""
    assert suite_cli.main(["env=driving1d", "algos=[bc,gail]", f"run_dir={tmp_path / 'x'}"]) == run_cli.EXIT_BAD_INPUT
    assert "out=DIR" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_table_pools_seeds_of_one_setting(tmp_path, capsys):
    """Seeds run later join the row of the same setting; another config is its own, named row."""
    def write(name, seeds, returns, config_hash, algo="gail"):
        d = tmp_path / name
        d.mkdir()
        (d / "results.json").write_text(json.dumps({
            "env": "fetch_push", "algo": algo, "seeds": seeds, "eval_returns_per_seed": returns,
            "eval_return_mean": float(np.mean(returns)), "eval_return_std": float(np.std(returns)),
            "total_env_steps": 25000, "config_hash": config_hash, "wall_clock_s": 10.0,
            "expert_return_mean": -1.21, "expert_return_std": 0.06}))
        return str(d)

    first, later = write("a", [0, 1], [-1.0, -3.0], "h1"), write("b", [2], [-2.0], "h1")
    other = write("c", [0], [-5.0], "h2")
    assert table_cli.main([first, later, other]) == 0
    rows = {line.split("|")[1].strip(): line for line in capsys.readouterr().out.splitlines() if "gail" in line}
    assert set(rows) == {"gail (h1)", "gail (h2)"}
    assert "-2.00 ± 0.82 | 1 | 3 |" in rows["gail (h1)"]  # mean and std over the three seeds, rank 1
    assert "-5.00 ± 0.00 | 2 | 1 |" in rows["gail (h2)"]
    assert table_cli.main([first, write("d", [1, 5], [-1.0, -1.0], "h1")]) == 2
    assert "seed(s) [1]" in capsys.readouterr().err


def _finished_hopper_run(d, algo, seeds, points, config_hash="h1") -> str:
    """A finished hopper run directory by hand: results.json (the last point's returns) and
    metrics.jsonl, one line per point of `points` ({x: returns per seed}); x is env steps, gradient
    steps for BC (which runs no env steps)."""
    d.mkdir()
    final = points[max(points)]
    (d / "results.json").write_text(json.dumps({
        "env": "hopper", "algo": algo, "seeds": seeds, "eval_returns_per_seed": final,
        "eval_return_mean": float(np.mean(final)), "eval_return_std": float(np.std(final)),
        "total_env_steps": 0 if algo == "bc" else 300, "config_hash": config_hash, "wall_clock_s": 1.0,
        "expert_return_mean": 3000.0, "expert_return_std": 10.0}))
    key = "gradient_steps" if algo == "bc" else "env_steps"
    (d / "metrics.jsonl").write_text("".join(
        json.dumps({key: x, "eval_returns_per_seed": r}) + "\n" for x, r in points.items()))
    return str(d)


def test_learning_curves_pool_seeds_at_shared_evaluations(tmp_path, capsys):
    """A row's curve holds all its seeds at the evaluations its runs share; BC is drawn against its
    gradient steps; --curves writes the plot."""
    def write(name, algo, seeds, points):
        return _finished_hopper_run(tmp_path / name, algo, seeds, points)

    first = write("a", "gail", [0, 1], {100: [1.0, 3.0], 200: [2.0, 4.0], 300: [5.0, 7.0]})
    later = write("b", "gail", [2], {100: [5.0], 300: [9.0]})  # evaluated less often
    arc = write("c", "arc_gail", [0], {100: [10.0], 300: [20.0]})
    bc = write("d", "bc", [0], {50: [30.0]})
    curves = report.learning_curves([report.load_results(d) for d in (first, later, arc, bc)])["hopper"]
    assert [c["label"] for c in curves] == ["arc_gail", "gail", "bc"]  # the paper's row order
    gail = curves[1]
    assert gail["x"] == [100, 300] and gail["seeds"] == 3
    assert gail["mean"] == pytest.approx([3.0, 7.0])
    assert gail["std"] == pytest.approx([np.std([1, 3, 5]), np.std([5, 7, 9])])
    assert curves[2]["x_key"] == "gradient_steps" and curves[2]["x"] == [50]
    png = tmp_path / "curves.png"
    assert table_cli.main([first, later, arc, bc, "--curves", str(png)]) == 0
    assert png.stat().st_size > 0 and str(png) in capsys.readouterr().out
    (tmp_path / "c" / "metrics.jsonl").unlink()
    assert table_cli.main([first, arc, "--curves", str(png)]) == 2
    assert "metrics.jsonl" in capsys.readouterr().err
    assert table_cli.main([first, "--curves"]) == 2 and "--curves needs a file name" in capsys.readouterr().err


def test_table_last_k_averages_each_seeds_last_evaluations(tmp_path, capsys):
    """--last K: each seed's mean over the last K evaluations its row's runs share, then mean ± std
    over seeds; bad K is refused with the reason."""
    def write(name, seeds, points):
        return _finished_hopper_run(tmp_path / name, "gail", seeds, points)

    first = write("a", [0, 1], {100: [0.0, 0.0], 200: [2.0, 4.0], 300: [6.0, 8.0]})
    later = write("b", [2], {100: [1.0], 200: [10.0], 300: [20.0]})
    assert table_cli.main([first, later, "--last", "2"]) == 0
    out = capsys.readouterr().out
    assert "| method | hopper | rank | last 2 evaluations | seeds | env steps |" in out
    per_seed = [4.0, 6.0, 15.0]  # (2+6)/2, (4+8)/2, (10+20)/2
    row = next(line for line in out.splitlines() if line.startswith("| gail |"))
    assert f"| {np.mean(per_seed):.2f} ± {np.std(per_seed):.2f} | 3 | 300 |" in row
    assert row.startswith(f"| gail | {np.mean([6, 8, 20]):.2f} ± {np.std([6, 8, 20]):.2f} | 1 |")  # final unchanged
    assert out.splitlines()[2].count("|") == 7  # the expert row has the extra cell too
    assert table_cli.main([first, later, "--last", "4"]) == 2
    assert "share 3 evaluations; give at most 3" in capsys.readouterr().err
    for bad in ("0", "two"):
        assert table_cli.main([first, "--last", bad]) == 2
        assert "--last needs" in capsys.readouterr().err
    assert table_cli.main([first, "--help"]) == 2  # an unknown option names the valid ones, read no run
    valid = "valid: --out FILE, --curves FILE.png, --last K"
    assert capsys.readouterr().err.strip() == f"error: unknown option --help; {valid}"


SPEC_TOTAL_STEPS = {"hopper": 1_000_000, "ant": 3_000_000, "halfcheetah": 3_000_000, "walker2d": 5_000_000,
                    "fetch_reach": 25_000, "fetch_push": 25_000}
SPEC_FAMILY = {  # SPEC section 4: lr, alpha, reward scale, critic steps per actor step
    "arc": (1e-4, 1.0, 1.0, 10), "naive": (1e-4, 1.0, 1.0, 10), "standard": (1e-3, 0.2, 0.2, 1),
}
PAPER_ALGOS = {"arc_f_max_rkl": "arc", "arc_gail": "arc", "naive_diff_f_max_rkl": "naive",
               "naive_diff_gail": "naive", "f_max_rkl": "standard", "gail": "standard"}


@pytest.mark.parametrize("env", sorted(SPEC_TOTAL_STEPS))
def test_default_configs_are_the_specs_settings(env):
    """Every paper task x AIL algorithm composes, with no overrides, to the SPEC's section 4 table."""
    mujoco = not env.startswith("fetch")
    for algo, family in PAPER_ALGOS.items():
        cfg = run_cli.compose([f"env={env}", f"algo={algo}"]).config
        lr, alpha, scale, critic_steps = SPEC_FAMILY[family]
        if env == "halfcheetah":
            alpha = 0.05
        assert (cfg.actor_lr, cfg.critic_lr, cfg.alpha, cfg.reward_scale, cfg.critic_steps) == (
            lr, lr, alpha, scale, critic_steps), (env, algo)
        assert (cfg.train_every, cfg.loops, cfg.min_steps, cfg.replay_size) == (
            (1000, 100, 5000, 200_000) if mujoco else (20, 10, 100, 10_000)), (env, algo)
        assert cfg.train_every % cfg.num_envs == 0 and cfg.min_steps % cfg.num_envs == 0
        assert cfg.total_steps == SPEC_TOTAL_STEPS[env] and cfg.expert_episodes == (1 if mujoco else 64)
        assert (cfg.batch_size, cfg.gamma, cfg.polyak, cfg.learn_alpha) == (256, 0.99, 0.995, False)
        assert cfg.normalise_obs == mujoco, (env, algo)  # the expert normaliser is for the Mujoco tasks
        # The ResNet discriminator: on the Mujoco tasks the reference's one residual block of 128 with its
        # slope 0.01, without its batch norm (ours, measured: the env files' comment); on Fetch today's two
        # blocks, slope 0.2, running statistics, as the Fetch tables ran (docs/RESULTS.md).
        if family == "standard":
            assert (cfg.disc_hidden, cfg.disc_bn) == ((128, 128), "running"), (env, algo)
        else:
            expected = ((128,), 1, "none", 0.01) if mujoco else ((128, 128), None, "running", 0.2)
            assert (cfg.disc_hidden, cfg.disc_blocks, cfg.disc_bn, cfg.disc_leaky_slope) == expected, (env, algo)
        # The reference's penalty on the clipped logit everywhere (on Fetch ours was level, not better), and its
        # policy warm-up on Mujoco and for Fetch's standard rows; ours, random, for Fetch's ARC and Naive-Diff rows.
        assert cfg.gp_logit == "clipped", (env, algo)
        assert cfg.random_warmup == (not mujoco and family != "standard"), (env, algo)
        if mujoco:
            assert cfg.episode_length == 1000
    bc = run_cli.compose([f"env={env}", "algo=bc"]).config
    # BC: the reference's on Mujoco (in-order batches of a sampled action, raw observations, 100 passes of
    # 3 batches over the one demo), ours on Fetch.
    expected = ("reference", False, 300, 1, 256, 1e-3) if mujoco else ("mean", False, 10_000, 64, 256, 1e-3)
    assert (bc.bc_style, bc.normalise_obs, bc.total_steps, bc.expert_episodes, bc.bc_batch_size, bc.actor_lr) == (
        expected), env


def test_suite_time_budget_spans_calls(tmp_path, capsys, monkeypatch):
    """time_budget_s= is the whole suite's: the group training stops at its first evaluation past it,
    the next group is not started, and the same command again finishes both without redoing any."""
    import types

    from arc_jax import runs
    from arc_jax.loop import Trainer

    now = [0.0]  # runs.py's clock: each chunk takes 100 s, nothing else takes any time
    monkeypatch.setattr(runs, "time", types.SimpleNamespace(time=lambda: now[0]))
    chunk = Trainer._run_chunk

    def timed_chunk(self, *a, **k):
        now[0] += 100.0
        return chunk(self, *a, **k)

    monkeypatch.setattr(Trainer, "_run_chunk", timed_chunk)
    out = tmp_path / "suite"
    args = ["env=driving1d", "algos=[gail,bc]", "seeds=1", f"out={out}", "total_steps=300", "eval_every=100",
            *TOY[1:]]
    assert suite_cli.main([*args, "time_budget_s=150"]) == 0
    err = capsys.readouterr().err
    assert "bc not started" in err and "unfinished (time budget): gail, bc" in err
    first = json.loads((out / "gail" / "results.json").read_text())
    assert not first["completed"] and first["total_env_steps"] == 200  # stopped at the evaluation past 150 s
    assert not (out / "bc" / "results.json").exists()
    assert suite_cli.main(args) == 0
    assert "unfinished" not in capsys.readouterr().err
    for algo, x in (("gail", "env_steps"), ("bc", "iteration")):  # BC's points are gradient steps
        assert json.loads((out / algo / "results.json").read_text())["completed"], algo
        assert [r[x] for r in read_metrics(str(out / algo))] == [100, 200, 300], algo


def test_suite_extends_finished_runs_when_total_steps_grows(tmp_path, capsys):
    """A finished table asked again for more total_steps goes on from each run's last checkpoint (its
    evaluations continue, none redone), as an uninterrupted run of the larger budget would; asked for
    the same budget again, nothing trains."""
    out = tmp_path / "suite"
    args = ["env=driving1d", "algos=[gail,f_max_rkl]", "seeds=1", f"out={out}", "eval_every=100", *TOY[1:]]
    assert suite_cli.main([*args, "total_steps=200"]) == 0
    assert suite_cli.main([*args, "total_steps=300"]) == 0
    whole = tmp_path / "whole"
    assert suite_cli.main([*args[:3], f"out={whole}", *args[4:], "total_steps=300"]) == 0
    for algo in ("gail", "f_max_rkl"):
        results = json.loads((out / algo / "results.json").read_text())
        assert results["completed"] and results["total_env_steps"] == 300, algo
        extended, uninterrupted = read_metrics(str(out / algo)), read_metrics(str(whole / algo))
        assert [r["env_steps"] for r in extended] == [100, 200, 300], algo
        np.testing.assert_allclose([r["eval_returns_per_seed"] for r in extended],
                                   [r["eval_returns_per_seed"] for r in uninterrupted], rtol=1e-4)
    capsys.readouterr()
    assert suite_cli.main([*args, "total_steps=300"]) == 0
    assert "wall clock per algorithm (s): {}" in capsys.readouterr().out
