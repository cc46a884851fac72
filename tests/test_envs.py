"""Environment tests: every registered env under jit + vmap (64 envs), sizes, action clipping,
determinism, no retracing, the Fetch experts and physics, and the shipped demo files.

Compiles dominate the run time on CPU, so each env compiles one rollout function (module-scoped,
reused by every test of that env) and the Fetch experts one closed-loop rollout each.
"""

from __future__ import annotations

import os

# Compiling MJX steps dominates this file's run time; XLA's backend optimisations buy little here.
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from arc_jax.demos import load_demos  # noqa: E402
from envs import fetch  # noqa: E402
from envs.registry import BRAX_TASKS, KNOWN_ENVS, UnknownEnvError, make_env  # noqa: E402
from experiments.expert import rollout_expert  # noqa: E402

NUM_ENVS = 64
SIZES = {
    "ant": (27, 8),
    "halfcheetah": (17, 6),
    "hopper": (11, 3),
    "walker2d": (17, 6),
    "fetch_reach": (2, 2),
    "fetch_push": (4, 2),
    "driving1d": (1, 1),
    "driving1d_fixed": (1, 1),
}
BRAX_STEPS = 3


class Rollout:
    """One env, one compiled open-loop rollout: (keys [N], actions [N, T, a]) -> obs [N, T+1, o],
    rewards [N, T], plus counters of how often Python traced `reset` and `step`."""

    def __init__(self, name: str):
        self.spec = make_env(name)
        self.traces = {"reset": 0, "step": 0}
        env = self.spec.env
        self.steps = BRAX_STEPS if name in BRAX_TASKS else self.spec.episode_length

        def reset(key):
            self.traces["reset"] += 1
            return env.reset(key)

        def step(state, action):
            self.traces["step"] += 1
            return env.step(state, action)

        def one(key, actions):
            state = reset(key)

            def body(s, a):
                s = step(s, a)
                return s, (s.obs, s.reward)

            _, (obs, rewards) = jax.lax.scan(body, state, actions)
            return jnp.concatenate([state.obs[None], obs]), rewards

        self.fn = jax.jit(jax.vmap(one))

    def keys(self, seed: int) -> jax.Array:
        return jax.random.split(jax.random.PRNGKey(seed), NUM_ENVS)

    def __call__(self, seed: int, actions: jax.Array) -> tuple[np.ndarray, np.ndarray]:
        obs, rewards = self.fn(self.keys(seed), actions)
        return np.asarray(obs), np.asarray(rewards)

    def uniform_actions(self, seed: int) -> jax.Array:
        shape = (NUM_ENVS, self.steps, self.spec.action_size)
        return jax.random.uniform(jax.random.PRNGKey(seed), shape, minval=-1.0, maxval=1.0)


_ROLLOUTS: dict[str, Rollout] = {}


@pytest.fixture(scope="module", params=KNOWN_ENVS)
def rollout(request) -> Rollout:
    if request.param not in _ROLLOUTS:
        _ROLLOUTS[request.param] = Rollout(request.param)
    return _ROLLOUTS[request.param]


def test_sizes_jit_vmap_clip_determinism_and_no_retrace(rollout: Rollout):
    spec = rollout.spec
    assert (spec.obs_size, spec.action_size) == SIZES[spec.name]
    actions = rollout.uniform_actions(1)
    obs_big, rew_big = rollout(0, 5.0 * actions)  # mostly outside [-1, 1]
    obs_clip, rew_clip = rollout(0, jnp.clip(5.0 * actions, -1.0, 1.0))
    obs_again, rew_again = rollout(0, 5.0 * actions)
    assert obs_big.shape == (NUM_ENVS, rollout.steps + 1, spec.obs_size)
    assert np.all(np.isfinite(obs_big)) and np.all(np.isfinite(rew_big))
    # clipping: an out-of-range action acts as its clipped value
    np.testing.assert_allclose(obs_big, obs_clip, atol=1e-6)
    np.testing.assert_allclose(rew_big, rew_clip, atol=1e-6)
    # determinism: same keys and actions, same trajectory; different actions, different one
    np.testing.assert_array_equal(obs_big, obs_again)
    obs_other, _ = rollout(0, 0.3 * actions)
    assert not np.allclose(obs_other[:, 1:], obs_big[:, 1:])
    # the envs of one batch differ where the reset is random
    if spec.family == "fetch":
        assert np.std(obs_big[:, 0], axis=0).min() > 0
    # traced once: three calls with new values, no retrace
    assert rollout.traces == {"reset": 1, "step": 1}


def test_unknown_env_lists_known_envs():
    with pytest.raises(UnknownEnvError) as err:
        make_env("fetch_pull")
    for name in KNOWN_ENVS:
        assert name in str(err.value)


def test_unknown_brax_backend_lists_valid_ones():
    with pytest.raises(ValueError, match="mjx, generalized, positional, spring"):
        make_env("ant", backend="bullet")


def test_fetch_displacement_is_exact():
    r = _ROLLOUTS.get("fetch_reach") or Rollout("fetch_reach")
    actions = r.uniform_actions(2)
    obs, rewards = r(3, actions)
    # obs = goal - gripper, so each step moves it by -0.033 * action
    moves = obs[:, 1:] - obs[:, :-1]
    np.testing.assert_allclose(moves, -fetch.MAX_DISPLACEMENT * np.asarray(actions), atol=1e-6)
    np.testing.assert_allclose(rewards, -np.linalg.norm(obs[:, 1:], axis=-1), atol=1e-6)


def test_reach_expert_reaches_goal_with_stable_return():
    spec = make_env("fetch_reach")
    data = rollout_expert(spec, jax.random.PRNGKey(0), NUM_ENVS)
    final = np.linalg.norm(data["next_obs"][:, -1], axis=-1)
    assert final.max() < 0.01
    assert data["returns"].std() < 0.01
    assert -0.6 < data["returns"].mean() < -0.45  # ours: -0.525 (paper: -0.58)


def test_push_expert_pushes_block_to_goal():
    spec = make_env("fetch_push")
    data = rollout_expert(spec, jax.random.PRNGKey(1), NUM_ENVS)
    final = np.linalg.norm(data["next_obs"][:, -1, 2:] - data["next_obs"][:, -1, :2], axis=-1)
    assert np.mean(final < 0.03) >= 0.95, final
    assert final.mean() < 0.01
    assert data["returns"].mean() > -1.5  # ours: about -1.21 (paper: -1.18)


def test_zero_action_leaves_block_in_place():
    r = _ROLLOUTS.get("fetch_push") or Rollout("fetch_push")
    obs, rewards = r(0, jnp.zeros((NUM_ENVS, r.steps, 2)))
    # the gripper does not move and the block rests where it started (0, -0.10)
    np.testing.assert_allclose(obs[:, -1], obs[:, 0], atol=1e-3)
    np.testing.assert_allclose(obs[:, 0, :2], np.tile([0.0, -0.10], (NUM_ENVS, 1)), atol=1e-3)
    np.testing.assert_allclose(rewards, rewards[:, :1].repeat(r.steps, 1), atol=1e-3)


@pytest.mark.parametrize("name", ["fetch_reach", "fetch_push", "driving1d", "driving1d_fixed"])
def test_shipped_demos_load(name: str):
    spec = make_env(name)
    demos = load_demos(spec.demo_path, spec.obs_size, spec.action_size, env=name)
    assert demos.num_episodes == 64
    assert demos.obs.shape[1] == spec.episode_length
    assert "controller" in demos.metadata["source"]
    if name == "driving1d":
        ends = demos.dones[np.arange(64), demos.lengths - 1]
        np.testing.assert_array_equal(ends, 1.0)  # each episode ends at the goal


@pytest.mark.parametrize("name", ["hopper", "walker2d", "halfcheetah", "ant"])
def test_shipped_mujoco_demos_and_experts_load(name: str):
    """The experts' demos fit their env and say where they came from (SAC, ours; the ant's, Brax's PPO);
    the policy file loads, and where the demos are its deterministic rollouts it took their actions."""
    from arc_jax.bridge import load_policy

    spec = make_env(name)
    demos = load_demos(spec.demo_path, spec.obs_size, spec.action_size, env=name)
    assert demos.num_episodes >= 16 and demos.obs.shape[1] == 1000
    source = demos.metadata["source"]
    assert source.startswith("PPO expert" if name == "ant" else "SAC expert"), source
    assert np.isfinite(demos.metadata["expert_deterministic_return_mean"])
    policy = load_policy(os.path.join(os.path.dirname(spec.demo_path), "..", "experts", f"{name}.npz"))
    action = policy(demos.obs[0, 0])
    assert action.shape == (spec.action_size,) and np.all(np.abs(action) <= 1.0)
    if "deterministic policy rollouts" in source:
        steps = demos.lengths[0]
        np.testing.assert_allclose(policy(demos.obs[0, :steps]), demos.actions[0, :steps], atol=1e-5)


def _side_by_side(step, first, second, actions):
    """Two batches of n starts stepped as one batch (one compiled MJX step), each with actions [T, n, a]:
    the per-step (obs, reward, done) of both, [T, 2n, ...], the first batch's rows first."""
    start = jax.tree_util.tree_map(lambda x, y: jnp.concatenate([x, y]), first, second)

    def body(s, a):
        s = jax.vmap(step)(s, jnp.concatenate([a, a]))
        return s, (s.obs, s.reward, s.done)

    return jax.lax.scan(body, start, actions)[1]


def _assert_halves_equal(arrays, n: int, axis: int) -> None:
    """Every array's first n rows along `axis` equal its next n, to the bit."""
    for x in arrays:
        first, second = np.split(np.asarray(x), [n], axis=axis)
        np.testing.assert_array_equal(first, second)


@pytest.mark.parametrize("name", BRAX_TASKS)
def test_kinematic_reset_gives_braxs_trajectories_to_the_bit(name: str):
    """Our MJX reset (`envs.brax_tasks.kinematic_init`: kinematics and body velocities only) against
    Brax's own (MuJoCo's full forward pass) from the same keys: the reset states' observations,
    positions and body velocities, then 20 steps of random actions (terminations among them), obs,
    reward and done, are equal to the bit. The resets themselves differ (Brax's computed the
    accelerations; ours left them zero), so the two really are different computations. Both batches
    step as one (a step does not involve the reset), so the MJX step compiles once."""
    from envs.brax_tasks import make_brax_env

    ours = make_brax_env(name, "mjx").unwrapped
    braxs = make_brax_env(name, "mjx").unwrapped
    del braxs.pipeline_init  # back to Brax's PipelineEnv.pipeline_init
    n = 4
    keys = jax.random.split(jax.random.PRNGKey(3), n)
    actions = jax.random.uniform(jax.random.PRNGKey(4), (20, n, ours.action_size), minval=-1.0, maxval=1.0)

    def roll():
        first, second = (jax.vmap(env.reset)(keys) for env in (ours, braxs))
        steps = _side_by_side(ours.step, first, second, actions)
        reset = [(s.obs, s.pipeline_state.x.pos, s.pipeline_state.x.rot, s.pipeline_state.xd.vel,
                  s.pipeline_state.xd.ang) for s in (first, second)]
        qacc = first.pipeline_state.qacc - second.pipeline_state.qacc
        return [jnp.concatenate(pair) for pair in zip(*reset, strict=True)], steps, qacc

    reset, steps, qacc = jax.jit(roll)()
    _assert_halves_equal(reset, n, axis=0)
    _assert_halves_equal(steps, n, axis=1)
    assert float(jnp.abs(qacc).max()) > 0
    if name != "halfcheetah":  # which never terminates
        assert float(steps[-1][:, :n].sum()) > 0  # some episodes do: done is compared where it is 1 too


def test_push_reset_without_the_forward_pass_steps_as_with_it():
    """fetch_push's reset leaves MuJoCo's forward pass to the first step's `mjx.step`: from the same
    starts with the forward pass run on them, 10 steps of random actions give the same obs and reward to
    the bit, while the starts' derived fields (body positions) differ."""
    from mujoco import mjx

    env = make_env("fetch_push").env
    model = env.unwrapped._mjx_model
    actions = jax.random.uniform(jax.random.PRNGKey(4), (10, 4, 2), minval=-1.0, maxval=1.0)

    def roll():
        start = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(3), 4))
        forwarded = start.replace(pipeline_state=jax.vmap(lambda d: mjx.forward(model, d))(start.pipeline_state))
        xpos = start.pipeline_state.xpos - forwarded.pipeline_state.xpos
        return _side_by_side(env.step, start, forwarded, actions), xpos

    steps, xpos = jax.jit(roll)()
    _assert_halves_equal(steps, 4, axis=1)
    assert float(jnp.abs(xpos).max()) > 0
