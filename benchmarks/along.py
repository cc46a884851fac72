"""The evaluation along the chunks against the separate rollout: the same returns, and the programs'
trace and compile seconds.

    python -m benchmarks.along --env hopper --algo arc_gail --seeds 5 --compile-only [--brax-reset]
    python -m benchmarks.along --env hopper --seeds 2 --chunks 2 --set episode_length=30 num_envs=4 \
        train_every=20 eval_every=400 total_steps=800 min_steps=100 loops=2 eval_episodes=4 hidden=[32,32]

Both trainers are the CLI's (`experiments.run.compose`, then `eval_along=true` / `false`). Compile: each
program `jit(vmap(...)).lower(...)` then `.compile()`, timed apart, with its StableHLO's line count;
`--brax-reset` builds the Mujoco tasks' resets with Brax's own MJX init (MuJoCo's full forward pass)
instead of `envs.brax_tasks.kinematic_init`, the same trajectories (`tests/test_envs.py`).
Returns: `--chunks` chunks of both; after each, the largest difference between the along chunk's
`eval_returns` (the state it started from) and `Trainer.evaluate` of the apart trainer's state at that
point with the same key, and the largest difference of the two trainers' actor parameters.
"""

from __future__ import annotations

import argparse
import functools
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import device_fields
from envs.spec import BRAX_TASKS


def trainer(env: str, algo: str, seeds: int, along: bool, settings: list[str]):
    from arc_jax.runs import prepare
    from experiments.run import compose

    run = compose([f"env={env}", f"algo={algo}", f"seeds={seeds}", "run_dir=/tmp/along-bench", *settings,
                   f"eval_along={str(along).lower()}"])
    return prepare(run)[2]


def compile_seconds(t, seeds: int) -> dict:
    """Trace and compile seconds of each program the run needs."""
    from arc_jax.build import init_state

    def timed(fn, *args):
        start = time.perf_counter()
        lowered = fn.lower(*args)
        traced = time.perf_counter()
        compiled = lowered.compile()
        return compiled, {"trace_s": round(traced - start, 2), "compile_s": round(time.perf_counter() - traced, 2),
                          "stablehlo_lines": lowered.as_text().count("\n")}

    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(seeds)])
    ids = jnp.zeros((seeds,), jnp.int32)
    init, out = timed(jax.jit(jax.vmap(functools.partial(init_state, t.parts))), keys, ids)
    programs = {"init": out}
    state = init(keys, ids)
    chunk = jax.jit(jax.vmap(t._chunk_one, in_axes=(0, None, None, None)), donate_argnums=0)
    programs["chunk"] = timed(chunk, state, jnp.int32(0), jnp.int32(1), jax.random.PRNGKey(0))[1]
    if not t.evaluates_along:
        programs["evaluate"] = timed(jax.jit(jax.vmap(t._evaluate_one, in_axes=(0, None))), state,
                                     jax.random.PRNGKey(0))[1]
    total = sum(p["trace_s"] + p["compile_s"] for p in programs.values())
    return {"programs": programs, "total_s": round(total, 2)}


def compare(along, apart, seeds: int, chunks: int) -> list[dict]:
    s_along, s_apart = along.init(list(range(seeds))), apart.init(list(range(seeds)))
    key, rows = jax.random.PRNGKey(0), []
    for first, stop in along.schedule.chunks(0)[:chunks]:
        k = jax.random.fold_in(key, first)
        expected = np.asarray(apart.evaluate(s_apart, k)["returns"])
        s_along, metrics = along.chunk(s_along, first, stop, k)
        s_apart, _ = apart.chunk(s_apart, first, stop)
        got = np.asarray(metrics["eval_returns"])
        leaves = [jax.tree_util.tree_leaves(s.agent.actor_params) for s in (s_along, s_apart)]
        actor = max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(*leaves, strict=True))
        rows.append({"first": first, "returns_along": got.mean(-1).tolist(),
                     "returns_apart": expected.mean(-1).tolist(),
                     "max_abs_return_diff": float(np.abs(got - expected).max()), "max_abs_actor_diff": actor})
        print(rows[-1], flush=True)
    return rows


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="hopper")
    p.add_argument("--algo", default="arc_gail")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--chunks", type=int, default=2)
    p.add_argument("--compile-only", action="store_true")
    p.add_argument("--brax-reset", action="store_true", help="Brax's MJX reset (its full forward pass), not ours")
    p.add_argument("--set", nargs="*", default=[], help="key=value settings for both trainers")
    p.add_argument("--out")
    args = p.parse_args(argv)
    if args.brax_reset and args.env not in BRAX_TASKS:
        raise SystemExit(f"--brax-reset applies to the Mujoco tasks on MJX ({', '.join(BRAX_TASKS)}), not {args.env}")
    along, apart = (trainer(args.env, args.algo, args.seeds, flag, args.set) for flag in (True, False))
    if args.brax_reset:
        for t in (along, apart):
            env = t.parts.env.unwrapped
            if "pipeline_init" not in vars(env):
                raise SystemExit(f"--brax-reset applies to the MJX backend only, not {t.parts.spec.info['backend']}")
            del env.pipeline_init  # back to Brax's PipelineEnv.pipeline_init
    if not along.evaluates_along:
        raise SystemExit(f"eval_along does not apply here: a chunk holds {along.schedule.chunk_iterations} iterations "
                         f"of {along.cfg.train_every // along.cfg.num_envs} steps per env, an episode "
                         f"{along.episode_length}; raise eval_every")
    out = {"benchmark": "along", "env": args.env, "algo": args.algo, "seeds": args.seeds, "settings": args.set,
           "reset": "brax" if args.brax_reset else "kinematic", **device_fields()}
    if args.compile_only:
        out["along"] = compile_seconds(along, args.seeds)
        out["apart"] = compile_seconds(apart, args.seeds)
        print(json.dumps({k: out[k] for k in ("along", "apart")}))
    else:
        out["chunks"] = compare(along, apart, args.seeds, args.chunks)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
