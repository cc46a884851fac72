"""Our SAC beside Brax's SAC (`brax.training.agents.sac`) and rejax's SAC, same process, same device.

    python -m benchmarks.peers --env hopper --num-envs 128 --updates 8 --steps 131072
    python -m benchmarks.peers --quick                                  # CPU budget
    python -m benchmarks.peers --physics env                            # one physics setting only

Matched settings: the env (Brax's, same backend), networks (256, 256) relu for actor and twin critics,
batch 256, learned temperature (both peers learn it), learning rate 3e-4, gamma 0.99, polyak 0.995,
and the ratio of gradient updates to env steps: the peers take `--updates` updates after every
vectorised step of `--num-envs` envs; ours takes `updates * k` agent steps after `num_envs * k` env
steps (k = `--k`, default 10), the same ratio in bigger pieces. What is timed, for each: env steps/s
of training after compilation (updates included), the median over repeats.

Physics (`--physics`, default both, MJX only): `brax` steps every peer with Brax's own solver options;
`env` with the env file's `physics:` (experiments/conf/env/<env>.yaml), the experiments' default. Both
are resolved by the CLI's compose (what `experiments.run env=<env> physics=<setting>` steps with) and
set by `envs.brax_tasks.make_brax_env`: ours steps its env; each peer gets that env's Brax env
(`.unwrapped`: no action clipping, which their tanh policies never need). Each row records the setting
and the solver options read back from the env objects the peer steps (for Brax, the wrapped envs its
trainer builds, through `wrap_env_fn`); a peer stepping other options than the setting's is an error.

- Brax: `train()` itself, its per-epoch `training/sps` (measured by Brax after compilation of the
  epoch, evaluation excluded); the first epoch holds the compile and is dropped. brax 0.14.2's trainer
  calls `jax.device_put_replicated`, removed in jax 0.10; a replacement with the same meaning (one
  copy per device, sharded along a new leading axis) is installed before the import when jax lacks it.
- rejax 0.1.3 (with gymnax 0.0.9): `SAC.create(env=...)` with the env rejax's `"brax/<env>"` would
  build (Brax's env in `brax.envs.create`'s wrappers, in rejax's `Brax2GymnaxEnv`) around the
  setting's env, then our own jitted `fori_loop` over `algo.train_iteration` (rejax's `train` would
  add 128-episode evaluations), timed like ours. rejax's SAC has a single learning rate, so all three
  use 3e-4. Where rejax is not installed, or does not import, one line says so and the peer is skipped.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import os
import statistics
import sys
import time
import traceback
from collections.abc import Sequence

import jax

from benchmarks.plot import solver_text
from benchmarks.throughput import (
    RESULTS_DIR,
    algo_config,
    device_info,
    measure,
    print_header,
    print_table,
    write_json,
)
from envs.brax_tasks import brax_physics, check_physics, install_device_put_replicated, make_brax_env, physics_of

LR = 3e-4
HIDDEN = (256, 256)
PEERS = ("ours", "brax", "rejax")
PHYSICS = ("brax", "env")  # --physics: Brax's own solver options, or the env file's


# -- physics -------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Physics:
    """One `--physics` setting resolved for an env and backend."""

    setting: str  # "brax" or "env"
    options: dict | None  # what `make_brax_env(physics=...)` takes (None: Brax's own)
    expected: dict | None  # the full solver options every peer must step with (None off MJX)


def resolve_physics(env_name: str, backend: str, setting: str) -> Physics:
    """The solver options `python -m experiments.run env=<env_name> backend=<backend> physics=<setting>`
    steps with (the CLI's compose decides, as for a run), and the full set a stepped env must show."""
    from arc_jax.runs import solver_options
    from experiments.run import compose

    run = compose([f"env={env_name}", "algo=sac", f"backend={backend}", f"physics={setting}",
                   "run_dir=/tmp/peers-bench"])
    options = solver_options(run.physics)
    if backend != "mjx":
        return Physics(setting, None, None)
    # Brax's own options with the setting's on top: independent of how make_brax_env applies them.
    return Physics(setting, options, {**brax_physics(env_name), **(check_physics(options) or {})})


def peer_env(env_name: str, backend: str, physics: Physics):
    """Brax's env for the peers, with the setting's solver options (`make_brax_env`, as ours), without
    our action clipping (`.unwrapped`: the PipelineEnv whose system was set)."""
    return make_brax_env(env_name, backend, physics.options).unwrapped


def stepped_solver(peer: str, envs: Sequence, physics: Physics) -> dict | None:
    """The solver options the Brax envs `envs` (wrapped or not) step with, read from their systems.

    Raises RuntimeError unless there is at least one and every one has `physics.expected`.
    """
    if physics.expected is None:
        return None
    seen = [physics_of(env) for env in envs]
    wrong = [s for s in seen if s != physics.expected]
    if not seen or wrong:
        raise RuntimeError(f"{peer} steps with {wrong or 'no env'}, not physics={physics.setting}'s {physics.expected}")
    return seen[0]


# -- Brax ----------------------------------------------------------------------------------------
def bench_brax(env_name: str, backend: str, physics: Physics, num_envs: int, updates: int, steps: int,
               repeats: int, replay_size: int, prefill: int) -> dict:
    import brax.envs

    shim = install_device_put_replicated()
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac_train

    stepped: list = []  # the envs the trainer steps (training, evaluation), as it wraps them

    def wrap(env, **kwargs):
        wrapped = brax.envs.training.wrap(env, **kwargs)  # Brax's own wrapping, unchanged
        stepped_solver("brax", [wrapped], physics)  # a wrong setting fails here, before any compile
        stepped.append(wrapped)
        return wrapped

    epochs: list[dict] = []
    num_evals = repeats + 2  # an initial eval, one compiling epoch, `repeats` timed epochs
    t0 = time.perf_counter()
    sac_train.train(
        environment=peer_env(env_name, backend, physics),
        wrap_env_fn=wrap,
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
        "solver_options": stepped_solver("brax", stepped, physics),
        "stepped_envs": len(stepped),
        "env_steps_per_s": steady,
        "env_steps_per_s_all": sps,
        "compile_s": max(0.0, epoch_steps / sps[0] - epoch_steps / steady),
        "wall_s": wall,
        "shim_device_put_replicated": shim,
    }


# -- rejax ---------------------------------------------------------------------------------------
def bench_rejax(env_name: str, backend: str, physics: Physics, num_envs: int, updates: int, steps: int,
                repeats: int, replay_size: int, prefill: int) -> dict:
    import brax.envs
    import rejax
    from rejax.compat.brax2gymnax import Brax2GymnaxEnv

    # What rejax's `create("brax/<env>", backend=...)` builds (brax.envs.create: a 1000-step episode,
    # auto-reset), around the setting's env.
    wrapped = brax.envs.training.AutoResetWrapper(brax.envs.training.EpisodeWrapper(
        peer_env(env_name, backend, physics), 1000, 1))
    env = Brax2GymnaxEnv(wrapped)
    sac_cls = rejax.get_algo("sac")
    algo = sac_cls.create(
        env=env,
        env_params=env.default_params,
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
    solver = stepped_solver("rejax", [algo.env.env], physics)  # the Brax env inside the algorithm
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
    return {"peer": "rejax", "solver_options": solver, "env_steps_per_s": iterations * num_envs / steady,
            "train_s_all": times, "compile_s": max(0.0, first - steady),
            "version": getattr(rejax, "__version__", "0.1.3")}


# -- ours ----------------------------------------------------------------------------------------
def bench_ours(env_name: str, backend: str, physics: Physics, num_envs: int, updates: int, steps: int,
               repeats: int, replay_size: int, k: int) -> dict:
    from envs.registry import make_env

    # SAC needs no differentiable reward, so the env's spec as the CLI builds it (no proxy reward).
    spec = make_env(env_name, backend=backend, physics=physics.options)
    solver = stepped_solver("ours", [spec.env], physics)  # the env the trainer steps
    train_every, loops = num_envs * k, updates * k
    cfg = algo_config("sac", num_envs=num_envs, train_every=train_every, loops=loops, replay_size=replay_size,
                      learn_alpha=True, env=env_name)
    cfg = cfg.replace(actor_lr=LR, critic_lr=LR, hidden=HIDDEN)
    r = measure(spec, cfg, iterations=max(1, steps // train_every), repeats=repeats, act=False)
    keep = ("env_steps_per_s", "train_s_all", "compile_s", "critic_steps_per_s")
    return {"peer": "ours", "solver_options": solver, **{key: r[key] for key in keep}, "train_every": train_every,
            "loops": loops}


def _rejax_missing() -> str | None:
    """Why the rejax peer cannot run (None: it can)."""
    if importlib.util.find_spec("rejax") is None:
        return "not installed (pip install rejax==0.1.3 gymnax==0.0.9)"
    try:
        import rejax.compat.brax2gymnax  # noqa: F401  (imports rejax, gymnax, distrax, brax)
    except Exception as e:  # a missing or clashing dependency (gymnax 1.x, an old tensorflow-probability)
        return f"does not import ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
    return None


BENCH = {"ours": bench_ours, "brax": bench_brax, "rejax": bench_rejax}
TABLE_KEYS = ("physics", "solver", "peer", "env_steps_per_s", "compile_s", "error")


def _print_rows(rows: Sequence[dict]) -> None:
    if not rows:
        print("no peer measured")
        return
    print_table([{**r, "solver": solver_text(r.get("solver_options"))} for r in rows], TABLE_KEYS)


def main(argv: Sequence[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--backend", default="mjx")
    p.add_argument("--num-envs", type=int, default=None, help="default 128 (quick: 16)")
    p.add_argument("--updates", type=int, default=None, help="updates per vectorised step (default 8; quick 1)")
    p.add_argument("--steps", type=int, default=None, help="env steps per timed piece (default 65536, quick 4096)")
    p.add_argument("--k", type=int, default=10, help="ours: vectorised steps per iteration")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--peers", nargs="+", default=list(PEERS), choices=PEERS)
    p.add_argument("--physics", nargs="+", default=list(PHYSICS), choices=PHYSICS,
                   help="MJX solver options for every peer: brax (Brax's own), env (the env file's); default both")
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
    physics_settings = list(dict.fromkeys(args.physics))
    if args.backend != "mjx" and physics_settings != ["brax"]:
        print(f"physics: solver options are mjx's; '{args.backend}' steps with its own (measured once, as brax)")
        physics_settings = ["brax"]
    peers = list(dict.fromkeys(args.peers))
    skipped = {}
    if "rejax" in peers and (why := _rejax_missing()):
        skipped["rejax"] = why
        print(f"rejax: {why}; skipping that peer")
        peers.remove("rejax")

    info = device_info()
    resolved = {s: resolve_physics(args.env, args.backend, s) for s in physics_settings}
    settings = dict(env=args.env, backend=args.backend, num_envs=num_envs, updates_per_vector_step=updates,
                    updates_per_env_step=updates / num_envs, steps_per_piece=steps, repeats=repeats, batch=256,
                    hidden=HIDDEN, lr=LR, learned_alpha=True, replay_size=replay, prefill=prefill, ours_k=args.k,
                    physics=physics_settings, physics_options={s: r.expected for s, r in resolved.items()})
    print_header(info, settings)
    out = args.out or os.path.join(RESULTS_DIR, f"peers_{info['platform']}.json")
    rows: list[dict] = []

    def payload() -> dict:
        return {"benchmark": "peers", "command": " ".join(sys.argv), "device": info, "settings": settings,
                "results": rows, "ratios": _ratios(rows), "skipped": skipped,
                "complete": len(rows) == len(peers) * len(physics_settings)}

    for setting in physics_settings:
        physics = resolved[setting]
        for peer in peers:
            sizes = (num_envs, updates, steps, repeats, replay, args.k if peer == "ours" else prefill)
            try:
                r = BENCH[peer](args.env, args.backend, physics, *sizes)
            except Exception as e:  # one peer failing (a version clash) must not lose the others' figures
                traceback.print_exc()
                r = {"peer": peer, "error": f"{type(e).__name__}: {e}"}
            rows.append({"physics": setting, "physics_requested": physics.options, **r})
            _print_rows(rows[-1:])
            sys.stdout.flush()
            # Written after every peer: a run cut short by a time limit keeps the peers that finished.
            write_json(out, payload())
    result = payload()
    if not rows:  # every peer skipped: the file still says so
        write_json(out, result)
    print()
    _print_rows(rows)
    for k_, v in result["ratios"].items():
        print(f"{k_}: {v:.2f}")
    return result


def _ratios(rows: list[dict]) -> dict:
    """ours/<peer> at each physics setting, and what the env file's physics buys each peer (env/brax)."""
    timed = {(r["physics"], r["peer"]): r["env_steps_per_s"] for r in rows if "env_steps_per_s" in r}
    out = {}
    for (setting, peer), sps in timed.items():
        if peer != "ours" and (setting, "ours") in timed:
            out[f"ours/{peer} (physics={setting})"] = timed[setting, "ours"] / sps
    for (setting, peer), sps in timed.items():
        if setting == "env" and ("brax", peer) in timed:
            out[f"{peer}: physics env/brax"] = sps / timed["brax", peer]
    return out


if __name__ == "__main__":
    main()
