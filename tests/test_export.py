"""Policy export and the numpy bridge: numpy == JAX, no JAX needed, bad files refused, closed loop.

Tiny networks and tiny runs (initialised, not trained: only agreement matters). The ONNX check
runs where onnx and onnxruntime are installed.
"""

from __future__ import annotations

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from nojax import TRAINING_STACK, run_without

from arc_jax import checkpoint
from arc_jax.bridge import JACO, PolicyFileError, Sim2RealConfig, Sim2RealPolicy, load_policy
from arc_jax.bridge.policy import ACTIVATIONS as NUMPY_ACTIVATIONS
from arc_jax.config import TrainConfig
from arc_jax.export import choose_seed, export_actor, export_state, to_onnx
from arc_jax.loop import Trainer
from arc_jax.networks import ACTIVATIONS, Actor, deterministic_action
from envs.registry import make_env
from experiments import export as export_cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OBS, ACT, HIDDEN = 5, 3, (32, 24)


def random_actor(act: str, seed: int) -> tuple[Actor, dict]:
    """An Actor and parameters with the real module's tree, random: kernels 1.5x LeCun's scale and
    biases of 0.3, so pre-activations cover both signs and tanh saturates for some inputs."""
    actor = Actor(ACT, HIDDEN, act)
    shapes = jax.eval_shape(actor.init, jax.random.PRNGKey(0), jnp.zeros((1, OBS)))  # structure only, no compile
    rng = np.random.default_rng(seed)

    def fill(s: jax.ShapeDtypeStruct) -> np.ndarray:
        scale = 1.5 / np.sqrt(s.shape[0]) if len(s.shape) == 2 else 0.3
        return rng.normal(0.0, scale, s.shape).astype(np.float32)

    return actor, jax.tree_util.tree_map(fill, shapes)


def write_random_policy(path: str, act: str = "relu", seed: int = 0) -> tuple[Actor, dict, np.ndarray, np.ndarray]:
    actor, params = random_actor(act, seed)
    rng = np.random.default_rng(seed + 100)
    obs_mean = rng.normal(0.0, 2.0, OBS).astype(np.float32)
    obs_std = rng.uniform(0.5, 3.0, OBS).astype(np.float32)
    export_actor(path, params, obs_mean, obs_std, activation=act, env="test", algo="none", episode_length=20)
    return actor, params, obs_mean, obs_std


# ----------------------------------------------------------------------------- numpy == JAX


def test_numpy_activations_cover_the_actors() -> None:
    assert set(NUMPY_ACTIVATIONS) == set(ACTIVATIONS)


@pytest.mark.parametrize("act", sorted(ACTIVATIONS))
def test_numpy_policy_matches_jax(tmp_path, act: str) -> None:
    path = str(tmp_path / "policy.npz")
    actor, params, obs_mean, obs_std = write_random_policy(path, act)
    obs = (obs_mean + 3.0 * obs_std * np.random.default_rng(1).normal(size=(1000, OBS))).astype(np.float32)

    # The evaluation path of the trainer: tanh(mean(normalised obs)).
    jax_policy = jax.jit(lambda p, o: deterministic_action(actor.apply(p, (o - obs_mean) / obs_std)[0]))
    expected = np.asarray(jax_policy(params, obs))
    policy = load_policy(path)
    got = policy(obs)
    err = float(np.max(np.abs(got - expected)))
    print(f"{act}: max |numpy - jax| = {err:.2e}")
    assert got.shape == (1000, ACT) and err < 1e-5
    np.testing.assert_allclose(policy(obs[7]), got[7], atol=1e-6)  # one observation: [o] -> [a]
    assert policy(obs[7]).shape == (ACT,)
    # Not vacuous: the actions spread over the range, and any other activation would be caught.
    assert np.std(expected) > 0.2
    for other in NUMPY_ACTIVATIONS.keys() - {act}:
        swapped = type(policy)(**{**policy.__dict__, "meta": {**policy.meta, "activation": other}})
        assert np.max(np.abs(swapped(obs) - expected)) > 1e-3, other


def test_float64_runtime_and_wrong_observation_size(tmp_path) -> None:
    path = str(tmp_path / "policy.npz")
    write_random_policy(path)
    obs = np.random.default_rng(2).normal(size=(10, OBS))
    np.testing.assert_allclose(load_policy(path, np.float64)(obs), load_policy(path)(obs), atol=1e-5)
    with pytest.raises(ValueError, match=r"expects \[\.\.\., 5\]"):
        load_policy(path)(np.zeros(OBS + 1))


@pytest.mark.parametrize("act", sorted(ACTIVATIONS))
def test_onnx_model_matches_numpy(tmp_path, act: str) -> None:
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    path, model = str(tmp_path / "policy.npz"), str(tmp_path / "policy.onnx")
    _, _, obs_mean, obs_std = write_random_policy(path, act)
    to_onnx(path, model)
    obs = (obs_mean + 3.0 * obs_std * np.random.default_rng(5).normal(size=(1000, OBS))).astype(np.float32)
    (got,) = ort.InferenceSession(model, providers=["CPUExecutionProvider"]).run(["action"], {"obs": obs})
    err = float(np.max(np.abs(got - load_policy(path)(obs))))
    print(f"{act}: max |onnx - numpy| = {err:.2e}")
    assert got.shape == (1000, ACT) and err < 1e-5


def test_a_brax_ppo_policy_exports_as_its_deterministic_actions(tmp_path) -> None:
    """experiments.ppo_expert's conversion: Brax's PPO policy (its normaliser, swish MLP, tanh of the
    location half of the last layer) and the exported file act alike, in numpy and in JAX."""
    from brax.training.agents.ppo import networks as ppo_networks_lib

    from arc_jax.export import jax_policy
    from experiments.ppo_expert import ACTIVATION, policy_layers, ppo_networks

    networks = ppo_networks(OBS, ACT)
    policy_params = networks.policy_network.init(jax.random.PRNGKey(0))
    rng = np.random.default_rng(4)
    # Weights 1.5x Brax's initial scale and random biases, so actions spread; a normaliser far from (0, 1).
    policy_params = jax.tree_util.tree_map(
        lambda x: 1.5 * x if x.ndim == 2 else rng.normal(0.0, 0.5, x.shape).astype(np.float32), policy_params)
    from brax.training.acme import running_statistics, specs

    mean, std = rng.normal(0.0, 2.0, OBS).astype(np.float32), rng.uniform(0.3, 3.0, OBS).astype(np.float32)
    normaliser = running_statistics.init_state(specs.Array((OBS,), jnp.float32)).replace(
        mean=jnp.asarray(mean), std=jnp.asarray(std))
    params = (normaliser, policy_params, networks.value_network.init(jax.random.PRNGKey(1)))
    brax_policy = ppo_networks_lib.make_inference_fn(networks)(params, deterministic=True)

    obs = (mean + 2.0 * std * rng.normal(size=(500, OBS))).astype(np.float32)
    expected = np.asarray(brax_policy(jnp.asarray(obs), jax.random.PRNGKey(2))[0])
    path = str(tmp_path / "ppo.npz")
    export_actor(path, *policy_layers(params, ACT), activation=ACTIVATION, env="test", algo="ppo", episode_length=20)
    got_numpy = load_policy(path)(obs)
    got_jax = np.asarray(jax_policy(path)[0](obs))
    assert np.max(np.abs(got_numpy - expected)) < 1e-5 and np.max(np.abs(got_jax - expected)) < 1e-5
    assert np.std(expected) > 0.2  # not vacuous: the actions spread over the range


def test_ppo_expert_networks_keep_two_and_a_damaged_one_falls_back(tmp_path, capsys) -> None:
    from experiments.ppo_expert import latest_params, save_params

    for steps in (100, 200, 300):
        save_params(str(tmp_path), steps, {"w": np.full(3, steps, np.float32)})
    assert sorted(os.listdir(tmp_path)) == ["params_200.pkl", "params_300.pkl"]
    steps, params = latest_params(str(tmp_path))
    assert steps == 300 and params["w"][0] == 300
    with open(tmp_path / "params_300.pkl", "r+b") as f:  # cut short, as by a full disk
        f.truncate(10)
    steps, params = latest_params(str(tmp_path))
    assert steps == 200 and params["w"][0] == 200 and "params_300.pkl does not load" in capsys.readouterr().out
    (tmp_path / "params_200.pkl").write_bytes(b"")
    assert latest_params(str(tmp_path)) is None


# ----------------------------------------------------------------------------- no JAX in the bridge


def test_bridge_runs_where_jax_cannot_be_imported(tmp_path) -> None:
    path = str(tmp_path / "policy.npz")
    write_random_policy(path, "elu")
    obs = np.random.default_rng(3).normal(size=(4, OBS)).astype(np.float32)
    np.save(tmp_path / "obs.npy", obs)
    done = run_without(TRAINING_STACK + ("mujoco",), f"""
        import numpy as np
        from arc_jax.bridge import load_policy
        policy = load_policy({path!r})
        np.save({str(tmp_path / "out.npy")!r}, policy(np.load({str(tmp_path / "obs.npy")!r})))
        leaked = sorted(m for m in sys.modules if m.split(".")[0] in ("envs", "experiments")
                        or (m.startswith("arc_jax.") and not m.startswith("arc_jax.bridge")))
        assert not leaked, leaked
        """, timeout=60)
    assert done.returncode == 0, done.stderr
    np.testing.assert_array_equal(np.load(tmp_path / "out.npy"), load_policy(path)(obs))


# ----------------------------------------------------------------------------- bad files


def rewrite(src: str, dst: str, meta: dict | None = None, arrays: dict | None = None, drop: str | None = None) -> None:
    """Copy a policy file, changing entries but not the checksums (as corruption or tampering would)."""
    with np.load(src) as archive:
        content = {k: archive[k] for k in archive.files}
    old_meta = json.loads(content.pop("meta").tobytes())
    content.update(arrays or {})
    content.pop(drop, None)
    blob = np.frombuffer(json.dumps({**old_meta, **(meta or {})}).encode(), np.uint8)
    np.savez(dst, meta=blob, **content)


@pytest.fixture
def good_file(tmp_path) -> str:
    path = str(tmp_path / "good.npz")
    write_random_policy(path)
    return path


def test_good_file_loads(good_file) -> None:
    policy = load_policy(good_file)
    assert policy.meta["sizes"] == [OBS, *HIDDEN, ACT] and policy.meta["env"] == "test"


def test_truncated_file_is_refused(good_file, tmp_path) -> None:
    data = open(good_file, "rb").read()
    for size in (0, 100, len(data) // 2, len(data) - 10):
        bad = tmp_path / f"truncated-{size}.npz"
        bad.write_bytes(data[:size])
        with pytest.raises(PolicyFileError, match="truncated or corrupted"):
            load_policy(str(bad))


def test_flipped_byte_is_refused(good_file, tmp_path) -> None:
    data = bytearray(open(good_file, "rb").read())
    data[len(data) // 2] ^= 0xFF  # inside a stored (uncompressed) array: the zip CRC catches it
    bad = tmp_path / "flipped.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(PolicyFileError, match="corrupted"):
        load_policy(str(bad))


def test_not_a_policy_file_is_refused(tmp_path) -> None:
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(PolicyFileError, match="cannot read the archive"):
        load_policy(str(tmp_path / "text.npz"))
    np.savez(tmp_path / "demos.npz", obs=np.zeros((2, 3)))
    with pytest.raises(PolicyFileError, match="no 'meta' entry"):
        load_policy(str(tmp_path / "demos.npz"))
    with pytest.raises(FileNotFoundError):
        load_policy(str(tmp_path / "missing.npz"))


@pytest.mark.parametrize(
    "change, message",
    [
        ({"meta": {"format": "something-else"}}, "not an arc-jax policy file"),
        ({"meta": {"version": 99}}, "format version 99"),
        ({"meta": {"activation": "gelu"}}, "unknown activation 'gelu'"),
        ({"meta": {"sizes": [OBS, 32, 99, ACT]}}, r"array 'kernel_1' is float32\[32, 24\]"),
        ({"meta": {"action_low": [1.0] * ACT}}, "low < high"),
        ({"drop": "bias_2"}, "array 'bias_2' is missing"),
        ({"drop": "obs_std"}, "array 'obs_std' is missing"),
        ({"arrays": {"kernel_0": np.zeros((OBS, 7), np.float32)}}, r"'kernel_0' is float32\[5, 7\]"),
        ({"arrays": {"bias_1": np.full(HIDDEN[1], np.nan, np.float32)}}, "non-finite"),
        ({"arrays": {"obs_std": np.zeros(OBS, np.float32)}}, "obs_std must be positive"),
        ({"arrays": {"kernel_2": np.ones((HIDDEN[1], ACT), np.float32)}}, "'kernel_2' does not match its checksum"),
    ],
)
def test_inconsistent_file_is_refused(good_file, tmp_path, change: dict, message: str) -> None:
    bad = str(tmp_path / "bad.npz")
    rewrite(good_file, bad, **change)
    with pytest.raises(PolicyFileError, match=message):
        load_policy(bad)


def test_export_refuses_a_diverged_actor(tmp_path) -> None:
    _, params = random_actor("relu", 0)
    params["params"]["mean"]["bias"] = np.full(ACT, np.inf, np.float32)
    with pytest.raises(PolicyFileError, match="non-finite"):
        export_actor(str(tmp_path / "p.npz"), params, np.zeros(OBS), np.ones(OBS), activation="relu")
    assert not os.path.exists(tmp_path / "p.npz")


# ----------------------------------------------------------------------------- sim to real


def test_sim2real_jaco_transform(good_file) -> None:
    policy = load_policy(good_file)
    assert JACO.horizon(20) == 3 and JACO.horizon(30) == 5  # JacoReach and JacoPush (SPEC section 5)
    robot = Sim2RealPolicy(policy, JACO)
    assert robot.horizon == 3  # from the export's episode_length (20)
    obs = np.random.default_rng(4).normal(size=(6, OBS)).astype(np.float32)
    np.testing.assert_allclose(robot(obs), 7.0 * policy(obs * np.float32(20 / 48)), rtol=1e-6)
    safe = Sim2RealPolicy(policy, Sim2RealConfig(obs_scale=20 / 48, action_scale=7.0, action_limit=2.0))
    assert np.max(np.abs(safe(obs))) <= 2.0 and np.max(np.abs(robot(obs))) > 2.0
    assert Sim2RealConfig(action_scale=7.0, horizon_factor=2.0).horizon(20) == 10


# ----------------------------------------------------------------------------- a run directory, closed loop


def tiny_trainer(env: str) -> Trainer:
    cfg = TrainConfig(algo="sac", hidden=(16, 16), activation="tanh", replay_size=64, min_steps=20,
                      batch_size=16, eval_episodes=3)
    return Trainer(make_env(env), cfg)


def run_info(trainer: Trainer, seeds: list[int]) -> dict:
    cfg = trainer.cfg
    return {"env": trainer.spec.name, "algo": cfg.algo, "seeds": seeds, "backend": None, "demo": None,
            "config": cfg.to_dict(), "config_hash": cfg.hash()}


def test_choose_seed(tmp_path) -> None:
    assert choose_seed(str(tmp_path), [1, 2, 3])[0] == 0  # no results.json
    checkpoint.write_json_atomic(str(tmp_path / "results.json"), {"eval_returns_per_seed": [[1, 9, 3], [5, 2, 4]]})
    assert choose_seed(str(tmp_path), [1, 2, 3])[0] == 0  # the latest evaluation, not the best ever
    checkpoint.write_json_atomic(str(tmp_path / "results.json"), {"eval_returns_per_seed": [1, 9, 3]})
    assert choose_seed(str(tmp_path), [1, 2, 3])[0] == 1
    assert choose_seed(str(tmp_path), [1, 2, 3], 2)[0] == 2
    with pytest.raises(ValueError, match="not an index"):
        choose_seed(str(tmp_path), [1, 2, 3], 3)


def test_cli_exports_the_best_seed_of_a_run_directory(tmp_path, capsys) -> None:
    """run.json + an orbax checkpoint of two seeds + results.json naming the second the better."""
    run_dir, out = str(tmp_path / "run"), str(tmp_path / "driving.npz")
    trainer = tiny_trainer("driving1d")
    state = trainer.init([3, 5])
    cfg = trainer.cfg
    checkpoint.write_json_atomic(os.path.join(run_dir, "run.json"), run_info(trainer, [3, 5]))
    checkpoint.save(run_dir, 7, state, {"config": cfg.to_dict(), "config_hash": cfg.hash()})
    checkpoint.write_json_atomic(os.path.join(run_dir, "results.json"), {"eval_returns_per_seed": [-9.0, -4.0]})

    meta = export_cli.main([f"run_dir={run_dir}", f"out={out}"])
    printed = capsys.readouterr().out
    assert "seed 5 (index 1)" in printed and "best latest evaluation" in printed
    assert meta["env"] == "driving1d" and meta["config_hash"] == cfg.hash() and meta["step"] == 7
    assert meta["sizes"] == [1, 16, 16, 1] and meta["activation"] == "tanh" and meta["episode_length"] == 50
    obs = np.linspace(-1.0, 2.0, 50, dtype=np.float32)[:, None]

    def jax_policy(index: int) -> np.ndarray:
        params = jax.tree_util.tree_map(lambda x: x[index], state.agent.actor_params)
        return np.asarray(trainer.agent.act_deterministic(params, obs))

    np.testing.assert_allclose(load_policy(out)(obs), jax_policy(1), atol=1e-6)
    assert np.max(np.abs(jax_policy(0) - jax_policy(1))) > 1e-3  # the seeds differ: the check tells them apart
    assert export_cli.main([f"run_dir={run_dir}", "seed=0", f"out={out}"])["seed"] == 3
    np.testing.assert_allclose(load_policy(out)(obs), jax_policy(0), atol=1e-6)
    with pytest.raises(SystemExit, match="unknown argument"):
        export_cli.main([f"run_dir={run_dir}", "seeds=1"])


def test_fetch_reach_closed_loop_through_the_bridge(tmp_path) -> None:
    """The JAX evaluator's episodes replayed from Python one MJX step at a time, actions from numpy.

    Exported from memory (`export_state`, which the CLI calls after the orbax restore): the CLI's
    restore path is covered above on driving1d, whose state has no MJX data."""
    trainer = tiny_trainer("fetch_reach")
    state = trainer.init([3, 5])
    out = str(tmp_path / "reach.npz")
    meta = export_state(out, trainer, state, 1, run_info(trainer, [3, 5]), step=0)
    assert meta["episode_length"] == 20 and meta["sizes"] == [2, 16, 16, 2] and meta["seed"] == 5
    policy = load_policy(out)

    key = jax.random.PRNGKey(11)
    all_returns = trainer.evaluate(state, key)["returns"]  # [seeds, episodes]
    reset, step = jax.jit(trainer.env.reset), jax.jit(trainer.env.step)
    numpy_returns = []
    for episode_key in jax.random.split(key, trainer.cfg.eval_episodes):  # the evaluator's keys
        env_state, total, alive = reset(episode_key), 0.0, 1.0
        for _ in range(trainer.episode_length):
            action = policy(np.asarray(env_state.obs))
            env_state = step(env_state, jnp.asarray(action))
            total += alive * float(env_state.reward)
            alive *= 1.0 - float(env_state.done)
        numpy_returns.append(total)
    print("closed-loop returns: jax", all_returns[1], "numpy bridge", numpy_returns)
    np.testing.assert_allclose(numpy_returns, all_returns[1], rtol=1e-5, atol=1e-5)
    # Not vacuous: the other seed's policy returns something else.
    assert np.max(np.abs(all_returns[0] - all_returns[1])) > 1e-3
