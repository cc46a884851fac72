"""Our SAC beside Brax's SAC (`brax.training.agents.sac`) and rejax's SAC, same process, same device.

    python -m benchmarks.peers --env hopper --num-envs 128 --updates 8 --steps 131072
    python -m benchmarks.peers --quick                                  # CPU budget

Matched settings: the env (Brax's, same backend), networks (256, 256) relu for actor and twin critics,
batch 256, learned temperature (both peers learn it), learning rate 3e-4, gamma 0.99, polyak 0.995,
and the ratio of gradient updates to env steps: the peers take `--updates` updates after every
vectorised step of `--num-envs` envs; ours takes `updates * k` agent steps after `num_envs * k` env
steps (k = `--k`, default 10), the same ratio in bigger pieces. What is timed, for each: env steps/s
of training after compilation (updates included), the median over repeats.

- Brax: `train()` itself, its per-epoch `training/sps` (measured by Brax after compilation of the
  epoch, evaluation excluded); the first epoch holds the compile and is dropped. brax 0.14.2's trainer
  calls `jax.device_put_replicated`, removed in jax 0.10; a replacement with the same meaning (one
  copy per device, sharded along a new leading axis) is installed before the import when jax lacks it.
- rejax 0.1.3 (with gymnax 0.0.9): `SAC.create(env="brax/<env>", ...)`, then our own jitted
  `fori_loop` over `algo.train_iteration` (rejax's `train` would add 128-episode evaluations), timed
  like ours. rejax's SAC has a single learning rate, so all three use 3e-4.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import sys
import time
import traceback
from collections.abc import Sequence

import jax
import numpy as np

from benchmarks.throughput import (
    RESULTS_DIR,
    algo_config,
    bench_spec,
    device_info,
    measure,
    print_header,
    print_table,
    write_json,
)

LR = 3e-4
HIDDEN = (256, 256)


def install_device_put_replicated_shim() -> bool:
    """Give jax back `device_put_replicated` for Brax's trainers (jax >= 0.10 removed it)."""
    if hasattr(jax, "device_put_replicated"):
        return False

    def device_put_replicated(x, devices):
        devices = list(devices)
        mesh = jax.sharding.Mesh(np.array(devices), ("r",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("r"))

        def put(a):
            a = np.asarray(a)
            return jax.device_put(np.broadcast_to(a[None], (len(devices),) + a.shape), sharding)

        return jax.tree_util.tree_map(put, x)

    jax.device_put_replicated = device_put_replicated
    return True


# -- Brax ----------------------------------------------------------------------------------------
def bench_brax(env_name: str, backend: str, num_envs: int, updates: int, steps: int, repeats: int,
               replay_size: int, prefill: int) -> dict:
    import brax.envs

    shim = install_device_put_replicated_shim()
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac_train

    epochs: list[dict] = []
    num_evals = repeats + 2  # an initial eval, one compiling epoch, `repeats` timed epochs
    t0 = time.perf_counter()
    sac_train.train(
        environment=brax.envs.get_environment(env_name, backend=backend),
        num_timesteps=prefill + (num_evals - 1) * steps,
        episode_length=1000,
        num_envs=num_envs,
        num_eval_envs=num_envs,
        learning_rate=LR,
        discounting=0.99,
        tau=0.005,
        seed=0,
        batch_size=256,
        num_evals=num_evals,
        normalize_observations=False,
        reward_scaling=1.0,
        min_replay_size=prefill,
        max_replay_size=replay_size,
        grad_updates_per_step=updates,
        network_factory=functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=HIDDEN),
        progress_fn=lambda step, m: epochs.append({k: float(v) for k, v in m.items() if k.startswith("training/")}),
    )
    wall = time.perf_counter() - t0
    sps = [e["training/sps"] for e in epochs if "training/sps" in e]
    steady = statistics.median(sps[1:]) if len(sps) > 1 else sps[0]
    epoch_steps = steps  # Brax rounds an epoch up to whole vectorised steps; sps uses its own count
    return {
        "peer": "brax",
        "env_steps_per_s": steady,
        "env_steps_per_s_all": sps,
        "compile_s": max(0.0, epoch_steps / sps[0] - epoch_steps / steady),
        "wall_s": wall,
        "shim_device_put_replicated": shim,
    }


# -- rejax ---------------------------------------------------------------------------------------
def bench_rejax(env_name: str, backend: str, num_envs: int, updates: int, steps: int, repeats: int,
                replay_size: int, prefill: int) -> dict:
    import rejax

    sac_cls = rejax.get_algo("sac")
    algo = sac_cls.create(
        env=f"brax/{env_name}",
        env_params={"backend": backend},
        num_envs=num_envs,
        num_epochs=updates,  # gradient updates per vectorised env step
        batch_size=256,
        buffer_size=replay_size,
        fill_buffer=prefill,
        learning_rate=LR,
        gamma=0.99,
        polyak=0.995,
        target_update_freq=1,
        hidden_layer_sizes=HIDDEN,
        total_timesteps=steps,
        eval_freq=steps,
        skip_initial_evaluation=True,
    )
    iterations = max(1, steps // num_envs)

    # No donation: rejax's initial state shares buffers (the target critic is the critic), which XLA
    # refuses to donate twice; at these sizes the copy is noise.
    @jax.jit
    def run(algo, ts):
        return jax.lax.fori_loop(0, iterations, lambda _, t: algo.train_iteration(t), ts)

    ts = algo.init_state(jax.random.PRNGKey(0))
    # The first call compiles and fills the buffer (the prefill steps skip the updates).
    t = time.perf_counter()
    ts = jax.block_until_ready(run(algo, ts))
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        ts = jax.block_until_ready(run(algo, ts))
        times.append(time.perf_counter() - t)
    steady = statistics.median(times)
    return {"peer": "rejax", "env_steps_per_s": iterations * num_envs / steady, "train_s_all": times,
            "compile_s": max(0.0, first - steady), "version": getattr(rejax, "__version__", "0.1.3")}


# -- ours ----------------------------------------------------------------------------------------
def bench_ours(env_name: str, backend: str, num_envs: int, updates: int, steps: int, repeats: int,
               replay_size: int, k: int) -> dict:
    spec = bench_spec(env_name, backend)
    train_every, loops = num_envs * k, updates * k
    cfg = algo_config("sac", num_envs=num_envs, train_every=train_every, loops=loops, replay_size=replay_size,
                      learn_alpha=True, env=env_name)
    cfg = cfg.replace(actor_lr=LR, critic_lr=LR, hidden=HIDDEN)
    r = measure(spec, cfg, iterations=max(1, steps // train_every), repeats=repeats, act=False)
    keep = ("env_steps_per_s", "train_s_all", "compile_s", "critic_steps_per_s")
    return {"peer": "ours", **{key: r[key] for key in keep}, "train_every": train_every, "loops": loops}


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--backend", default="mjx")
    p.add_argument("--num-envs", type=int, default=None, help="default 128 (quick: 16)")
    p.add_argument("--updates", type=int, default=None, help="updates per vectorised step (default 8; quick 1)")
    p.add_argument("--steps", type=int, default=None, help="env steps per timed piece (default 65536, quick 4096)")
    p.add_argument("--k", type=int, default=10, help="ours: vectorised steps per iteration")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--peers", nargs="+", default=["ours", "brax", "rejax"], choices=["ours", "brax", "rejax"])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)

    num_envs = args.num_envs or (16 if args.quick else 128)
    updates = args.updates or (1 if args.quick else 8)
    steps = args.steps or (4096 if args.quick else 65536)
    steps = num_envs * args.k * max(1, steps // (num_envs * args.k))  # whole iterations of ours
    repeats = args.repeats or (2 if args.quick else 3)
    replay = 100_000 if args.quick else 200_000
    prefill = max(1024, 2 * num_envs)

    info = device_info()
    settings = dict(env=args.env, backend=args.backend, num_envs=num_envs, updates_per_vector_step=updates,
                    updates_per_env_step=updates / num_envs, steps_per_piece=steps, repeats=repeats, batch=256,
                    hidden=HIDDEN, lr=LR, learned_alpha=True, replay_size=replay, prefill=prefill, ours_k=args.k)
    print_header(info, settings)
    out = args.out or os.path.join(RESULTS_DIR, f"peers_{info['platform']}.json")
    rows: list[dict] = []
    for peer in args.peers:
        try:
            if peer == "ours":
                r = bench_ours(args.env, args.backend, num_envs, updates, steps, repeats, replay, args.k)
            elif peer == "brax":
                r = bench_brax(args.env, args.backend, num_envs, updates, steps, repeats, replay, prefill)
            else:
                r = bench_rejax(args.env, args.backend, num_envs, updates, steps, repeats, replay, prefill)
        except Exception as e:  # one peer failing (a version clash) must not lose the others' figures
            traceback.print_exc()
            r = {"peer": peer, "error": f"{type(e).__name__}: {e}"}
        rows.append(r)
        print_table([r], ("peer", "env_steps_per_s", "compile_s"))
        sys.stdout.flush()
        # Written after every peer: a run cut short by a time limit keeps the peers that finished.
        payload = {"benchmark": "peers", "command": " ".join(sys.argv), "device": info, "settings": settings,
                   "results": rows, "ratios": _ratios(rows), "complete": len(rows) == len(args.peers)}
        write_json(out, payload)
    print()
    print_table(rows, ("peer", "env_steps_per_s", "compile_s"))
    for k_, v in payload["ratios"].items():
        print(f"{k_}: {v:.2f}")
    return payload


def _ratios(rows: list[dict]) -> dict:
    ours = next((r for r in rows if r["peer"] == "ours" and "env_steps_per_s" in r), None)
    if ours is None:
        return {}
    return {f"ours/{r['peer']}": ours["env_steps_per_s"] / r["env_steps_per_s"]
            for r in rows if r["peer"] != "ours" and "env_steps_per_s" in r}


if __name__ == "__main__":
    main()
