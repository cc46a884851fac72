"""The sim-to-sim check (experiments/replay_mujoco.py, arc_jax/bridge/mujoco_sim.py): Brax's tasks in
MuJoCo's C simulator with no JAX, against Brax's own env on the same state."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest
from nojax import TRAINING_STACK, run_without

from arc_jax.bridge.mujoco_sim import ASSETS, TASKS, MujocoTask
from experiments import replay_mujoco

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HOPPER = os.path.join(ROOT, "envs", "experts", "hopper.npz")


def env_physics(name: str) -> dict:
    """The env file's physics block (replay_mujoco's reader); every Mujoco env file has one."""
    physics = replay_mujoco.env_physics(name)
    assert physics, f"experiments/conf/env/{name}.yaml has no physics block"
    return physics


def test_replay_runs_where_jax_cannot_be_imported() -> None:
    """The shipped hopper expert, 3 episodes of at most 200 steps, through `python -m` semantics
    (runpy), in a process where jax, flax, brax and the rest of arc_jax cannot be imported."""
    done = run_without(TRAINING_STACK + ("mujoco.mjx",), f"""
        import runpy
        sys.argv = ["replay_mujoco", "policy={HOPPER}", "env=hopper", "episodes=3", "max_steps=200", "seed=1"]
        try:
            runpy.run_module("experiments.replay_mujoco", run_name="__main__")
        except SystemExit as e:
            assert e.code == 0, e.code
        leaked = sorted(m for m, module in sys.modules.items() if module is not None
                        and (m.split(".")[0] in ("envs", "jax", "brax")
                             or (m.startswith("arc_jax.") and not m.startswith("arc_jax.bridge"))))
        assert not leaked, leaked
        """, timeout=120)
    assert done.returncode == 0, done.stderr
    episodes = re.findall(r"episode \d: return (\S+), length (\d+)", done.stdout)
    assert len(episodes) == 3, done.stdout
    returns = [float(r) for r, _ in episodes]
    assert all(np.isfinite(returns)) and all(int(n) == 200 for _, n in episodes), done.stdout
    assert min(returns) > 400, done.stdout  # the expert hops forward (about 3.2 a step), it does not fall
    assert "return " in done.stdout.splitlines()[-1] and " ± " in done.stdout.splitlines()[-1]


def test_same_seed_same_episodes() -> None:
    sim = MujocoTask("hopper", env_physics("hopper"))
    policy = replay_mujoco.load_policy(HOPPER)
    a = replay_mujoco.run_episodes(policy, sim, 2, seed=4, max_steps=50)
    b = replay_mujoco.run_episodes(policy, sim, 2, seed=4, max_steps=50)
    c = replay_mujoco.run_episodes(policy, sim, 2, seed=5, max_steps=50)
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.allclose(a[0], c[0])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["policy=envs/experts/hopper.npz", "env=humanoid"], "unknown env 'humanoid'; valid: hopper, walker2d"),
        (["policy=nowhere.npz", "env=hopper"], "no policy file at nowhere.npz"),
        (["policy=envs/experts/hopper.npz", "env=ant"], "maps 11 observations to 3 actions; ant has 27 and 8"),
        (["policy=envs/experts/walker2d.npz", "env=halfcheetah"], "was trained on 'walker2d', not 'halfcheetah'"),
        (["env=hopper"], "policy=FILE is required"),
        (["policy=envs/experts/hopper.npz", "episodes=0"], "episodes must be positive"),
        (["policy=envs/experts/hopper.npz", "episodes=ten"], "episodes must be an integer"),
        (["policy=envs/experts/hopper.npz", "steps=5"], "unknown argument 'steps=5'; valid: policy=..., env=..."),
        (["policy=envs/experts/hopper.npz", "physics=mjx"], "physics must be env, brax or a mapping"),
        (["policy=envs/experts/hopper.npz", "physics={solver: pgs}"], "unknown solver 'pgs'; valid solvers: newton"),
        (["policy=envs/experts/hopper.npz", "starts=mid"], "unknown starts 'mid'; valid: reset, demo"),
        (["policy=envs/experts/hopper.npz", "starts=demo"], "starts=demo: hopper's observation does not hold"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)
    assert replay_mujoco.main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and message in err, err


# ----------------------------------------------------------------------------- against Brax's own env


def test_assets_are_brax_models_after_its_body_fusion() -> None:
    from xml.etree import ElementTree

    from brax.io import mjcf
    from etils import epath

    for task in TASKS.values():
        elem = ElementTree.fromstring((epath.resource_path("brax") / "envs/assets" / task.xml).read_text())
        mjcf._fuse_bodies(elem)
        with open(os.path.join(ASSETS, task.xml)) as f:
            assert f.read() == ElementTree.tostring(elem, encoding="unicode") + "\n", task.xml


def brax_and_c(name: str, rng: np.random.Generator):
    """Brax's env (env-file physics) and ours, in the same state: a reset draw with its velocities
    scaled up so that contacts, clipping and the ±10 velocity clip of the observation matter."""
    from envs.brax_tasks import make_brax_env, physics_of

    env = make_brax_env(name, "mjx", env_physics(name))
    sim = MujocoTask(name, env_physics(name))
    assert sim.physics == physics_of(env)
    assert int(sim.model.opt.disableflags) == int(env.unwrapped.sys.opt.disableflags)
    np.testing.assert_allclose(sim.init_qpos, np.asarray(env.unwrapped.sys.init_q), atol=1e-7)  # reset's centre
    sim.reset(rng)
    qpos, qvel = sim.data.qpos.copy(), sim.data.qvel.copy() * 300
    qvel[0] = 12.0  # beyond the observation's velocity clip
    return env, sim, qpos, qvel


@pytest.mark.parametrize("name", list(TASKS))
def test_reset_distribution_matches_brax(name) -> None:
    """4000 starts each (qpos, qvel after the forward pass), numpy's against Brax's jax.random draws:
    per-coordinate means and stds agree to a tenth of the noise scale (uniform and normal noise of
    one scale differ by 0.42 of it in std; the estimates' errors are below 0.03 of it)."""
    import jax

    from envs.brax_tasks import make_brax_env

    n, scale = 4000, TASKS[name].reset_noise_scale
    brax_states = jax.jit(jax.vmap(make_brax_env(name, "mjx", env_physics(name)).reset))(
        jax.random.split(jax.random.PRNGKey(0), n)
    ).pipeline_state
    expected = np.concatenate([np.asarray(brax_states.qpos), np.asarray(brax_states.qvel)], axis=1)
    sim, rng = MujocoTask(name, env_physics(name)), np.random.default_rng(0)
    got = []
    for _ in range(n):
        sim.reset(rng)
        got.append(np.concatenate([sim.data.qpos, sim.data.qvel]))
    got = np.array(got)
    np.testing.assert_allclose(got.mean(0), expected.mean(0), atol=0.1 * scale)
    np.testing.assert_allclose(got.std(0), expected.std(0), atol=0.1 * scale)


@pytest.mark.parametrize("name", list(TASKS))
def test_observation_matches_brax(name) -> None:
    import jax
    import jax.numpy as jnp

    env, sim, qpos, qvel = brax_and_c(name, np.random.default_rng(0))
    state = jax.jit(env.unwrapped.pipeline_init)(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32))
    expected = np.asarray(env.unwrapped._get_obs(state))
    got = sim.set_state(qpos, qvel)
    assert got.shape == expected.shape == (TASKS[name].obs_size,)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("name", list(TASKS))
def test_one_step_reward_matches_brax(name) -> None:
    """One env step (n_frames substeps) from the same state with an action partly outside [-1, 1]:
    reward to 1e-4 relative (float32 MJX against float64 C; 1e-4 absolute where the terms cancel, as the
    ant's forward, healthy and control terms do here), the same observation and done."""
    import jax
    import jax.numpy as jnp

    rng = np.random.default_rng(1)
    env, sim, qpos, qvel = brax_and_c(name, rng)
    action = rng.uniform(-1, 1, TASKS[name].action_size)
    action[0], action[-1] = 1.5, -1.4  # clipped to 1 and -1 (by ClipAction, and by MujocoTask.step)
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    pipeline_state = jax.jit(env.unwrapped.pipeline_init)(f32(qpos), f32(qvel))
    template = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    state = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), template).replace(
        pipeline_state=pipeline_state, obs=env.unwrapped._get_obs(pipeline_state)
    )
    after = jax.jit(env.step)(state, jnp.asarray(action, jnp.float32))
    sim.set_state(qpos, qvel)
    obs, reward, done = sim.step(action)
    print(f"{name} reward: brax {float(after.reward):.6f}, C {reward:.6f}, done {bool(after.done)} {done}")
    np.testing.assert_allclose(reward, float(after.reward), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(obs, np.asarray(after.obs), rtol=1e-3, atol=1e-3)
    assert done == bool(after.done)


@pytest.mark.parametrize("name", ["halfcheetah", "ant"])
def test_state_of_an_observation_steps_on_as_the_state_did(name) -> None:
    """`state_of` recovers the state an observation came from, up to the horizontal position no
    observation holds: set into a second simulator, it gives back the observation, and the next three
    steps under the same actions give the same observations as the first simulator's. Neither holds the
    solver's warm start, which no observation does (the ant's one iteration depends on it)."""
    rng, actions = np.random.default_rng(3), np.random.default_rng(4)
    first = MujocoTask(name, env_physics(name))
    first.reset(rng)
    for _ in range(20):  # away from the start pose, moving, and off x = 0
        obs, _, _ = first.step(actions.uniform(-1, 1, first.task.action_size))
    assert abs(first.data.qpos[0]) > 1e-3
    second = MujocoTask(name, env_physics(name))
    np.testing.assert_allclose(second.set_state(*second.state_of(obs)), obs, rtol=0, atol=1e-12)
    first.data.qacc_warmstart[:] = 0.0  # as set_state leaves the second's, like a reset
    for _ in range(3):
        a = actions.uniform(-1, 1, first.task.action_size)
        np.testing.assert_allclose(second.step(a)[0], first.step(a)[0], rtol=0, atol=1e-8)


def test_demo_starts_are_the_demos_states(monkeypatch) -> None:
    """starts=demo: episode e begins in the state at step 100 of demo episode e (halfcheetah's 16 demos,
    all 1000 steps long), and the policy's first observation is that state's."""
    sim = MujocoTask("halfcheetah", env_physics("halfcheetah"))
    starts = replay_mujoco.demo_starts(sim, 3)
    with np.load(os.path.join(ROOT, "envs", "demos", "halfcheetah.npz")) as demos:
        np.testing.assert_array_equal(starts, demos["obs"][:3, replay_mujoco.DEMO_STEP])
    seen = []
    policy = replay_mujoco.load_policy(os.path.join(ROOT, "envs", "experts", "halfcheetah.npz"))
    replay_mujoco.run_episodes(lambda o: seen.append(o) or policy(o), sim, 3, max_steps=2, starts=starts)
    np.testing.assert_allclose(np.array(seen[::2]), starts, rtol=0, atol=1e-12)
