"""PPO experts for the Mujoco tasks, trained with Brax's PPO trainer on the true reward.

    python -m experiments.expert env=ant trainer=ppo [total_steps=50000000] [num_envs=4096] [seed=0]
        [time_budget_s=S] [resume=true] [run_dir=runs/expert-ant-ppo] [episodes=16] [out=PATH] [policy_out=PATH]
    python -m experiments.expert from_run=runs/expert-ant-ppo [episodes=16] [out=PATH] [policy_out=PATH]

Ours, where the paper's experts are SAC: on Brax's ant our SAC settles on standing still (only the
feet collide with the floor, so a folded leg ends the episode; docs/EXPERTS.md), while Brax's PPO
with its tuned ant settings (`PPO_SCHEDULE`) is what Brax's training colab trains this task with.
The env is the one the imitation runs step (the env file's `physics:`).

Brax's policy is an MLP (swish, hidden (32,) * 4) on the observation normalised by its running mean
and std; the first half of its last layer's outputs is the tanh-normal's location, and the deterministic action
is tanh(location). That is the exported policy format (`arc_jax.bridge.policy`) exactly: the hidden
layers, the location's columns of the last layer, obs_mean and obs_std (`policy_layers`). Brax's
scale is a softplus of the other half, which our Actor's log_std head does not express, so the demos
are rollouts of the deterministic policy.

The run folder holds metrics.jsonl (one line per evaluation: env steps, Brax's deterministic
evaluation return, wall clock) and the networks after every evaluation (`params_<env steps>.pkl`,
written atomically, the last two kept; a damaged one falls back to the one before). A run stopped by
`time_budget_s` or killed resumes from them (`resume=true`: the networks and the normaliser come
back, the optimiser's moments start afresh) and is exported by `from_run=`.
"""

from __future__ import annotations

import glob
import json
import os
import pickle
import time

import jax
import numpy as np

from arc_jax.checkpoint import write_json_atomic
from arc_jax.demos import save_demos
from arc_jax.evaluate import rollout
from arc_jax.export import export_actor, jax_policy
from envs.spec import DEMO_DIR
from experiments.mujoco_expert import EXPERT_DIR, record_best_first

RUN_FILE, METRICS_FILE, RESULTS_FILE = "ppo_run.json", "metrics.jsonl", "results.json"
# Brax's training colab's ant settings for its ppo.train; num_evals 21: an evaluation every 2.5M env steps.
PPO_SCHEDULE = {
    "total_steps": 50_000_000,
    "num_envs": 4096,
    "batch_size": 2048,
    "num_minibatches": 32,
    "unroll_length": 5,
    "num_updates_per_batch": 4,
    "learning_rate": 3e-4,
    "entropy_cost": 1e-2,
    "discounting": 0.97,
    "reward_scaling": 10.0,
    "num_evals": 21,
    "num_eval_envs": 128,
    "seed": 0,
}
SETTINGS = (*PPO_SCHEDULE, "time_budget_s", "resume", "run_dir")
ACTIVATION = "swish"  # Brax's PPO networks' default
KEEP = 2


class _BudgetReached(Exception):
    """Raised from Brax's progress callback once the time budget has passed (the networks are saved)."""


def ppo_networks(obs_size: int, action_size: int):
    """Brax's PPO networks as `ppo.train` builds them here (its default network_factory and sizes, the
    observation normaliser)."""
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks_lib

    return ppo_networks_lib.make_ppo_networks(
        obs_size, action_size, preprocess_observations_fn=running_statistics.normalize
    )


def policy_layers(params, action_size: int) -> tuple[dict, np.ndarray, np.ndarray]:
    """Brax PPO params (normaliser, policy, value) -> (our Actor's deterministic-path tree, obs_mean, obs_std).

    The tree is {'params': {'MLP_0': {'Dense_i': {kernel, bias}}, 'mean': {kernel [h, a], bias [a]}}}, what
    `arc_jax.export.actor_layers` reads; the mean head is the location half of Brax's last layer.
    """
    normaliser, policy = params[0], params[1]["params"]
    names = sorted(policy, key=lambda name: int(name.rsplit("_", 1)[1]))  # hidden_0 ... hidden_L
    *hidden, last = (policy[name] for name in names)
    as_np = lambda layer: {k: np.asarray(layer[k], np.float32) for k in ("kernel", "bias")}
    if last["kernel"].shape[1] != 2 * action_size:
        raise ValueError(f"Brax's last policy layer has {last['kernel'].shape[1]} outputs, not 2 x {action_size}")
    tree = {
        "params": {
            "MLP_0": {f"Dense_{i}": as_np(layer) for i, layer in enumerate(hidden)},
            "mean": {"kernel": np.asarray(last["kernel"][:, :action_size], np.float32),
                     "bias": np.asarray(last["bias"][:action_size], np.float32)},
        }
    }
    return tree, np.asarray(normaliser.mean, np.float32), np.asarray(normaliser.std, np.float32)


def train_ppo_expert(
    env: str,
    overrides: dict | None = None,
    episodes: int = 16,
    demo_out: str | None = None,
    policy_out: str | None = None,
) -> dict:
    """Train (or resume) with Brax's PPO, then score, record and export (`export_ppo_expert`)."""
    from envs.brax_tasks import install_device_put_replicated

    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(SETTINGS))
    if unknown:
        raise SystemExit(f"experiments.expert trainer=ppo: unknown settings {unknown}; valid: {', '.join(SETTINGS)}")
    run_dir = overrides.pop("run_dir", None) or os.path.join("runs", f"expert-{env}-ppo")
    resume = bool(overrides.pop("resume", False))
    budget = overrides.pop("time_budget_s", None)
    settings = {**PPO_SCHEDULE, **overrides}
    check_settings(settings, budget)
    saved = latest_params(run_dir) if resume else None
    if resume and saved is None:
        raise SystemExit(f"experiments.expert: resume=true but {run_dir} holds no saved networks")
    if not resume and glob.glob(os.path.join(run_dir, "params_*.pkl")):
        raise SystemExit(f"experiments.expert: {run_dir} already holds a PPO run; resume=true continues it")
    spec = _env_spec(env)
    os.makedirs(run_dir, exist_ok=True)
    done_steps, params = saved if saved is not None else (0, None)
    if resume:
        with open(os.path.join(run_dir, RUN_FILE)) as f:
            settings = {**json.load(f)["settings"], **overrides}
    write_json_atomic(os.path.join(run_dir, RUN_FILE), {"env": env, "trainer": "ppo", "settings": settings,
                                                   "physics": spec.info.get("physics")})
    remaining = int(settings["total_steps"]) - done_steps
    # The wall clock goes on from the last evaluation logged (a resumed run's is the sum of its sittings).
    sitting = time.time()
    start = sitting - _last_wall_clock(run_dir) if resume else sitting
    if remaining > 0:
        install_device_put_replicated()
        from brax.training.agents.ppo import train as ppo

        def progress(step: int, metrics: dict) -> None:
            if step == 0 and done_steps > 0:  # a resumed run's first evaluation: of the networks logged already
                return
            row = {"env_steps": done_steps + int(step), "wall_clock_s": round(time.time() - start, 1),
                   "eval_return": float(metrics.get("eval/episode_reward", np.nan)),
                   "eval_length": float(metrics.get("eval/avg_episode_length", np.nan))}
            with open(os.path.join(run_dir, METRICS_FILE), "a") as f:
                f.write(json.dumps(row) + "\n")
            print(f"{env} ppo: {row['env_steps']} env steps, deterministic evaluation {row['eval_return']:.1f} "
                  f"(length {row['eval_length']:.0f}), {row['wall_clock_s']:.0f} s", flush=True)
            if budget is not None and step > 0 and time.time() - sitting > float(budget):
                raise _BudgetReached

        keys = ("num_envs", "batch_size", "num_minibatches", "unroll_length", "num_updates_per_batch",
                "learning_rate", "entropy_cost", "discounting", "reward_scaling", "num_eval_envs", "seed")
        # A resumed run keeps the evaluations' spacing.
        num_evals = max(2, round(int(settings["num_evals"]) * remaining / int(settings["total_steps"])))
        try:
            ppo.train(
                environment=spec.env, num_timesteps=remaining, episode_length=spec.episode_length,
                normalize_observations=True, action_repeat=1, deterministic_eval=True,
                restore_params=params, progress_fn=progress,
                policy_params_fn=lambda step, _make, p: save_params(run_dir, done_steps + step, p),
                num_evals=num_evals, **{k: settings[k] for k in keys},
            )
        except _BudgetReached:
            print(f"time budget of {budget} s reached; resume with resume=true run_dir={run_dir}")
    return export_ppo_expert(run_dir, episodes, demo_out, policy_out, spec)


def check_settings(settings: dict, budget) -> None:
    """One line (SystemExit) for a setting Brax's trainer would fail on later, or with a traceback."""
    for key, default in PPO_SCHEDULE.items():
        value = settings[key]
        wanted = int if isinstance(default, int) else (int, float)
        if isinstance(value, bool) or not isinstance(value, wanted) or value < 0 or (key != "seed" and value == 0):
            kind = "an integer" if wanted is int else "a number"
            raise SystemExit(f"experiments.expert trainer=ppo: {key} must be {kind} > 0, got {value!r}")
    if (settings["batch_size"] * settings["num_minibatches"]) % settings["num_envs"]:
        raise SystemExit("experiments.expert trainer=ppo: batch_size x num_minibatches must be a multiple of num_envs "
                         f"(Brax's PPO), got {settings['batch_size']} x {settings['num_minibatches']} and "
                         f"{settings['num_envs']}")
    if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (int, float)) or budget <= 0):
        raise SystemExit(f"experiments.expert trainer=ppo: time_budget_s must be seconds > 0, got {budget!r}")


def save_params(run_dir: str, env_steps: int, params) -> None:
    """The networks after `env_steps`, atomically (temp file + rename); the last KEEP files are kept."""
    path = os.path.join(run_dir, f"params_{int(env_steps)}.pkl")
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        pickle.dump(jax.device_get(params), f)
    os.replace(tmp, path)
    for old in _saved(run_dir)[:-KEEP]:
        os.remove(old[1])


def _last_wall_clock(run_dir: str) -> float:
    path = os.path.join(run_dir, METRICS_FILE)
    if not os.path.exists(path):
        return 0.0
    with open(path) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    return float(rows[-1]["wall_clock_s"]) if rows else 0.0


def _saved(run_dir: str) -> list[tuple[int, str]]:
    found = [(int(os.path.basename(p)[len("params_"):-len(".pkl")]), p)
             for p in glob.glob(os.path.join(run_dir, "params_*.pkl"))]
    return sorted(found)


def latest_params(run_dir: str) -> tuple[int, object] | None:
    """(env steps, params) of the newest saved networks that load; None when none do."""
    for steps, path in reversed(_saved(run_dir)):
        try:
            with open(path, "rb") as f:
                return steps, pickle.load(f)
        except (OSError, EOFError, pickle.UnpicklingError, ValueError) as e:
            print(f"warning: {path} does not load ({type(e).__name__}); trying the one before")
    return None


def export_ppo_expert(run_dir: str, episodes: int = 16, demo_out: str | None = None,
                      policy_out: str | None = None, spec=None) -> dict:
    """Score (20 deterministic episodes), record `episodes` deterministic demos (best first) and export
    the newest saved networks of a PPO expert run. spec: the run's EnvSpec, when the caller has built it."""
    with open(os.path.join(run_dir, RUN_FILE)) as f:
        info = json.load(f)
    env = info["env"]
    spec = spec or _env_spec(env)
    saved = latest_params(run_dir)
    if saved is None:
        raise FileNotFoundError(f"{run_dir} holds no saved networks (params_*.pkl)")
    env_steps, params = saved
    from brax.training.agents.ppo import networks as ppo_networks_lib

    networks = ppo_networks(spec.obs_size, spec.action_size)
    brax_policy = ppo_networks_lib.make_inference_fn(networks)(params, deterministic=True)
    det_policy = lambda obs: brax_policy(obs, jax.random.PRNGKey(0))[0]
    T = spec.episode_length
    score = np.asarray(jax.jit(lambda k: rollout(spec.env, det_policy, k, 20, T)["returns"])(jax.random.PRNGKey(2024)))
    demos = record_best_first(spec.env, lambda obs, _key: det_policy(obs), episodes, T)

    from experiments.run import device_description

    device = device_description()
    policy_out = policy_out or os.path.join(EXPERT_DIR, f"{env}.npz")
    tree, obs_mean, obs_std = policy_layers(params, spec.action_size)
    hidden = [int(layer["kernel"].shape[1]) for layer in tree["params"]["MLP_0"].values()]
    export_actor(
        policy_out, tree, obs_mean, obs_std, activation=ACTIVATION, env=env, algo="ppo",
        config_hash=_settings_hash(info["settings"]), seed=int(info["settings"]["seed"]), seed_index=0,
        step=int(env_steps), episode_length=int(T), hidden=hidden,
        trainer="Brax's ppo.train (experiments.ppo_expert)",
        deterministic_return_mean=float(score.mean()), deterministic_return_std=float(score.std()),
    )
    # The file must be Brax's deterministic policy: checked on the demos' observations.
    file_policy, _ = jax_policy(policy_out)
    obs = demos["obs"].reshape(-1, spec.obs_size)
    gap = float(np.max(np.abs(np.asarray(file_policy(obs)) - np.asarray(det_policy(obs)))))
    if gap > 1e-4:
        raise RuntimeError(f"the exported policy differs from Brax's by {gap:.2e} on the demos' observations")
    demo_out = demo_out or os.path.join(DEMO_DIR, f"{env}.npz")
    save_demos(
        demo_out, obs=demos["obs"], actions=demos["actions"], next_obs=demos["next_obs"], dones=demos["dones"],
        returns=demos["returns"], lengths=demos["lengths"], env=env,
        source=(f"PPO expert (Brax's ppo.train, experiments.ppo_expert), {env_steps} env steps, "
                "deterministic policy rollouts, ordered by return, best first"),
        expert_deterministic_return_mean=float(score.mean()),
        expert_deterministic_return_std=float(score.std()),
        config_hash=_settings_hash(info["settings"]),
        device=device,
    )
    summary = {
        "env": env, "trainer": "ppo", "deterministic_return_mean": float(score.mean()),
        "deterministic_return_std": float(score.std()), "demo_return_mean": float(np.mean(demos["returns"])),
        "demo_return_std": float(np.std(demos["returns"])), "demo_lengths": np.asarray(demos["lengths"]).tolist(),
        "total_env_steps": int(env_steps), "export_max_action_gap": gap, "device": device,
        "demo_file": demo_out, "policy_file": policy_out,
    }
    write_json_atomic(os.path.join(run_dir, RESULTS_FILE), summary)
    print(f"{env} expert: deterministic return {summary['deterministic_return_mean']:.1f} ± "
          f"{summary['deterministic_return_std']:.1f} (20 episodes); demos {summary['demo_return_mean']:.1f} ± "
          f"{summary['demo_return_std']:.1f}, lengths {min(summary['demo_lengths'])}-{max(summary['demo_lengths'])}; "
          f"{env_steps} env steps of Brax's PPO on {device}")
    return summary


def _env_spec(env: str):
    """The env the imitation runs of `env` step (its env file's physics), through the CLI's composition."""
    from arc_jax.runs import solver_options
    from envs.registry import make_env
    from experiments.run import compose

    run = compose([f"env={env}", "algo=sac"])
    return make_env(run.env, backend=run.backend, episode_length=run.config.episode_length,
                    physics=solver_options(run.physics))


def _settings_hash(settings: dict) -> str:
    import hashlib

    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
