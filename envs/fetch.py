"""Our 2D FetchReach and FetchPush (SPEC section 5, paper appendix E.3) in MJX, behind Brax's `Env`.

A gripper moves in a horizontal plane over a table. It is kinematic: an action a in [-1, 1]^2
(clipped) moves it by exactly `MAX_DISPLACEMENT * a` metres per axis per env step. In FetchReach it
is a mocap body. In FetchPush it rides two slide joints whose qpos / qvel we overwrite before each
physics substep, so it sweeps at constant speed and pushes the block through MJX contacts
(gripper sphere vs block box, block box vs table plane, with friction) instead of teleporting
into it; the contacts cannot deflect it. (A mocap gripper pushes badly: MuJoCo gives mocap bodies
zero velocity, so contact damping sees the block separating and lets the gripper sink ~3 cm in.)

FetchReach: obs = goal - gripper (xy, metres) [2]; the goal is at (0.15, -0.15) from the gripper's
  start plus N(0, 1e-4 m) noise per axis; reward = -||gripper - goal|| after the move; 20 steps.
  There is no body with dofs, so a step only moves the mocap gripper (no physics: MJX cannot
  even run kinematics on a model with zero dofs, and nothing would move).
FetchPush: obs = [block - gripper, goal - gripper] (xy, metres) [4]; block at (0, -0.10), goal at
  (0, -0.30) from the gripper's start, each plus the same noise; reward = -||block - goal|| after
  the step; 30 steps.

`done` is always 0: episodes end by the time limit (`EnvSpec.episode_length`) only. The goal
marker is a second mocap body with no collision, moved at reset so renders show it.
`state.info['goal']` is the goal [2] in world coordinates; `state.metrics['distance']` the
distance the reward penalises. Deterministic for a given reset key; jit- and vmap-able.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
from brax.envs.base import Env, State
from mujoco import mjx

from envs.spec import EnvSpec

ASSETS = os.path.join(os.path.dirname(__file__), "assets")
MAX_DISPLACEMENT = 0.033  # metres per axis per env step at |a| = 1
NOISE_STD = 1e-4  # metres: the paper's 0.01 cm
REACH_GOAL = (0.15, -0.15)
PUSH_BLOCK = (0.0, -0.10)
PUSH_GOAL = (0.0, -0.30)
HORIZONS = {"fetch_reach": 20, "fetch_push": 30}
PUSH_SUBSTEPS = 8  # 8 x 5 ms = 40 ms per env step, as Gym's Fetch
# Gripper sphere radius + block half-size: the centre distance at which they touch.
CONTACT_DISTANCE = 0.02 + 0.025


class FetchEnv(Env):
    """The 2D Fetch tasks. task: 'reach' | 'push'. Observation and action sizes: reach 2 / 2,
    push 4 / 2. `mj_model` is the host MuJoCo model (for rendering)."""

    def __init__(self, task: str):
        if task not in ("reach", "push"):
            raise ValueError(f"unknown Fetch task '{task}'; known: reach, push")
        self._task = task
        self.mj_model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, f"fetch_{task}.xml"))
        self._mjx_model = mjx.put_model(self.mj_model)
        # Reach: the gripper is a mocap body. Push: two slide joints (qpos[0:2]), driven kinematically.
        self._gripper_mocap = int(self.mj_model.body("gripper").mocapid[0]) if task == "reach" else -1
        self._goal_mocap = int(self.mj_model.body("goal").mocapid[0])
        self._gripper_z = float(self.mj_model.body("gripper").pos[2])
        self._goal_z = float(self.mj_model.body("goal").pos[2])
        self._substeps = PUSH_SUBSTEPS if task == "push" else 0

    # --- Brax Env interface -------------------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        """rng: a PRNG key -> the initial state (gripper at the origin, block and goal with noise)."""
        block_key, goal_key = jax.random.split(rng)
        goal_offset = jnp.asarray(REACH_GOAL if self._task == "reach" else PUSH_GOAL)
        goal = goal_offset + NOISE_STD * jax.random.normal(goal_key, (2,))
        data = mjx.make_data(self._mjx_model)
        mocap_pos = data.mocap_pos.at[self._goal_mocap].set(jnp.array([goal[0], goal[1], self._goal_z]))
        qpos = data.qpos
        if self._task == "push":
            block = jnp.asarray(PUSH_BLOCK) + NOISE_STD * jax.random.normal(block_key, (2,))
            qpos = qpos.at[2:4].set(block)  # the free joint's x, y; z and the quaternion from the xml
        # No forward pass: the observation reads qpos and the mocap positions, and a push step's
        # `mjx.step` computes everything else from them (the same trajectories, tests/test_envs.py).
        # Renderers run `mj_forward` on the host.
        data = data.replace(qpos=qpos, mocap_pos=mocap_pos)
        obs, distance = self._observe(data, goal)
        zero = jnp.zeros(())
        return State(
            pipeline_state=data,
            obs=obs,
            reward=zero,
            done=zero,
            metrics={"distance": distance},
            info={"goal": goal},
        )

    def step(self, state: State, action: jax.Array) -> State:
        """action: [2], clipped to [-1, 1] -> the next state; reward = -distance after the move."""
        delta = MAX_DISPLACEMENT * jnp.clip(action, -1.0, 1.0)
        data = state.pipeline_state
        start = self.gripper_xy(data)
        if self._task == "reach":
            target = jnp.concatenate([start + delta, data.mocap_pos[self._gripper_mocap, 2:]])
            data = data.replace(mocap_pos=data.mocap_pos.at[self._gripper_mocap].set(target))
        else:
            velocity = delta / (self._substeps * self._mjx_model.opt.timestep)

            def substep(d: mjx.Data, fraction: jax.Array) -> tuple[mjx.Data, None]:
                # The gripper sweeps start -> start + delta at constant speed: its joints are reset to
                # the path before every substep, so the block's contact forces never deflect it.
                qpos = d.qpos.at[0:2].set(start + fraction * delta)
                qvel = d.qvel.at[0:2].set(velocity)
                return mjx.step(self._mjx_model, d.replace(qpos=qpos, qvel=qvel)), None

            fractions = jnp.arange(self._substeps, dtype=jnp.float32) / self._substeps
            data, _ = jax.lax.scan(substep, data, fractions)
            # End exactly at start + delta and at rest, so the displacement per step is exact.
            data = data.replace(qpos=data.qpos.at[0:2].set(start + delta), qvel=data.qvel.at[0:2].set(0.0))
        obs, distance = self._observe(data, state.info["goal"])
        return state.replace(
            pipeline_state=data,
            obs=obs,
            reward=-distance,
            done=jnp.zeros(()),
            metrics={"distance": distance},
        )

    @property
    def observation_size(self) -> int:
        return 2 if self._task == "reach" else 4

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def task(self) -> str:
        return self._task

    # --- helpers ------------------------------------------------------------------------------
    def gripper_xy(self, data: mjx.Data) -> jax.Array:
        """The gripper's xy [2] (world, metres)."""
        if self._task == "reach":
            return data.mocap_pos[self._gripper_mocap, :2]
        return data.qpos[0:2]

    def block_xy(self, data: mjx.Data) -> jax.Array:
        """The block's xy [2] (world, metres); push only. qpos, not xpos: xpos lags one substep."""
        return data.qpos[2:4]

    def _observe(self, data: mjx.Data, goal: jax.Array) -> tuple[jax.Array, jax.Array]:
        gripper = self.gripper_xy(data)
        if self._task == "reach":
            return goal - gripper, jnp.linalg.norm(goal - gripper)
        block = self.block_xy(data)
        obs = jnp.concatenate([block - gripper, goal - gripper])
        return obs, jnp.linalg.norm(goal - block)


# --- expert controllers (obs [..., o] -> action [..., 2]) ---------------------------------------
REACH_GAIN = 10.0
# Per-step fraction of the remaining error closed is 0.033 * gain; the gripper's deceleration
# (0.825 * gain) * speed must stay under the block's friction deceleration (0.5 g ~ 4.9 m/s^2)
# from top speed 0.8 m/s, else the block separates and slides past the goal: gain <= ~7.
PUSH_GAIN = 6.0
PUSH_BEHIND = 0.03  # waypoint: this far behind the block's back face, on the goal line
PUSH_ALIGN_TOL = 0.01  # lateral offset from the goal line under which the gripper pushes
PUSH_SETTLE = 0.03  # block-goal distance under which the pusher settles instead of steering


def reach_expert(obs: jax.Array) -> jax.Array:
    """SPEC's reach controller: a = clip(10 * (goal - gripper), -1, 1). obs: [..., 2] -> [..., 2]."""
    return jnp.clip(REACH_GAIN * obs, -1.0, 1.0)


def push_expert(obs: jax.Array) -> jax.Array:
    """Push controller. obs: [..., 4] = [block - gripper, goal - gripper] -> action [..., 2].

    Let u be the unit vector block -> goal. Behind the block on the goal line (lateral offset
    under 1 cm), drive at the point the gripper occupies when the block sits on the goal
    (goal - u * contact distance): proportional control slows the push down as the block nears
    the goal, so it does not slide past. Off the line, drive to the waypoint 3 cm behind the
    block's back face on the goal line, going round the block's side first if the gripper is in
    front of it (driving straight would push the block the wrong way). Once the block is within
    `PUSH_SETTLE` of the goal, steer no more (u is ill-conditioned there and chasing it knocks the
    block off): settle at goal - 4.5 cm along the gripper -> goal direction.
    """
    block, goal = obs[..., :2], obs[..., 2:]  # relative to the gripper, which sits at the origin
    to_goal = goal - block
    block_goal_distance = jnp.linalg.norm(to_goal, axis=-1, keepdims=True)
    u = to_goal / (block_goal_distance + 1e-8)
    along = jnp.sum(-block * u, axis=-1, keepdims=True)  # gripper's coordinate on the line, block = 0
    side = -block - along * u  # gripper's offset from the goal line
    lateral = jnp.linalg.norm(side, axis=-1, keepdims=True)
    # Contacts are soft: while pushing, the gripper sinks up to ~2 cm into the block, so "behind"
    # is measured from the block's centre, not its back face.
    aligned = (along < -0.01) & (lateral < PUSH_ALIGN_TOL)
    push_target = goal - u * CONTACT_DISTANCE
    waypoint = block - u * (CONTACT_DISTANCE + PUSH_BEHIND)
    # In front of the block: first a point beside it, on the gripper's side of the line.
    side_dir = jnp.where(lateral > 1e-4, side / (lateral + 1e-8), jnp.stack([-u[..., 1], u[..., 0]], -1))
    beside = block + side_dir * (CONTACT_DISTANCE + PUSH_BEHIND) - u * 0.02
    target = jnp.where(aligned, push_target, jnp.where(along > -0.02, beside, waypoint))
    # Near the goal, u turns with every millimetre the block moves; the gripper -> goal direction
    # does not. Settle at the contact point of a block on the goal, along that direction.
    gripper_goal = goal / (jnp.linalg.norm(goal, axis=-1, keepdims=True) + 1e-8)
    settle_target = goal - gripper_goal * CONTACT_DISTANCE
    target = jnp.where(block_goal_distance < PUSH_SETTLE, settle_target, target)
    return jnp.clip(PUSH_GAIN * target, -1.0, 1.0)


EXPERTS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "fetch_reach": reach_expert,
    "fetch_push": push_expert,
}


def make(name: str, episode_length: int | None = None) -> EnvSpec:
    """The `EnvSpec` of 'fetch_reach' or 'fetch_push'. reward_fn is None for both: the reward is the
    distance after the move, which the (obs, action) pair alone does not give exactly for push
    (physics) and which we keep uniform for reach."""
    if name not in HORIZONS:
        raise ValueError(f"unknown Fetch task '{name}'; known: {', '.join(HORIZONS)}")
    env = FetchEnv(name.removeprefix("fetch_"))
    return EnvSpec(
        name=name,
        env=env,
        episode_length=int(episode_length or HORIZONS[name]),
        family="fetch",
        reward_fn=None,
        expert=EXPERTS[name],
        info={"max_displacement": MAX_DISPLACEMENT, "noise_std": NOISE_STD, "horizon": HORIZONS[name]},
    )
