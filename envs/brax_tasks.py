"""Brax's Mujoco locomotion tasks (Ant, Walker2d, HalfCheetah, Hopper) behind our `EnvSpec`.

The env is Brax's own (`brax.envs.get_environment`), on a selectable physics backend, wrapped
only in `ClipAction`: the policy's action space is [-1, 1]^a and Brax's envs do not clip (the
MJX pipeline would feed an out-of-range action straight to the actuators' ctrl, which MuJoCo
clamps only where `ctrllimited`; clipping here makes "the action space is [-1, 1]" true for every
backend). No time limit or auto-reset: `done` is Brax's termination (e.g. Ant or Hopper falling);
the 1000-step limit is `EnvSpec.episode_length`, applied by the trainers.

Physics (MJX only): `physics` sets the constraint solver's options on the env's system (Brax's
`PipelineEnv.sys`, through `sys.tree_replace`): `solver` ("newton" or "cg"), `iterations` (solver
iterations) and `ls_iterations` (line-search iterations per solver iteration); and `floor_geoms`, the
body geoms that collide with the floor (their `geom_contype`; `arc_jax.bridge.mujoco_sim.floor_contypes`).
None keeps Brax's own: the xml's Newton with 4 iterations and MuJoCo's 50 line-search iterations for
hopper, walker2d and halfcheetah; Newton, 1 iteration, 4 line-search iterations (and Euler damping off)
for Brax's MJX ant; the xmls' floor contacts (the ant: its four feet only).
The experiments' defaults are in `experiments/conf/env/<name>.yaml` (`physics:`), measured by
`benchmarks/physics.py`.

Reset (MJX only): Brax's MJX `pipeline.init` runs MuJoCo's whole forward pass (collisions, the
constraint solver) on the start it draws; ours (`kinematic_init`) computes only what a reset state is
read for: the positions and body velocities (kinematics, centres of mass, their velocities) that the
observation and the next step's reward use. `mjx.step` recomputes everything else from qpos and qvel
before it integrates (and the solver's warm start is zero either way), so every observation, reward,
termination and later state is Brax's to the bit (`tests/test_envs.py`), and the training chunk, which
draws a reset per env per iteration, is a 14% shorter program that compiles faster (`benchmarks/RESULTS.md`).

Observation / action sizes (Brax 0.14.2, which drops the Gym v2 contact forces):
ant 27 / 8, halfcheetah 17 / 6, hopper 11 / 3, walker2d 17 / 6.
"""

from __future__ import annotations

from collections.abc import Mapping

import brax.envs
import jax
import jax.numpy as jnp
import numpy as np
from brax.base import Motion, Transform
from brax.envs.base import Env, State, Wrapper
from brax.mjx import pipeline as mjx_pipeline
from mujoco import mjx

from arc_jax.bridge.mujoco_sim import PHYSICS_KEYS, floor_contypes, floor_geoms
from arc_jax.bridge.mujoco_sim import check_physics as check_solver_options
from envs.spec import BRAX_TASKS, EnvSpec

# The physics pipelines `brax.envs.base.PipelineEnv` accepts in brax 0.14.2.
BACKENDS = ("mjx", "generalized", "positional", "spring")
SIZES = {"ant": (27, 8), "halfcheetah": (17, 6), "hopper": (11, 3), "walker2d": (17, 6)}
# The solvers MJX has (the options a `physics` mapping may set: PHYSICS_KEYS, the C simulator's).
SOLVERS = {"newton": mjx.SolverType.NEWTON, "cg": mjx.SolverType.CG}


class ClipAction(Wrapper):
    """Clips the action to [-1, 1] before the wrapped env sees it (action: [a] or [B, a])."""

    def step(self, state: State, action: jax.Array) -> State:
        return self.env.step(state, jnp.clip(action, -1.0, 1.0))

    @property
    def observation_size(self) -> int:
        # Brax's own property runs an eager, op-by-op `reset` (seconds per env on CPU); the shape
        # of an abstract evaluation is the same number at no cost.
        return int(jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs.shape[-1])


def kinematic_init(sys, q: jax.Array, qd: jax.Array, act: jax.Array | None = None,
                   ctrl: jax.Array | None = None) -> mjx_pipeline.State:
    """Brax's MJX `pipeline.init` state for (q [q_size], qd [qd_size]) with the positions (x) and body
    velocities (xd) computed, not the forces, contacts and accelerations of a full forward pass (left
    as `mjx.make_data` has them: the next `mjx.step` computes them from qpos and qvel)."""
    data = mjx.make_data(sys).replace(qpos=q, qvel=qd)
    if act is not None:
        data = data.replace(act=act)
    if ctrl is not None:
        data = data.replace(ctrl=ctrl)
    data = mjx.com_vel(sys, mjx.com_pos(sys, mjx.kinematics(sys, data)))
    # As Brax's init builds them from the same fields.
    x = Transform(pos=data.xpos[1:], rot=data.xquat[1:])
    cvel = Motion(vel=data.cvel[1:, 3:], ang=data.cvel[1:, :3])
    offset = Transform.create(pos=data.xpos[1:, :] - data.subtree_com[sys.body_rootid[1:]])
    fields = dict(data.__dict__, contact=mjx_pipeline._reformat_contact(sys, data.contact))
    return mjx_pipeline.State(q=data.qpos, qd=data.qvel, x=x, xd=offset.vmap().do(cvel), **fields)


def _reset_by_kinematics(pipeline_env: Env) -> None:
    """Make `pipeline_env`'s reset draw its start as Brax's does and build it with `kinematic_init` (of
    the env's system at reset time, so solver options set later apply)."""

    def pipeline_init(q, qd, act=None, ctrl=None):
        return kinematic_init(pipeline_env.sys, q, qd, act, ctrl)

    pipeline_env.pipeline_init = pipeline_init


def check_physics(physics: Mapping | None) -> dict | None:
    """The `physics` mapping, checked (`arc_jax.bridge.mujoco_sim.check_physics`: keys among
    PHYSICS_KEYS, solver in SOLVERS, positive integer iteration counts); None stays None. Raises
    ValueError with one line naming the problem and the valid choices."""
    return None if physics is None else check_solver_options(physics, solver_word="MJX solver")


def physics_of(env: Env) -> dict:
    """The physics an MJX env steps with: {"solver", "iterations", "ls_iterations", "floor_geoms"}."""
    sys = env.unwrapped.sys
    names = {int(v): k for k, v in SOLVERS.items()}
    return {
        "solver": names.get(int(sys.opt.solver), str(sys.opt.solver)),
        "iterations": int(sys.opt.iterations),
        "ls_iterations": int(sys.opt.ls_iterations),
        "floor_geoms": floor_geoms(sys.mj_model),
    }


def _set_physics(env: Env, physics: dict) -> None:
    """Replace the physics of `env`'s system in place (only what differs, so settings equal to Brax's
    leave its system untouched). The floor contacts change both the MJX system's `geom_contype` and
    its `mj_model`'s (which `physics_of` reads)."""
    pipeline_env = env.unwrapped
    current = physics_of(env)
    changes = {}
    for key, value in physics.items():
        if value == current[key]:
            continue
        if key == "floor_geoms":
            mj_model = pipeline_env.sys.mj_model
            mj_model.geom_contype[:] = changes["geom_contype"] = floor_contypes(mj_model, value)
        else:
            changes[f"opt.{key}"] = SOLVERS[value] if key == "solver" else int(value)
    if changes:
        pipeline_env.sys = pipeline_env.sys.tree_replace(changes)


def install_device_put_replicated() -> bool:
    """Give jax back `device_put_replicated` for Brax's trainers (brax 0.14.2's ppo and sac call it;
    jax 0.10 removed it): one copy of `x` per device, sharded along a new leading axis. True when the
    function jax has now is this replacement."""
    if hasattr(jax, "device_put_replicated"):
        return getattr(jax.device_put_replicated, "is_arc_jax_shim", False)

    def device_put_replicated(x, devices):
        devices = list(devices)
        mesh = jax.sharding.Mesh(np.array(devices), ("r",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("r"))

        def put(a):
            a = np.asarray(a)
            return jax.device_put(np.broadcast_to(a[None], (len(devices),) + a.shape), sharding)

        return jax.tree_util.tree_map(put, x)

    device_put_replicated.is_arc_jax_shim = True
    jax.device_put_replicated = device_put_replicated
    return True


def make_brax_env(name: str, backend: str = "mjx", physics: Mapping | None = None) -> Env:
    """Brax's env `name` on `backend`, with actions clipped to [-1, 1] (and, on MJX, reset through
    `kinematic_init`).

    physics: None (Brax's own solver options) or a mapping of some of PHYSICS_KEYS (MJX only).
    """
    if name not in BRAX_TASKS:
        raise ValueError(f"unknown Brax task '{name}'; known: {', '.join(BRAX_TASKS)}")
    if backend not in BACKENDS:
        raise ValueError(f"unknown Brax backend '{backend}'; valid backends: {', '.join(BACKENDS)}")
    physics = check_physics(physics)
    if physics is not None and backend != "mjx":
        raise ValueError(f"physics settings ({', '.join(PHYSICS_KEYS)}) apply to the mjx backend only, not '{backend}'")
    env = ClipAction(brax.envs.get_environment(name, backend=backend))
    if backend == "mjx":
        _reset_by_kinematics(env.unwrapped)
    if physics:
        _set_physics(env, physics)
    return env


def brax_physics(name: str) -> dict:
    """Brax's own MJX solver options for task `name` (what `physics=None` steps with)."""
    return physics_of(make_brax_env(name, "mjx"))


def make(name: str, backend: str = "mjx", episode_length: int = 1000, physics: Mapping | None = None) -> EnvSpec:
    """The `EnvSpec` of a Brax task: family 'mujoco', no differentiable reward, no hand-coded expert
    (Mujoco experts are SAC policies, see `experiments.expert`).

    physics: None (Brax's own) or a mapping of some of PHYSICS_KEYS; `info["physics"]` records the
    options the env steps with (None on the other backends).
    """
    env = make_brax_env(name, backend, physics)
    effective = physics_of(env) if backend == "mjx" else None
    return EnvSpec(
        name=name,
        env=env,
        episode_length=int(episode_length),
        family="mujoco",
        reward_fn=None,
        expert=None,
        info={"backend": backend, "dt": float(env.unwrapped.dt), "physics": effective},
    )
