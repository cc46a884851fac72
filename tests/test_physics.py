"""The Mujoco tasks' MJX solver options: `physics=brax` is Brax's own, the env files' defaults are
what a run steps with and records, and the fast default leaves a shipped expert's trajectory as it is.

One compile per physics setting (a single hopper env, 100 steps); the rest builds envs without
compiling anything.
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
from benchmarks.physics import EXPERT_DIR, env_file_physics
from envs.brax_tasks import brax_physics, physics_of
from envs.registry import BRAX_TASKS, make_env
from experiments import run as run_cli

STEPS = 100


@pytest.mark.parametrize("name", BRAX_TASKS)
def test_brax_physics_is_braxs_own(name: str):
    """No physics (what physics=brax resolves to) leaves Brax's system untouched; the env file's
    options are the ones the env then steps with."""
    own = brax.envs.get_environment(name, backend="mjx").sys.opt
    for physics in (None, brax_physics(name)):  # Brax's own, given explicitly: nothing is replaced
        opt = make_env(name, physics=physics).env.unwrapped.sys.opt
        assert (opt.solver, opt.iterations, opt.ls_iterations, opt.disableflags) == (
            own.solver, own.iterations, own.ls_iterations, own.disableflags)
    default = env_file_physics(name)
    assert physics_of(make_env(name, physics=default).env) == default
    assert run_cli.compose([f"env={name}"]).physics == default
    assert run_cli.compose([f"env={name}", "physics=brax"]).physics == "brax"  # make_env gets None


def test_brax_defaults_are_the_measured_ones():
    """Brax 0.14.2's options, as benchmarks/physics.py measured against (its ant sets its own)."""
    assert brax_physics("ant") == {"solver": "newton", "iterations": 1, "ls_iterations": 4}
    for name in ("hopper", "walker2d", "halfcheetah"):
        assert brax_physics(name) == {"solver": "newton", "iterations": 4, "ls_iterations": 50}


def test_run_json_names_its_physics(tmp_path):
    def info(*argv):
        got = prepare(run_cli.compose(["algo=sac", f"run_dir={tmp_path / 'r'}", *argv]))[3]
        return got["physics"], got["physics_options"]

    assert info("env=hopper") == (env_file_physics("hopper"), env_file_physics("hopper"))
    assert info("env=hopper", "physics=brax") == ("brax", brax_physics("hopper"))
    assert info("env=hopper", "env.physics.ls_iterations=8")[1]["ls_iterations"] == 8
    assert info("env=driving1d") == (None, None)


@pytest.mark.parametrize("argv,message", [
    (["env=hopper", "physics=fast"], "unknown physics 'fast'; valid: env"),
    (["env=hopper", "env.physics.solver=pgs"], "unknown MJX solver 'pgs'; valid solvers: newton, cg"),
    (["env=hopper", "env.physics.iterations=0"], "physics iterations must be a positive integer"),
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
    assert run_cli.compose([f"run_dir={tmp_path}", "resume=true"]).physics == env_file_physics("hopper")
    assert physics_of(build_trainer(old)[0].env) == brax_physics("hopper")
    assert physics_of(build_trainer(info)[0].env) == env_file_physics("hopper")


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
    fast, own = _expert_trajectory(env_file_physics("hopper")), _expert_trajectory(None)
    assert np.abs(own).max() > 1.0  # it moves
    np.testing.assert_allclose(fast, own, rtol=0, atol=1e-4)
    assert jnp.isfinite(fast).all()
