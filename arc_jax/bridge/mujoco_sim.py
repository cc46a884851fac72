"""Brax's Mujoco locomotion tasks in MuJoCo's own C simulator (the `mujoco` package), with no JAX.

The sim-to-sim check: an exported policy (`arc_jax.bridge.load_policy`) trained on Brax's MJX env
runs here on the same model in float64 C MuJoCo, the way a robotics user runs it before a robot
(`python -m experiments.replay_mujoco`, docs/EXPORT.md). This module imports numpy, the standard
library and `mujoco` only.

What is the same as brax 0.14.2's env (`brax/envs/{hopper,walker2d,half_cheetah,ant}.py`, default
arguments) wrapped in `envs.brax_tasks.ClipAction`:

- the model: `assets/<file>.xml` is Brax's asset after `brax.io.mjcf`'s fusion of bodies without a
  joint (`_fuse_bodies`, which changes the ant's bodies), written by ElementTree; a test checks the
  files equal what brax makes of its own assets;
- the frame skip (`n_frames`: 4 for hopper and walker2d, 5 for halfcheetah and ant), dt =
  timestep * n_frames;
- the reset: qpos = init_q + U(-s, s) on every entry, init_q being the xml's custom numeric
  `init_qpos` where it has one (the ant's) and qpos0 elsewhere, as brax.io.mjcf reads it (the ant's
  quaternion gets the noise too, as in Brax, and is then normalised, as MJX's forward writes it
  back); qvel = U(-s, s) (hopper, walker2d) or s * N(0, 1) (halfcheetah, ant), s =
  `reset_noise_scale`; then mj_forward. The draws come from a numpy Generator, not jax.random,
  so the starts are from the same distribution as MJX's, not the same starts;
- the action: clipped to [-1, 1] and written to ctrl for each of the n_frames mj_step calls;
- observation, reward and termination from `data.qpos`, `data.qvel` and the torso's `data.xpos[1]`
  (Brax's `x.pos[0]`: MJX's xpos, like C's, is computed before the last substep's integration);
- the physics (`physics`): solver, iterations, ls_iterations as `envs/brax_tasks.py` sets them on the
  MJX model, and for the ant Brax's MJX-only `opt.disableflags = mjDSBL_EULERDAMP`; `floor_geoms`, the
  body geoms that collide with the floor (`floor_contypes`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import mujoco
import numpy as np

ASSETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "assets")
PHYSICS_KEYS = ("solver", "iterations", "ls_iterations", "floor_geoms")
SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}
# The tasks whose observation is the state but its first qpos entries (the horizontal position), and how
# many it leaves out (`MujocoTask.state_of`).
UNOBSERVED_QPOS = {"halfcheetah": 1, "ant": 2}


@dataclass(frozen=True)
class Task:
    """One Brax task's constants (brax 0.14.2 defaults)."""

    xml: str  # file under ASSETS
    n_frames: int
    obs_size: int
    action_size: int
    ctrl_cost_weight: float
    reset_noise_scale: float
    qvel_noise: str  # "uniform" or "normal"
    healthy_reward: float = 0.0  # 0: no healthy reward and no termination (halfcheetah)
    forward_reward_weight: float = 1.0
    brax_physics: tuple = ()  # Brax's own overrides of the xml's solver options (MJX only)


TASKS = {
    "hopper": Task("hopper.xml", 4, 11, 3, 1e-3, 5e-3, "uniform", healthy_reward=1.0),
    "walker2d": Task("walker2d.xml", 4, 17, 6, 1e-3, 5e-3, "uniform", healthy_reward=1.0),
    "halfcheetah": Task("half_cheetah.xml", 5, 17, 6, 0.1, 0.1, "normal"),
    "ant": Task(
        "ant.xml", 5, 27, 8, 0.5, 0.1, "normal", healthy_reward=1.0,
        brax_physics=(("solver", "newton"), ("iterations", 1), ("ls_iterations", 4)),
    ),
}


def check_physics(physics: Mapping | None, solver_word: str = "solver") -> dict:
    """The physics settings, checked (keys among PHYSICS_KEYS, solver in SOLVERS, positive integer
    iteration counts, floor_geoms a list of geom names, returned sorted); None is {}. Raises ValueError
    with one line (`solver_word` names the solver in it). The MJX envs (envs.brax_tasks) check theirs
    with this too: the settings are the same. Whether the geoms exist is `floor_contypes`' check."""
    if physics is None:
        return {}
    if not isinstance(physics, Mapping):
        raise ValueError(f"physics must be a mapping of {', '.join(PHYSICS_KEYS)}, got {physics!r}")
    unknown = sorted(set(physics) - set(PHYSICS_KEYS))
    if unknown:
        raise ValueError(f"unknown physics setting(s) {unknown}; valid: {', '.join(PHYSICS_KEYS)}")
    out = dict(physics)
    if "solver" in out and out["solver"] not in SOLVERS:
        raise ValueError(f"unknown {solver_word} {out['solver']!r}; valid solvers: {', '.join(SOLVERS)}")
    for key in ("iterations", "ls_iterations"):
        if key in out and (isinstance(out[key], bool) or not isinstance(out[key], int) or out[key] < 1):
            raise ValueError(f"physics {key} must be a positive integer, got {out[key]!r}")
    if "floor_geoms" in out:
        geoms = out["floor_geoms"]
        if isinstance(geoms, str) or not isinstance(geoms, (list, tuple)) or not all(isinstance(g, str) for g in geoms):
            raise ValueError(f"physics floor_geoms must be a list of geom names, got {geoms!r}")
        out["floor_geoms"] = sorted(set(geoms))
    return out


def body_geoms(model: mujoco.MjModel) -> dict[str, int]:
    """The body geoms of `model` (every geom but the floor: the geoms with a conaffinity, in Brax's four
    tasks the plane alone), name -> geom id, in the model's order."""
    return {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i): i for i in range(model.ngeom)
            if model.geom_conaffinity[i] == 0}


def floor_geoms(model: mujoco.MjModel) -> list[str]:
    """The body geoms of `model` that collide with the floor, sorted by name: those whose contype
    meets the floor's conaffinity."""
    floor = np.bitwise_or.reduce(model.geom_conaffinity[model.geom_conaffinity > 0], initial=0)
    return sorted(n for n, i in body_geoms(model).items() if model.geom_contype[i] & floor)


def floor_contypes(model: mujoco.MjModel, geoms: list[str]) -> np.ndarray:
    """`model.geom_contype` with exactly the body geoms named in `geoms` colliding with the floor
    (contype 1; every other body geom 0, so none collides; the floor's own entries kept). Brax's xmls
    let few geoms touch the floor (the ant: its four feet; walker2d: torso and feet); Gym's let every
    body geom. Raises ValueError naming an unknown geom and the model's body geoms."""
    body = body_geoms(model)
    unknown = sorted(set(geoms) - set(body))
    if unknown:
        raise ValueError(
            f"unknown geom {unknown[0]!r} in physics floor_geoms; this model's body geoms: {', '.join(body)}")
    contype = np.array(model.geom_contype, copy=True)
    for name, i in body.items():
        contype[i] = 1 if name in geoms else 0
    return contype


class MujocoTask:
    """A Brax task on C MuJoCo (float64). `reset(rng) -> obs`, `step(action) -> (obs, reward, done)`.

    physics: None for Brax's own, or a mapping of some of PHYSICS_KEYS applied on top.
    """

    def __init__(self, name: str, physics: Mapping | None = None):
        if name not in TASKS:
            raise ValueError(f"unknown env {name!r}; valid: {', '.join(TASKS)}")
        self.name = name
        self.task = task = TASKS[name]
        self.model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, task.xml))
        if name == "ant":  # Brax's ant sets this on its MJX model (brax/envs/ant.py), whatever the physics
            self.model.opt.disableflags = int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        for key, value in {**dict(task.brax_physics), **check_physics(physics)}.items():
            if key == "floor_geoms":
                self.model.geom_contype[:] = floor_contypes(self.model, value)
            else:
                setattr(self.model.opt, key, SOLVERS[value] if key == "solver" else int(value))
        # Brax's start pose, `sys.init_q`: the xml's custom numeric "init_qpos" where it has one (the
        # ant's, standing on its legs at z 0.55), else MuJoCo's qpos0 (brax.io.mjcf.load_model).
        try:
            self.init_qpos = np.array(self.model.numeric("init_qpos").data, np.float64)
        except KeyError:
            self.init_qpos = self.model.qpos0.copy()
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep) * task.n_frames
        assert (self.model.nu, self.observation().shape[0]) == (task.action_size, task.obs_size)

    @property
    def physics(self) -> dict:
        """The physics the model steps with (solver options and floor_geoms)."""
        names = {int(v): k for k, v in SOLVERS.items()}
        opt = self.model.opt
        return {"solver": names.get(int(opt.solver), int(opt.solver)), "iterations": int(opt.iterations),
                "ls_iterations": int(opt.ls_iterations), "floor_geoms": floor_geoms(self.model)}

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """Put the model in (qpos, qvel), run mj_forward (Brax's pipeline_init) and return the observation."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        # MJX's forward (mujoco-mjx 3.17) writes the free joint's quaternion back normalised (the ant's,
        # noisy after a reset); C's mj_forward uses it normalised but leaves qpos as given. Normalise
        # here, so that the first observation is Brax's.
        mujoco.mj_normalizeQuat(self.model, self.data.qpos)
        mujoco.mj_forward(self.model, self.data)
        return self.observation()

    def state_of(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (qpos, qvel) an observation of this task came from, its horizontal position set to 0
        (what no observation holds and no reward or termination reads): halfcheetah's is (q[1:], qd),
        the ant's (q[2:], qd). The solver's warm start is not in it either: `set_state` starts from
        none, as a reset does. Raises ValueError for hopper and walker2d, whose observations clip the
        velocities and hold the torso's height in place of the root's z coordinate."""
        obs = np.asarray(obs, np.float64)
        if obs.shape != (self.task.obs_size,):
            raise ValueError(f"a {self.name} observation has {self.task.obs_size} entries, got shape {obs.shape}")
        skipped = UNOBSERVED_QPOS.get(self.name)
        if skipped is None:
            raise ValueError(f"{self.name}'s observation does not hold its state (clipped velocities, the torso's "
                             "height for the root's z); states from observations: halfcheetah, ant")
        nq = self.model.nq - skipped
        return np.concatenate([np.zeros(skipped), obs[:nq]]), obs[nq:].copy()

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        """A fresh start drawn as Brax's reset draws it (with numpy's generator)."""
        s, m = self.task.reset_noise_scale, self.model
        qpos = self.init_qpos + rng.uniform(-s, s, m.nq)
        qvel = rng.uniform(-s, s, m.nv) if self.task.qvel_noise == "uniform" else s * rng.standard_normal(m.nv)
        return self.set_state(qpos, qvel)

    def observation(self) -> np.ndarray:
        q, qd = self.data.qpos, self.data.qvel
        if self.name in ("hopper", "walker2d"):  # q with q[1] := torso z, without q[0]; qd clipped
            return np.concatenate([[self.data.xpos[1, 2]], q[2:], np.clip(qd, -10, 10)])
        if self.name == "halfcheetah":
            return np.concatenate([q[1:], qd])
        return np.concatenate([q[2:], qd])  # ant

    def healthy(self) -> bool:
        q, qd, z = self.data.qpos, self.data.qvel, self.data.xpos[1, 2]
        if self.name == "hopper":
            state = np.concatenate([q[2:], qd])
            return bool(np.all((-100 < state) & (state < 100)) and 0.7 < z and -0.2 < q[2] < 0.2)
        if self.name == "walker2d":
            return bool(0.8 < z < 2.0 and -1.0 < q[2] < 1.0)
        if self.name == "ant":
            return bool(0.2 <= z <= 1.0)
        return True

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """One env step: n_frames mj_step with ctrl = clip(action, -1, 1). Returns (obs, reward, done)."""
        task = self.task
        action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        x0 = self.data.xpos[1, 0]
        self.data.ctrl[:] = action
        for _ in range(task.n_frames):
            mujoco.mj_step(self.model, self.data)
        forward = task.forward_reward_weight * (self.data.xpos[1, 0] - x0) / self.dt
        reward = forward + task.healthy_reward - task.ctrl_cost_weight * float(np.sum(action**2))
        done = task.healthy_reward > 0 and not self.healthy()
        return self.observation(), float(reward), bool(done)


def run_episodes(
    policy: Callable[[np.ndarray], np.ndarray],
    sim: MujocoTask,
    episodes: int,
    seed: int = 0,
    max_steps: int = 1000,
    starts: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Run `episodes` episodes of up to `max_steps` steps (each ends at termination, whose reward counts,
    as in `arc_jax.evaluate.rollout`). Each starts from a reset drawn with `seed`, or, with `starts`
    ([episodes, obs_size] observations), from the state each observation came from (`state_of`).
    Returns (returns [episodes], lengths [episodes])."""
    rng = np.random.default_rng(seed)
    returns, lengths = np.zeros(episodes), np.zeros(episodes, int)
    for e in range(episodes):
        obs = sim.reset(rng) if starts is None else sim.set_state(*sim.state_of(starts[e]))
        for t in range(max_steps):
            obs, reward, done = sim.step(policy(obs))
            returns[e] += reward
            lengths[e] = t + 1
            if done:
                break
    return returns, lengths
