"""The evaluation riding along the training chunks (`eval_along`): the same returns as the separate
rollout, training untouched, one program fewer, and resumes through the record a chunk holds back."""

from __future__ import annotations

import dataclasses
import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from arc_jax import checkpoint
from arc_jax.loop import Trainer
from arc_jax.runs import prepare
from envs import driving1d
from experiments import run as run_cli
from experiments.run import compose

# driving1d: 50-step episodes; 5 envs x 10 steps per iteration, 6 iterations per chunk = 60 steps per
# env, so a chunk holds an episode; 900 env steps = 3 chunks (iterations 6, 12, 18).
TOY = ["env=driving1d", "algo=sac", "seeds=2", "num_envs=5", "train_every=50", "loops=2", "min_steps=100",
       "replay_size=2000", "hidden=[16,16]", "eval_episodes=3", "eval_every=300", "total_steps=900",
       "progress=false", "tensorboard=false"]


def _trainer(along: bool, *extra: str, start_noise: float = 0.0):
    """The CLI's trainer for TOY; start_noise > 0: the driving toy with random starts, so that the
    evaluation's starts depend on its key."""
    run = compose([*TOY, "run_dir=/tmp/unused", f"eval_along={str(along).lower()}", *extra])
    spec, demos, trainer, _ = prepare(run)
    if not start_noise:
        return trainer
    noisy = dataclasses.replace(spec, env=driving1d.Driving1D(start_noise=start_noise, terminate_at_goal=True))
    return Trainer(noisy, run.config, demos)


def _leaves_equal(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b),
                                                      strict=True))


def test_a_chunk_evaluates_its_first_state_as_the_separate_rollout_does():
    along, apart = _trainer(True, start_noise=0.5), _trainer(False, start_noise=0.5)
    assert along.parts.eval_rows == 3 and apart.parts.eval_rows == 0
    s_along, s_apart = along.init([0, 1]), apart.init([0, 1])
    key = jax.random.PRNGKey(4)
    for first, stop in along.schedule.chunks(0)[:2]:
        expected = apart.evaluate(s_apart, jax.random.fold_in(key, first))["returns"]
        # The starts matter: another key's episodes return otherwise.
        assert not np.allclose(apart.evaluate(s_apart, jax.random.fold_in(key, first + 1))["returns"], expected)
        s_along, m_along = along.chunk(s_along, first, stop, jax.random.fold_in(key, first))
        s_apart, m_apart = apart.chunk(s_apart, first, stop)
        np.testing.assert_allclose(np.asarray(m_along["eval_returns"]), expected, rtol=1e-6, atol=1e-6)
        # The training part is that of the run without it, to the bit.
        assert _leaves_equal(jax.device_get(s_along.agent), jax.device_get(s_apart.agent))
        assert _leaves_equal(jax.device_get(s_along.buffer), jax.device_get(s_apart.buffer))
        np.testing.assert_array_equal(m_along["critic_loss"], m_apart["critic_loss"])
    # The evaluation-only pass: the same returns as the rollout, the training state kept.
    at = along.schedule.chunks(0)[1][1]
    before = jax.device_get(s_along)
    s_after, evaluation = along.evaluate_along(s_along, at, jax.random.fold_in(key, at))
    expected = apart.evaluate(s_apart, jax.random.fold_in(key, at))["returns"]
    np.testing.assert_allclose(np.asarray(evaluation["returns"]), expected, rtol=1e-6, atol=1e-6)
    after = jax.device_get(s_after)
    for part in ("agent", "buffer", "episode_step", "episode_return", "rng", "env_steps", "iterations"):
        assert _leaves_equal(getattr(after, part), getattr(before, part)), part
    train_obs = lambda s: np.asarray(s.env_state.obs)[:, :5]  # the 5 training envs' rows
    np.testing.assert_array_equal(train_obs(after), train_obs(before))
    assert along.programs == 2 and along.trace_count == 1  # initialisation and the chunk, nothing else


def test_along_needs_a_chunk_that_holds_an_episode():
    assert _trainer(True, "eval_every=200").parts.eval_rows == 0  # 4 iterations x 10 steps < 50: apart
    assert _trainer(True, "algo=bc", "total_steps=40", "eval_every=20").parts.eval_rows == 0  # BC does not act


def _records(run_dir):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def _same(a, b, keys=("iteration", "env_steps", "gradient_steps")):
    ra, rb = _records(a), _records(b)
    assert [[r[k] for k in keys] for r in ra] == [[r[k] for k in keys] for r in rb]
    for key in ("eval_returns_per_seed", "critic_loss", "train_return"):
        np.testing.assert_allclose([r[key] for r in rb], [r[key] for r in ra], rtol=1e-5, atol=1e-5)
    res_a, res_b = (json.loads((d / "results.json").read_text()) for d in (a, b))
    np.testing.assert_allclose(res_b["eval_returns_per_seed"], res_a["eval_returns_per_seed"], rtol=1e-5, atol=1e-5)
    return res_a, res_b


@pytest.fixture(scope="module")
def along_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("along") / "run"
    assert run_cli.main([*TOY, "eval_along=true", "keep_policies=true", f"run_dir={run_dir}"]) == 0
    return run_dir


def test_a_run_along_logs_what_a_run_apart_logs(along_run, tmp_path):
    apart = tmp_path / "apart"
    assert run_cli.main([*TOY, "eval_along=false", "keep_policies=true", f"run_dir={apart}"]) == 0
    res_apart, res_along = _same(apart, along_run)
    assert [r["iteration"] for r in _records(along_run)] == [6, 12, 18]
    assert (res_along["evaluation"], res_along["compiled_programs"]) == ("along", 2)
    assert (res_apart["evaluation"], res_apart["compiled_programs"]) == ("apart", 3)
    assert res_along["completed"] and res_along["total_env_steps"] == 900


def test_records_hold_each_seeds_metrics(along_run):
    """`per_seed`: each metric of a record for every seed, whose mean is the record's own."""
    for r in _records(along_run):
        assert set(r["per_seed"]) >= {"train_return", "critic_loss", "entropy", "train_episodes"}
        for key, values in r["per_seed"].items():
            assert len(values) == 2, key
            np.testing.assert_allclose(np.mean(values), r[key], rtol=1e-6, atol=1e-6, err_msg=key)
    assert any(len(set(r["per_seed"]["critic_loss"])) == 2 for r in _records(along_run))  # the seeds differ


def test_resume_from_a_checkpoint_whose_record_waits_for_the_next_chunk(along_run, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(along_run, run_dir)
    assert checkpoint.all_steps(str(run_dir)) == [12, 18]
    meta = json.loads((run_dir / "checkpoints" / "meta-12.json").read_text())
    assert meta["pending"]["iteration"] == 12 and [r["iteration"] for r in meta["history"]] == [6]
    shutil.rmtree(run_dir / "checkpoints" / "18")  # the run as killed after the checkpoint at 12
    (run_dir / "checkpoints" / "meta-18.json").unlink()
    (run_dir / "results.json").unlink()
    assert run_cli.main([f"run_dir={run_dir}", "resume=true", "progress=false"]) == 0
    _same(along_run, run_dir)
    assert checkpoint.all_steps(str(run_dir)) == [12, 18]


@pytest.mark.parametrize("along", [True, False])
def test_kept_policies_are_the_evaluated_actors(along_run, tmp_path, along):
    """keep_policies: one policy file per evaluation and seed, holding the actor that evaluation ran
    (along: the actor a chunk started with, not the one it ended with), as a checkpoint of that
    iteration exports it."""
    from arc_jax.bridge.policy import read_policy_file
    from arc_jax.export import export_run

    run_dir = along_run
    if not along:
        run_dir = tmp_path / "apart"
        assert run_cli.main([*TOY, "eval_along=false", "keep_policies=true", f"run_dir={run_dir}"]) == 0
    names = sorted(p.name for p in (run_dir / "policies").iterdir())
    assert names == [f"step{s:09d}_seed{seed}.npz" for s in (300, 600, 900) for seed in (0, 1)]
    records = {r["env_steps"]: r for r in _records(run_dir)}
    layers = lambda path: [v for k, v in sorted(read_policy_file(str(path))[1].items())]
    for iteration in checkpoint.all_steps(str(run_dir)):  # 12 and 18
        steps = iteration * 50
        for index, seed in enumerate((0, 1)):
            kept = run_dir / "policies" / f"step{steps:09d}_seed{seed}.npz"
            meta = read_policy_file(str(kept))[0]
            assert (meta["step"], meta["iteration"], meta["seed"]) == (steps, iteration, seed)
            assert meta["eval_return"] == records[steps]["eval_returns_per_seed"][index]
            export_run(str(run_dir), str(tmp_path / "ckpt.npz"), seed_index=index, step=iteration)
            for a, b in zip(layers(kept), layers(tmp_path / "ckpt.npz"), strict=True):
                np.testing.assert_array_equal(a, b)
    # Training moved the actor between evaluations, so the files tell the points apart.
    first, last = (layers(run_dir / "policies" / f"step{s:09d}_seed0.npz") for s in (600, 900))
    assert not all(np.array_equal(a, b) for a, b in zip(first, last, strict=True))


def _narrow(state):
    """The state with every member's policy std at its floor (e^-20): sampled actions are the mean's."""
    actor = state.agent.actor_params
    head = {"kernel": jnp.zeros_like(actor["params"]["log_std"]["kernel"]),
            "bias": jnp.full_like(actor["params"]["log_std"]["bias"], -30.0)}
    actor = {**actor, "params": {**actor["params"], "log_std": head}}
    return state.replace(agent=state.agent.replace(actor_params=actor))


def test_the_sampled_policy_is_evaluated_from_the_same_starts_without_touching_the_rest():
    """eval_sampled: the sampled policy's episodes beside the deterministic ones, along and apart. The
    deterministic returns and the training are those of a run without it; a policy whose std is at its
    floor returns in sampled episodes what it returns deterministically (the same starts); a wide one
    returns otherwise."""
    along, plain = _trainer(True, "eval_sampled=true", start_noise=0.5), _trainer(True, start_noise=0.5)
    apart = _trainer(False, "eval_sampled=true", start_noise=0.5)
    assert along.parts.eval_rows == 6 and plain.parts.eval_rows == 3
    key = jax.random.PRNGKey(4)
    (first, stop), s_along, s_plain = along.schedule.chunks(0)[0], along.init([0, 1]), plain.init([0, 1])
    s_apart = apart.init([0, 1])
    expected = apart.evaluate(s_apart, jax.random.fold_in(key, first))
    s_along, m_along = along.chunk(s_along, first, stop, jax.random.fold_in(key, first))
    s_plain, m_plain = plain.chunk(s_plain, first, stop, jax.random.fold_in(key, first))
    got = along.split_evaluation(np.asarray(m_along["eval_returns"]))
    np.testing.assert_array_equal(got["returns"], np.asarray(m_plain["eval_returns"]))
    np.testing.assert_allclose(got["returns"], expected["returns"], rtol=1e-6, atol=1e-6)
    assert got["returns_sampled"].shape == expected["returns_sampled"].shape == (2, 3)
    assert not np.allclose(got["returns_sampled"], got["returns"], atol=1e-3)  # the initial std is wide
    assert not np.allclose(expected["returns_sampled"], expected["returns"], atol=1e-3)
    assert _leaves_equal(jax.device_get(s_along.agent), jax.device_get(s_plain.agent))
    assert _leaves_equal(jax.device_get(s_along.buffer), jax.device_get(s_plain.buffer))
    # Narrowed, sampled = deterministic, episode by episode: the same starts, the evaluated actor (the
    # chunk's first, while training moves the mean: narrowed from the start, the std stays at its floor).
    _, m_narrow = along.chunk(_narrow(along.init([0, 1])), first, stop, jax.random.fold_in(key, first))
    narrow = along.split_evaluation(np.asarray(m_narrow["eval_returns"]))
    np.testing.assert_allclose(narrow["returns_sampled"], narrow["returns"], atol=1e-4)
    at = stop
    _, narrow = along.evaluate_along(_narrow(s_along), at, jax.random.fold_in(key, at))
    np.testing.assert_allclose(np.asarray(narrow["returns_sampled"]), np.asarray(narrow["returns"]), atol=1e-4)
    narrow_apart = apart.evaluate(_narrow(s_apart), jax.random.fold_in(key, at))
    np.testing.assert_allclose(narrow_apart["returns_sampled"], narrow_apart["returns"], atol=1e-4)


def test_a_run_records_the_sampled_policys_evaluation(tmp_path):
    run_dir = tmp_path / "run"
    assert run_cli.main([*TOY, "eval_along=true", "eval_sampled=true", f"run_dir={run_dir}"]) == 0
    records, results = _records(run_dir), json.loads((run_dir / "results.json").read_text())
    assert [len(r["eval_sampled_returns_per_seed"]) for r in records] == [2, 2, 2]
    assert results["eval_sampled_returns_per_seed"] == records[-1]["eval_sampled_returns_per_seed"]
    assert results["eval_returns_per_seed"] == records[-1]["eval_returns_per_seed"]
