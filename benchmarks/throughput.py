"""Throughput of the compiled training loop: env steps/s and gradient steps/s for sac, sarc, gail, arc_gail.

    python -m benchmarks.throughput --env hopper                  # GPU-sized defaults
    python -m benchmarks.throughput --env hopper --quick          # a small CPU budget
    python -m benchmarks.throughput --env hopper --algos sac sarc --num-envs 256 --out results/x.json

What is timed (after compilation, `block_until_ready` on the output state, median of `--repeats`):

- `train`: one `Trainer.chunk` of `iterations` training iterations, i.e. the whole loop: `train_every`
  env steps over `num_envs` envs, then `loops` x {1 disc step (AIL), 1 agent step}; an agent step is
  `critic_steps` critic steps + 1 actor step. Its env steps/s and gradient steps/s are the loop's.
- `act` (optional): chunks of the same length in the warm-up (`min_steps` raised to cover them), the
  policy acting and nothing learnt. It gives the acting-only env steps/s, and `train - act` the time
  spent learning, from which the cost per critic step is derived. Warm-up and training are the same
  compiled program (`arc_jax.schedule`), so one compile serves both.

Compile time is the trainer's own count (`Trainer.compile_s`), reported apart. Each algorithm gets
the settings the CLI composes for it on `--env` (`experiments/conf`: SARC-based ones tanh, lr 1e-4,
alpha 1.0, 10 critic steps per actor step; SAC-based ones relu, lr 1e-3, alpha 0.2, 1 critic step),
at the benchmark's schedule; networks (256, 256), batch 256. AIL algorithms train on synthetic
expert data of the right shape: throughput does not depend on its values. `sarc` on a Mujoco task
needs a differentiable reward; the benchmark supplies a proxy (forward velocity minus control cost)
since only its cost matters.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import statistics
import sys
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from arc_jax.algorithms import get_algorithm
from arc_jax.config import TrainConfig
from arc_jax.demos import Demos
from arc_jax.loop import Trainer
from benchmarks import device_fields

ALGOS = ("sac", "sarc", "gail", "arc_gail")
RESULTS_DIR = os.path.join(os.path.dirname(__file__), "results")


# -- environment and data ----------------------------------------------------------------------
def bench_spec(env: str, backend: str = "mjx"):
    """The env's `EnvSpec`, with a proxy differentiable reward where the env has none (for `sarc`)."""
    try:
        from envs.registry import make_env

        spec = make_env(env, backend=backend)
    except ImportError:  # envs/brax_tasks.py not there yet: Brax's env as is
        import brax.envs

        from envs.registry import EnvSpec

        spec = EnvSpec(env, brax.envs.get_environment(env, backend=backend), 1000, "mujoco")
    if spec.reward_fn is None:
        spec = dataclasses.replace(spec, reward_fn=_proxy_reward)
    return spec


def _proxy_reward(obs: jax.Array, action: jax.Array) -> jax.Array:
    """A smooth stand-in for a locomotion reward, r(obs [B, o], action [B, a]) -> [B].

    Brax's Mujoco observations hold qpos[1:] then qvel; the reward's exact form does not change the
    cost of a SARC step, only that it is a differentiable function of (obs, action).
    """
    return obs[..., min(5, obs.shape[-1] - 1)] - 1e-3 * jnp.sum(jnp.square(action), axis=-1) + 1.0


def synthetic_demos(spec, episodes: int = 1, horizon: int = 1000, seed: int = 0) -> Demos:
    """Random expert data of the env's shapes (obs ~ N(0, 1), actions ~ U[-1, 1])."""
    rng = np.random.default_rng(seed)
    o, a = spec.obs_size, spec.action_size
    obs = rng.normal(size=(episodes, horizon, o)).astype(np.float32)
    return Demos(
        obs=obs,
        actions=rng.uniform(-1, 1, size=(episodes, horizon, a)).astype(np.float32),
        next_obs=np.roll(obs, -1, axis=1),
        dones=np.zeros((episodes, horizon), np.float32),
        returns=np.zeros((episodes,), np.float32),
        lengths=np.full((episodes,), horizon, np.int32),
        metadata={"env": spec.name, "source": "synthetic (benchmark)"},
    )


# -- settings --------------------------------------------------------------------------------
def algo_config(
    algo: str,
    *,
    num_envs: int,
    train_every: int,
    loops: int,
    batch_size: int = 256,
    hidden: tuple[int, ...] = (256, 256),
    replay_size: int = 200_000,
    learn_alpha: bool = False,
    critic_steps: int | None = None,
    env: str = "hopper",
) -> TrainConfig:
    """`algo`'s settings as the CLI composes them for `env` (experiments/conf: the algo file's learning
    rates, alpha, reward scale and critic steps; the env file's per-family overrides), at the given
    schedule and sizes; the warm-up acts with the policy, so it times the real acting path. The
    evaluation stays apart (eval_along off): the timed chunks train only, as the peers' do."""
    from experiments.run import compose

    cfg = compose([f"env={env}", f"algo={algo}", "run_dir=/tmp/throughput-bench"]).config
    return cfg.replace(
        num_envs=num_envs,
        train_every=train_every,
        loops=loops,
        min_steps=train_every,
        replay_size=max(replay_size, train_every),
        batch_size=batch_size,
        random_warmup=False,
        hidden=tuple(hidden),
        learn_alpha=learn_alpha,
        critic_steps=critic_steps or cfg.critic_steps,
        expert_episodes=1,
        eval_along=False,
    )


def paper_schedule(num_envs: int, updates_per_env_step: float = 0.1, min_train_every: int = 1000) -> tuple[int, int]:
    """(train_every, loops) for `num_envs` envs at the paper's ratio of agent steps to env steps.

    The paper trains every 1000 steps for 100 loops; with many envs the iteration grows to a whole
    number of vectorised steps and the loops with it, keeping the ratio.
    """
    train_every = num_envs * max(1, -(-min_train_every // num_envs))
    return train_every, max(1, round(train_every * updates_per_env_step))


# -- device facts ------------------------------------------------------------------------------
def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def device_info() -> dict:
    """The device, the library versions and the host, printed and stored with every result."""
    info = {
        "platform": jax.devices()[0].platform,
        **device_fields(),
        "device_count": jax.device_count(),
        "python": platform.python_version(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
    }
    for name in ("jaxlib", "flax", "optax", "brax", "mujoco"):
        try:
            info[name] = __import__(name).__version__
        except (ImportError, AttributeError):
            pass
    return info


def peak_memory() -> dict:
    """Peak device memory in bytes (the process's high-water mark; GPU only) and the host's max RSS."""
    out = {"host_max_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}
    try:
        stats = jax.devices()[0].memory_stats() or {}
    except Exception:  # CPU devices raise or return None depending on the jax version
        stats = {}
    if "peak_bytes_in_use" in stats:
        out["device_peak_bytes"] = int(stats["peak_bytes_in_use"])
        out["device_bytes_in_use"] = int(stats.get("bytes_in_use", 0))
    return out


def state_bytes(tree) -> int:
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(tree) if hasattr(x, "dtype")))


# -- timing ------------------------------------------------------------------------------------
def _timed(fn, state, starts: Sequence[int]):
    """fn(state, first) at each of `starts`: the first call compiles (if needed) and runs, the rest
    are timed; returns (state, first_s, [steady_s])."""
    times = []
    for first_iteration in starts:
        t = time.perf_counter()
        state = jax.block_until_ready(fn(state, first_iteration)[0])
        times.append(time.perf_counter() - t)
    return state, times[0], times[1:]


def measure(
    spec,
    cfg: TrainConfig,
    *,
    seeds: int = 1,
    iterations: int = 2,
    repeats: int = 3,
    act: bool = True,
    demos: Demos | None = None,
) -> dict:
    """Time one algorithm's compiled chunk; rates are per seed unless named `_all_seeds`."""
    algo = get_algorithm(cfg.algo)
    if algo.imitation and demos is None:
        demos = synthetic_demos(spec)
    # Chunks of `iterations`; with `act`, the first repeats + 1 of them are warm-up (acting only).
    warm_chunks = repeats + 1 if act else 0
    per_chunk = iterations * cfg.train_every
    cfg = cfg.replace(
        min_steps=max(cfg.train_every, warm_chunks * per_chunk),
        eval_every=per_chunk,
        total_steps=(warm_chunks + repeats + 2) * per_chunk,
        replay_size=max(cfg.replay_size, warm_chunks * per_chunk),
    )
    trainer = Trainer(spec, cfg, demos)
    chunk = lambda s, first: trainer.chunk(s, first, first + iterations)
    starts = [k * iterations for k in range(warm_chunks + repeats + 2)]
    t = time.perf_counter()
    state = jax.block_until_ready(trainer.init(list(range(seeds))))
    init_s = time.perf_counter() - t

    result: dict = {"algo": cfg.algo, "env": spec.name, "seeds": seeds, "iterations": iterations, "init_s": init_s}
    env_steps = iterations * cfg.train_every  # per seed, per chunk
    agent_steps = iterations * cfg.loops
    critic_updates = agent_steps * cfg.critic_steps
    disc_steps = agent_steps if trainer.disc is not None else 0

    if act:  # acting only; it also fills the buffer (a training chunk fills its own otherwise)
        state, first, times = _timed(chunk, state, starts[:warm_chunks])
        t_act = statistics.median(times)
        result.update(act_s=t_act, act_compile_s=max(0.0, first - t_act), act_env_steps_per_s=env_steps / t_act)
    # The first training chunk also runs the discriminator's pre-training: it is not timed.
    state, first, times = _timed(chunk, state, starts[warm_chunks:-1])
    t_train = statistics.median(times)
    result.update(
        train_s=t_train,
        train_s_all=times,
        compile_s=trainer.compile_s,  # XLA compilation of the chunk (and init), measured apart
        env_steps_per_s=env_steps / t_train,
        env_steps_per_s_all_seeds=seeds * env_steps / t_train,
        agent_steps_per_s=agent_steps / t_train,
        critic_steps_per_s=critic_updates / t_train,
        grad_steps_per_s=(critic_updates + agent_steps + disc_steps) / t_train,
        per_seed_s=t_train / seeds,
        counts={"env_steps": env_steps, "agent_steps": agent_steps, "critic_steps": critic_updates,
                "actor_steps": agent_steps, "disc_steps": disc_steps},
    )
    if act:
        # The learning share of the loop; it bounds the cost of one critic step (actor and disc
        # steps included, so it is an upper bound for SAC and close to exact for SARC's 10:1).
        t_learn = max(t_train - result["act_s"], 1e-9)
        result.update(
            learn_s=t_learn,
            learn_agent_steps_per_s=agent_steps / t_learn,
            learn_critic_steps_per_s=critic_updates / t_learn,
            us_per_critic_step=1e6 * t_learn / critic_updates,
        )
    result["state_bytes"] = state_bytes(state)
    result["finite"] = bool(np.all(jax.device_get(chunk(state, starts[-1])[1]["finite"])))
    result["programs"] = trainer.programs
    result["trace_count"] = trainer.trace_count
    result["memory"] = peak_memory()
    result["config"] = cfg.to_dict()
    return result


# -- output --------------------------------------------------------------------------------------
def write_json(path: str, payload: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(payload, f, indent=1, default=str)
    print(f"wrote {path}")


def print_header(info: dict, settings: dict) -> None:
    print(f"device: {info['device']} ({info['platform']}), jax {info['jax']}, cpu: {info['cpu']} x{info['cpu_count']}")
    print("settings: " + ", ".join(f"{k}={v}" for k, v in settings.items()))


def print_table(rows: Sequence[dict], keys: Sequence[str]) -> None:
    """A plain fixed-width table of the given keys (floats to 3 significant digits)."""

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1e5 else f"{v:.0f}"
        return str(v)

    cells = [[fmt(r.get(k, "")) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    print("  ".join(k.rjust(w) for k, w in zip(keys, widths, strict=True)))
    for c in cells:
        print("  ".join(v.rjust(w) for v, w in zip(c, widths, strict=True)))


TABLE_KEYS = ("algo", "env_steps_per_s", "act_env_steps_per_s", "agent_steps_per_s", "critic_steps_per_s",
              "us_per_critic_step", "compile_s", "act_compile_s")


def goals(rows: Sequence[dict]) -> dict:
    """SARC's cost per critic step relative to SAC's (goal <= 1.3), where both were timed."""
    by = {r["algo"]: r for r in rows}
    out = {}
    for sarc, sac in (("sarc", "sac"), ("arc_gail", "gail")):
        if sarc in by and sac in by and "us_per_critic_step" in by[sarc] and "us_per_critic_step" in by[sac]:
            out[f"{sarc}/{sac}_cost_per_critic_step"] = by[sarc]["us_per_critic_step"] / by[sac]["us_per_critic_step"]
        if sarc in by and sac in by:  # the loop as a whole, no subtraction: a cross-check
            out[f"{sarc}/{sac}_loop_cost_per_critic_step"] = (
                by[sac]["critic_steps_per_s"] / by[sarc]["critic_steps_per_s"]
            )
    return out


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--backend", default="mjx")
    p.add_argument("--algos", nargs="+", default=list(ALGOS), choices=ALGOS)
    p.add_argument("--num-envs", type=int, default=None, help="default 128 (quick: 8)")
    p.add_argument("--train-every", type=int, default=None, help="default: the paper's ratio (paper_schedule)")
    p.add_argument("--loops", type=int, default=None)
    p.add_argument("--iterations", type=int, default=None, help="iterations per timed chunk (default 2)")
    p.add_argument("--repeats", type=int, default=None, help="timed chunks after the compiling one (default 3)")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--replay-size", type=int, default=None)
    p.add_argument("--act-for", nargs="*", default=None,
                   help="algos also timed acting-only (default: all; on a budget: sac sarc)")
    p.add_argument("--quick", action="store_true", help="a small CPU budget")
    p.add_argument("--out", default=None, help="JSON path (default benchmarks/results/throughput_<platform>.json)")
    args = p.parse_args(argv)

    num_envs = args.num_envs or (8 if args.quick else 128)
    if args.train_every is None:
        train_every, loops = paper_schedule(num_envs, min_train_every=80 if args.quick else 1000)
    else:
        train_every, loops = args.train_every, args.loops or max(1, args.train_every // 10)
    loops = args.loops or loops
    iterations = args.iterations or (1 if args.quick else 2)
    repeats = args.repeats or (2 if args.quick else 3)
    replay = args.replay_size or (10_000 if args.quick else 200_000)
    act_for = set(args.algos if args.act_for is None else args.act_for)

    info = device_info()
    settings = dict(env=args.env, backend=args.backend, num_envs=num_envs, train_every=train_every, loops=loops,
                    iterations=iterations, repeats=repeats, seeds=args.seeds, batch=256, hidden=(256, 256),
                    replay_size=replay)
    print_header(info, settings)
    spec = bench_spec(args.env, args.backend)
    rows = []
    for algo in args.algos:
        cfg = algo_config(algo, num_envs=num_envs, train_every=train_every, loops=loops, replay_size=replay,
                          env=args.env)
        r = measure(spec, cfg, seeds=args.seeds, iterations=iterations, repeats=repeats, act=algo in act_for)
        rows.append(r)
        print_table([r], TABLE_KEYS)
        sys.stdout.flush()
    payload = {"benchmark": "throughput", "command": " ".join(sys.argv), "device": info, "settings": settings,
               "results": rows, "goals": goals(rows)}
    print()
    print_table(rows, TABLE_KEYS)
    for k, v in payload["goals"].items():
        print(f"{k}: {v:.2f}")
    write_json(args.out or os.path.join(RESULTS_DIR, f"throughput_{info['platform']}.json"), payload)
    return payload


if __name__ == "__main__":
    main()
