"""The Mujoco tasks' MJX physics: `physics=brax` is Brax's own, the env files' defaults are what a run
steps with and records, the fast default leaves a shipped expert's trajectory as it is, and the ant's
torso touching the floor keeps a fold from ending its episode.

One compile per physics setting (a single hopper env, 100 steps; a single ant env, 30 steps); the rest
builds envs without compiling anything.
"""

from __future__ import annotations

import json
import os

import brax.envs
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from arc_jax.export import jax_policy
from arc_jax.runs import build_trainer, prepare
from benchmarks.physics import EXPERT_DIR
from envs.brax_tasks import brax_physics, physics_of
from envs.registry import BRAX_TASKS, make_env
from experiments import run as run_cli
from experiments.replay_mujoco import env_physics

STEPS = 100
ANT_FEET = ["fourth_foot_geom", "left_foot_geom", "right_foot_geom", "third_foot_geom"]


def resolved(name: str, physics: dict | None) -> dict:
    """What an env of task `name` steps with under `physics`: Brax's own, with `physics` on top."""
    return {**brax_physics(name), **(physics or {})}


@pytest.mark.parametrize("name", BRAX_TASKS)
def test_brax_physics_is_braxs_own(name: str):
    """No physics (what physics=brax resolves to) leaves Brax's system untouched; the env file's
    options are the ones the env then steps with."""
    own = brax.envs.get_environment(name, backend="mjx").sys
    for physics in (None, brax_physics(name)):  # Brax's own, given explicitly: nothing is replaced
        sys = make_env(name, physics=physics).env.unwrapped.sys
        assert (sys.opt.solver, sys.opt.iterations, sys.opt.ls_iterations, sys.opt.disableflags) == (
            own.opt.solver, own.opt.iterations, own.opt.ls_iterations, own.opt.disableflags)
        np.testing.assert_array_equal(sys.geom_contype, own.geom_contype)
        np.testing.assert_array_equal(sys.mj_model.geom_contype, own.mj_model.geom_contype)
    default = env_physics(name)
    assert physics_of(make_env(name, physics=default).env) == resolved(name, default)
    assert run_cli.compose([f"env={name}"]).physics == default
    assert run_cli.compose([f"env={name}", "physics=brax"]).physics == "brax"  # make_env gets None


def test_brax_defaults_are_the_measured_ones():
    """Brax 0.14.2's options, as benchmarks/physics.py measured against (its ant sets its own), and the
    geoms its xmls let touch the floor."""
    assert brax_physics("ant") == {"solver": "newton", "iterations": 1, "ls_iterations": 4, "floor_geoms": ANT_FEET}
    floors = {"hopper": ["foot_geom"], "walker2d": ["foot_geom", "foot_left_geom", "torso_geom"],
              "halfcheetah": ["bfoot", "bthigh", "ffoot", "fthigh", "head"]}
    for name, floor in floors.items():
        assert brax_physics(name) == {"solver": "newton", "iterations": 4, "ls_iterations": 50, "floor_geoms": floor}


def test_run_json_names_its_physics(tmp_path):
    def info(*argv):
        got = prepare(run_cli.compose(["algo=sac", f"run_dir={tmp_path / 'r'}", *argv]))[3]
        return got["physics"], got["physics_options"]

    assert info("env=hopper") == (env_physics("hopper"), resolved("hopper", env_physics("hopper")))
    assert info("env=ant")[1]["floor_geoms"] == sorted([*ANT_FEET, "torso_geom"])
    assert info("env=hopper", "physics=brax") == ("brax", brax_physics("hopper"))
    assert info("env=hopper", "env.physics.ls_iterations=8")[1]["ls_iterations"] == 8
    assert info("env=driving1d") == (None, None)


@pytest.mark.parametrize("argv,message", [
    (["env=hopper", "physics=fast"], "unknown physics 'fast'; valid: env"),
    (["env=hopper", "env.physics.solver=pgs"], "unknown MJX solver 'pgs'; valid solvers: newton, cg"),
    (["env=hopper", "env.physics.iterations=0"], "physics iterations must be a positive integer"),
    (["env=ant", "env.physics.floor_geoms=[torso_geom,tail]"], "unknown geom 'tail' in physics floor_geoms; "
     "this model's body geoms: torso_geom, aux_1_geom"),
    (["env=ant", "env.physics.floor_geoms=torso_geom"], "physics floor_geoms must be a list of geom names"),
])
def test_bad_physics_is_one_clear_line(tmp_path, capsys, argv, message):
    run_dir = tmp_path / "run"
    assert run_cli.main(["algo=sac", *argv, f"run_dir={run_dir}"]) == run_cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not run_dir.exists()


def test_resume_keeps_the_runs_physics(tmp_path):
    """A run keeps the physics it started with; a run.json from before the setting is Brax's."""
    info = prepare(run_cli.compose(["env=hopper", "algo=sac", f"run_dir={tmp_path}"]))[3]
    old = {k: v for k, v in info.items() if k not in ("physics", "physics_options")}
    (tmp_path / "run.json").write_text(json.dumps(old))
    assert run_cli.compose([f"run_dir={tmp_path}", "resume=true"]).physics == "brax"
    with pytest.raises(run_cli.UsageError, match="physics"):  # given, it must agree with the run's
        run_cli.compose([f"run_dir={tmp_path}", "resume=true", "physics=env"])
    (tmp_path / "run.json").write_text(json.dumps(info))
    assert run_cli.compose([f"run_dir={tmp_path}", "resume=true"]).physics == env_physics("hopper")
    assert physics_of(build_trainer(old)[0].env) == brax_physics("hopper")
    assert physics_of(build_trainer(info)[0].env) == resolved("hopper", env_physics("hopper"))


def _expert_trajectory(physics: dict | None) -> np.ndarray:
    """The shipped hopper expert's observations [STEPS, 11] from one fixed start."""
    env = make_env("hopper", physics=physics).env
    policy, _ = jax_policy(os.path.join(EXPERT_DIR, "hopper.npz"))

    def run(key):
        def step(state, _):
            return env.step(state, policy(state.obs)), (state.obs, state.done)

        return jax.lax.scan(step, env.reset(key), None, length=STEPS)[1]

    obs, done = jax.device_get(jax.jit(run)(jax.random.PRNGKey(3)))
    assert not done.any()  # the expert stands through the compared steps
    return obs


def test_default_physics_keeps_the_experts_trajectory():
    """Under the env file's solver options (line search capped) the shipped hopper expert follows
    Brax's own physics' trajectory to round-off (measured: benchmarks/physics.py)."""
    fast, own = _expert_trajectory(env_physics("hopper")), _expert_trajectory(None)
    assert np.abs(own).max() > 1.0  # it moves
    np.testing.assert_allclose(fast, own, rtol=0, atol=1e-4)
    assert jnp.isfinite(fast).all()


def _fold_heights(physics: dict | None) -> tuple[np.ndarray, np.ndarray]:
    """The ant's torso height and done over 30 steps of fall_probe's folding open-loop action from its
    start, a_j(t) = 0.3 sin(t + 1.3 j) (under Brax's floor it ends at step 24)."""
    from experiments.fall_probe import open_loop

    env = make_env("ant", physics=physics).env
    return jax.device_get(jax.jit(lambda: open_loop(env, 0.3, 30))())


def test_the_ants_torso_on_the_floor_survives_a_fold():
    """Brax's ant touches the floor with its feet only: folded, its torso sinks below the healthy
    height 0.2 and the episode ends. The env file's floor holds the torso too (as Gym's Ant-v2 holds
    every geom): it comes to rest on the floor at its radius, 0.25, and the episode goes on."""
    assert env_physics("ant")["floor_geoms"] == sorted([*ANT_FEET, "torso_geom"])
    z_brax, done_brax = _fold_heights(None)
    z_env, done_env = _fold_heights(env_physics("ant"))
    assert done_brax.any() and z_brax[np.argmax(done_brax > 0)] < 0.2
    assert not done_env.any()
    assert 0.23 < z_env.min() < 0.27


def test_fall_probe_counts_how_episodes_end():
    """experiments.fall_probe's policy mode: each ended episode counted by its torso height against the
    task's healthy range; a missing policy file is one line before anything is built."""
    from experiments import fall_probe

    ended_at = np.array([-1, 5, 9, 30, -1, 12])
    z_end = np.array([0.0, 0.05, 1.07, 0.6, 0.0, 1.0])
    assert fall_probe.end_causes(ended_at, z_end, (0.2, 1.0)) == {
        "not_ended": 2, "below_healthy_z": 1, "above_healthy_z": 1, "other": 2}
    assert fall_probe.end_causes(ended_at, z_end, None) == {
        "not_ended": 2, "below_healthy_z": 0, "above_healthy_z": 0, "other": 4}
    with pytest.raises(SystemExit, match="policy= must be an exported policy file"):
        fall_probe.main(["env=ant", "policy=/nonexistent/policy.npz"])


def test_uniform_random_actions_leave_the_ant_by_a_jump():
    """fall_probe's `policy=random`: uniform actions end the ant's episodes on the env file's floor by
    throwing the torso above the healthy height 1.0 (18 of 20 within 1000 steps, docs/RESULTS.md);
    8 episodes of 60 steps see some of it, and none sinks below 0.2 (zero actions: none ends)."""
    from experiments import fall_probe

    got = fall_probe.policy_ends("ant", env_physics("ant"), fall_probe.RANDOM, episodes=8, steps=60)
    ends = got["ends"]
    assert sum(ends.values()) == 8 and ends["below_healthy_z"] == 0 and ends["above_healthy_z"] >= 1
    assert len(set(got["returns"])) == 8
    assert len(got["torso_up_min"]) == 8 and all(-1.0 <= u <= 1.0 for u in got["torso_up_min"])
    assert got["turned_over"] == sum(u < 0 for u in got["torso_up_min"])
    assert min(got["torso_up_min"]) < 0.999  # the jumps tilt the torso
    # Uniform actions: each dimension's mean near 0, its spread near that of U(-1, 1), 1/sqrt(3).
    assert len(got["travelled"]) == 8 and len(got["action_mean"]) == len(got["action_std"]) == 8
    assert max(abs(m) for m in got["action_mean"]) < 0.3
    assert all(0.4 < s < 0.75 for s in got["action_std"])


def test_up_z_reads_a_torso_turned_over():
    """fall_probe.up_z: upright 1, on its side 0, upside down -1, whatever the heading."""
    from experiments import fall_probe

    half = np.sqrt(0.5)
    quats = jnp.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [half, 0, half, 0], [half, 0, 0, half], [0, 0, 1.0, 0]])
    np.testing.assert_allclose(fall_probe.up_z(quats), [1.0, -1.0, 0.0, 1.0, -1.0], atol=1e-6)
