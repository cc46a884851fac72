"""Render a rollout: `python -m experiments.render env=<name> [policy=expert] [out=docs/x.png] [frames=N]`.

Rolls the env's expert out (Fetch tasks; `policy=zero` for a zero-action policy, which also works
for the Brax tasks) from a fixed key, copies each step's MJX state (qpos, mocap_pos) into a host
`mujoco.MjData`, renders it with `mujoco.Renderer` offscreen and writes an image strip PNG (and a
GIF next to it, via pillow). `render_rollout(spec, policy_fn, key, frames)` is the reusable part.

Offscreen GL on a headless CPU machine: `MUJOCO_GL=egl` failed here; `MUJOCO_GL=osmesa` works
after `apt-get install -y libosmesa6`. This module sets MUJOCO_GL=osmesa unless it is already set.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

os.environ.setdefault("MUJOCO_GL", "osmesa")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from envs.registry import make_env  # noqa: E402
from envs.spec import EnvSpec  # noqa: E402


def _host_model(spec: EnvSpec) -> mujoco.MjModel:
    env = spec.env.unwrapped
    if hasattr(env, "mj_model"):  # our Fetch envs
        return env.mj_model
    return env.sys.mj_model  # Brax PipelineEnv on any backend


def render_rollout(
    spec: EnvSpec,
    policy_fn: Callable[[jax.Array], jax.Array],
    key: jax.Array,
    frames: int,
    height: int = 240,
    width: int = 320,
    camera: str | int = -1,
    every: int = 1,
) -> list[np.ndarray]:
    """Roll policy_fn (obs [obs_dim] -> action [act_dim]) out from env.reset(key) for
    `(frames - 1) * every` steps and render the initial state and every `every`-th later one:
    a list of `frames` [height, width, 3] uint8 images."""
    env = spec.env
    step = jax.jit(lambda s: env.step(s, policy_fn(s.obs)))
    state = jax.jit(env.reset)(key)
    states = [state.pipeline_state]
    for _ in range(frames - 1):
        for _ in range(every):
            state = step(state)
        states.append(state.pipeline_state)
    model = _host_model(spec)
    data = mujoco.MjData(model)
    if isinstance(camera, str):
        camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    images = []
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        for ps in states:
            data.qpos[:] = np.asarray(ps.qpos)
            if model.nmocap:
                data.mocap_pos[:] = np.asarray(ps.mocap_pos)
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            images.append(renderer.render().copy())
    return images


def save_strip(images: list[np.ndarray], path: str, gif: bool = True) -> None:
    """Write images side by side as one PNG (and the sequence as a GIF with the same stem)."""
    from PIL import Image

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    Image.fromarray(np.concatenate(images, axis=1)).save(path)
    if gif:
        frames = [Image.fromarray(im) for im in images]
        gif_path = os.path.splitext(path)[0] + ".gif"
        frames[0].save(gif_path, save_all=True, append_images=frames[1:], duration=150, loop=0)


def main(argv: list[str]) -> None:
    cfg = OmegaConf.merge(
        OmegaConf.create({"env": None, "policy": "expert", "out": None, "frames": None, "seed": 0}),
        OmegaConf.from_dotlist(argv),
    )
    if cfg.env is None:
        raise SystemExit(
            "usage: python -m experiments.render env=<name> [policy=expert|zero] [out=PNG] [frames=N]"
        )
    spec = make_env(cfg.env)
    if cfg.policy == "expert":
        if spec.expert is None:
            raise SystemExit(f"'{spec.name}' has no hand-coded expert; use policy=zero")
        policy_fn = spec.expert
    elif cfg.policy == "zero":
        policy_fn = lambda obs: jnp.zeros((spec.action_size,))  # noqa: E731
    else:
        raise SystemExit(f"unknown policy '{cfg.policy}'; known: expert, zero")
    # Fetch: 11 frames over the whole episode; others: 8 frames, 10 steps apart.
    fetch = spec.family == "fetch"
    frames = int(cfg.frames or (11 if fetch else 8))
    every = max(1, spec.episode_length // (frames - 1)) if fetch else 10
    camera = "top" if fetch else -1
    key = jax.random.PRNGKey(int(cfg.seed))
    images = render_rollout(spec, policy_fn, key, frames, camera=camera, every=every)
    out = cfg.out or os.path.join("docs", f"{spec.name}_{cfg.policy}.png")
    save_strip(images, out)
    print(f"wrote {out} ({frames} frames)")


if __name__ == "__main__":
    main(sys.argv[1:])
