"""Export a trained deterministic actor to the numpy runtime's file format (`arc_jax.bridge`).

The JAX side of the bridge: flax parameters -> the dense layers of `a = tanh(mean(obs_n))`, the
observation normaliser, action bounds and provenance -> one `.npz` file. The bridge never
imports this module (it must run where JAX is absent).

    meta = export_run("runs/fetch_reach-sac", "reach.npz")          # best seed, latest checkpoint
    meta = export_run("runs/fetch_reach-sac", "reach.npz", seed_index=2)
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from arc_jax.bridge.policy import read_policy_file, write_policy_file
from arc_jax.networks import activation
from arc_jax.runs import RESULTS_FILE


def actor_layers(actor_params: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """The dense layers of one seed's `networks.Actor` on the deterministic path, in order.

    actor_params: {'params': {'MLP_0': {'Dense_0': {kernel [o, h1], bias [h1]}, ...}, 'mean': {...},
    'log_std': {...}}} without a seeds axis. Returns [(kernel [n_in, n_out], bias [n_out])], the
    hidden layers then the mean head; the log_std head is not needed by tanh(mean).
    """
    params = actor_params["params"]
    hidden = params.get("MLP_0", {})
    # Dense_10 must follow Dense_9: order by the index flax appends, not by the string.
    names = sorted(hidden, key=lambda name: int(name.rsplit("_", 1)[1]))
    layers = [hidden[name] for name in names] + [params["mean"]]
    out = [(np.asarray(layer["kernel"], np.float32), np.asarray(layer["bias"], np.float32)) for layer in layers]
    for (k0, _), (k1, _) in zip(out[:-1], out[1:], strict=True):
        if k0.shape[1] != k1.shape[0]:
            raise ValueError(f"actor layers do not chain: {k0.shape} then {k1.shape}")
    return out


def export_actor(
    path: str,
    actor_params: dict,
    obs_mean: np.ndarray,
    obs_std: np.ndarray,
    activation: str,
    action_low: float | np.ndarray = -1.0,
    action_high: float | np.ndarray = 1.0,
    **provenance: Any,
) -> dict[str, Any]:
    """Write one seed's deterministic actor to `path`. Returns the metadata written.

    actor_params: one seed's actor tree (see `actor_layers`); obs_mean, obs_std: [obs_size];
    action_low / action_high: scalars or [action_size] (our envs all act in [-1, 1]);
    provenance: JSON-able facts to record (env, algo, config_hash, seed, step, episode_length, ...).
    """
    layers = actor_layers(actor_params)
    sizes = [int(layers[0][0].shape[0])] + [int(k.shape[1]) for k, _ in layers]
    action_size = sizes[-1]
    arrays = {"obs_mean": np.asarray(obs_mean), "obs_std": np.asarray(obs_std)}
    for i, (kernel, bias) in enumerate(layers):
        arrays[f"kernel_{i}"], arrays[f"bias_{i}"] = kernel, bias
    meta = {
        **provenance,
        "sizes": sizes,
        "activation": activation,
        "output": "tanh",
        "action_low": np.broadcast_to(np.asarray(action_low, float), (action_size,)).tolist(),
        "action_high": np.broadcast_to(np.asarray(action_high, float), (action_size,)).tolist(),
        "normalisation": "(obs - obs_mean) / obs_std",
    }
    return write_policy_file(path, meta, arrays)


def jax_policy(path: str) -> tuple[Callable[[jax.Array], jax.Array], dict[str, Any]]:
    """An exported policy file as a JAX function obs [..., o] -> action [..., a] (the bridge's formula,
    `arc_jax.bridge.policy`), and the file's metadata."""
    meta, arrays = read_policy_file(path)
    n = len(meta["sizes"]) - 1
    kernels = [jnp.asarray(arrays[f"kernel_{i}"]) for i in range(n)]
    biases = [jnp.asarray(arrays[f"bias_{i}"]) for i in range(n)]
    mean, std = jnp.asarray(arrays["obs_mean"]), jnp.asarray(arrays["obs_std"])
    low, high = np.asarray(meta["action_low"], np.float32), np.asarray(meta["action_high"], np.float32)
    centre, half = jnp.asarray((high + low) / 2), jnp.asarray((high - low) / 2)
    act = activation(meta["activation"])

    def policy(obs: jax.Array) -> jax.Array:
        h = (obs - mean) / std
        for kernel, bias in zip(kernels[:-1], biases[:-1], strict=True):
            h = act(h @ kernel + bias)
        return centre + half * jnp.tanh(h @ kernels[-1] + biases[-1])

    return policy, meta


def _latest_per_seed(values: Any, n_seeds: int) -> list[float] | None:
    """The latest evaluation's return per seed from `eval_returns_per_seed` ([S], or [evals, S])."""
    if isinstance(values, dict):  # {seed or index: value}: keep the insertion order
        values = list(values.values())
    if isinstance(values, list) and values and isinstance(values[-1], list):
        values = values[-1]
    try:
        row = [float(np.mean(v)) for v in values]  # a seed may hold its per-episode returns
    except (TypeError, ValueError):
        return None
    return row if len(row) == n_seeds else None


def choose_seed(run_dir: str, seeds: list[int], seed_index: int | None = None) -> tuple[int, str]:
    """Which seed to export: `seed_index` if given, else the best by the run's latest evaluation
    (`results.json`, key `eval_returns_per_seed`), else index 0. Returns (index, the reason)."""
    if seed_index is not None:
        if not 0 <= seed_index < len(seeds):
            raise ValueError(f"seed={seed_index} is not an index into the run's seeds {seeds}")
        return seed_index, f"seed index {seed_index} as asked"
    path = os.path.join(run_dir, RESULTS_FILE)
    if os.path.exists(path):
        with open(path) as f:
            results = json.load(f)
        row = _latest_per_seed(results.get("eval_returns_per_seed"), len(seeds))
        if row is not None:
            best = int(np.argmax(row))
            return best, f"best latest evaluation return {row[best]:.4g} (per seed: {[round(r, 4) for r in row]})"
    return 0, f"seed index 0 (no usable eval_returns_per_seed in {RESULTS_FILE})"


def export_state(
    out: str, trainer, state, index: int, info: dict[str, Any], step: int, **provenance: Any
) -> dict[str, Any]:
    """Export seed `index` of a trainer's state (leading [seeds] axis) to `out`; returns the metadata.

    info: the run's description (run.json: env, algo, seeds, config_hash); step: the checkpoint's.
    """
    return export_member(out, trainer, state.agent.actor_params, state.obs_mean, state.obs_std, index, info, step,
                         **provenance)


def export_member(
    out: str, trainer, actor_params: dict, obs_mean, obs_std, index: int, info: dict[str, Any], step: int,
    **provenance: Any,
) -> dict[str, Any]:
    """Export row `index` of actor parameters and a normaliser with a leading [seeds] axis (a state's,
    or the evaluated actor of `TrainState.eval_actor`) to `out`; returns the metadata."""
    seeds = [int(s) for s in info["seeds"]]
    one = jax.tree_util.tree_map(lambda x: np.asarray(x[index]), actor_params)
    cfg = trainer.cfg
    return export_actor(
        out,
        one,
        np.asarray(obs_mean[index]),
        np.asarray(obs_std[index]),
        activation=cfg.activation,
        env=info["env"],
        algo=info["algo"],
        config_hash=info.get("config_hash", cfg.hash()),
        seed=seeds[index],
        seed_index=index,
        step=int(step),
        episode_length=int(trainer.episode_length),
        hidden=list(cfg.hidden),
        **provenance,
    )


def export_run(run_dir: str, out: str, seed_index: int | None = None, step: int | None = None) -> dict[str, Any]:
    """Restore a run's checkpoint (orbax) and export one seed's deterministic actor to `out`.

    seed_index: an index into the run's seeds (default: `choose_seed`); step: a checkpoint
    (default: the latest). Returns the metadata written, with `chosen_because` saying why that seed.
    """
    from arc_jax.runs import load_run  # heavy (envs, orbax): only when a run is exported

    run = load_run(run_dir, step)
    index, reason = choose_seed(run_dir, [int(s) for s in run.info["seeds"]], seed_index)
    config_hash = run.info.get("config_hash", run.trainer.cfg.hash())
    saved_hash = run.meta.get("config_hash", config_hash)
    if saved_hash != config_hash:  # the weights must be described by the config they were trained with
        raise ValueError(f"{run_dir}: run.json's config_hash {config_hash} differs from the checkpoint's {saved_hash}")
    return export_state(
        out, run.trainer, run.state, index, run.info, run.meta["step"],
        run_dir=os.path.abspath(run_dir), chosen_because=reason,
    )


# ONNX operators for our activations, with flax's defaults (elu alpha 1, leaky_relu slope 0.01);
# swish, which opset 17 lacks, is x * Sigmoid(x).
ONNX_ACTIVATIONS = {"relu": ("Relu", {}), "tanh": ("Tanh", {}), "elu": ("Elu", {"alpha": 1.0}),
                    "leaky_relu": ("LeakyRelu", {"alpha": 0.01}), "swish": ("Sigmoid", {})}


def _onnx_activation(helper, name: str, x: str, out: str) -> list:
    """The ONNX nodes computing activation `name` of tensor `x` into `out`."""
    op, attrs = ONNX_ACTIVATIONS[name]
    if name != "swish":
        return [helper.make_node(op, [x], [out], **attrs)]
    return [helper.make_node(op, [x], [f"{x}_gate"]), helper.make_node("Mul", [x, f"{x}_gate"], [out])]


def to_onnx(policy_file: str, out: str, opset: int = 17) -> None:
    """Write an exported policy as an ONNX model: input 'obs' [batch, obs_size] float32 -> output
    'action' [batch, action_size], the same function as `arc_jax.bridge.load_policy(policy_file)`.

    Built from the checked policy file with the `onnx` package (optional; `pip install onnx`), not
    jax2onnx, whose releases pin an older orbax than ours. The file's meta goes into the model's
    metadata_props['arc_jax_meta'].
    """
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    meta, arrays = read_policy_file(policy_file)
    sizes, n = meta["sizes"], len(meta["sizes"]) - 1
    low, high = np.asarray(meta["action_low"], np.float32), np.asarray(meta["action_high"], np.float32)
    consts = {"obs_mean": arrays["obs_mean"], "obs_std": arrays["obs_std"],
              "centre": (high + low) / 2, "half_range": (high - low) / 2}
    consts.update({f"kernel_{i}": arrays[f"kernel_{i}"] for i in range(n)})
    consts.update({f"bias_{i}": arrays[f"bias_{i}"] for i in range(n)})
    nodes = [helper.make_node("Sub", ["obs", "obs_mean"], ["centred"]),
             helper.make_node("Div", ["centred", "obs_std"], ["h0"])]
    for i in range(n):  # MatMul + Add rather than Gemm: any leading batch shape, as in numpy
        nodes.append(helper.make_node("MatMul", [f"h{i}", f"kernel_{i}"], [f"z{i}"]))
        nodes.append(helper.make_node("Add", [f"z{i}", f"bias_{i}"], [f"pre{i}"]))
        if i == n - 1:
            nodes.append(helper.make_node("Tanh", [f"pre{i}"], ["squashed"]))
        else:
            nodes += _onnx_activation(helper, meta["activation"], f"pre{i}", f"h{i + 1}")
    nodes += [helper.make_node("Mul", ["squashed", "half_range"], ["scaled"]),
              helper.make_node("Add", ["scaled", "centre"], ["action"])]
    graph = helper.make_graph(
        nodes, "arc_jax_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", sizes[0]])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", sizes[-1]])],
        initializer=[numpy_helper.from_array(np.asarray(v, np.float32), name) for name, v in consts.items()],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], producer_name="arc-jax")
    helper.set_model_props(model, {"arc_jax_meta": json.dumps(meta, sort_keys=True)})
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, out)
