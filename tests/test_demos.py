"""The demo file contract (issue 3): strict refusal with a message that says what is wrong, exact round trip."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from arc_jax.config import TrainConfig
from arc_jax.demos import DemoError, load_demos, normaliser, save_demos
from arc_jax.loop import Trainer
from envs import driving1d
from envs.registry import KNOWN_ENVS
from envs.spec import DEMO_DIR
from experiments.run import compose

N, T = 2, 5


def _arrays() -> dict:
    rng = np.random.default_rng(0)
    return {
        "obs": rng.uniform(size=(N, T, 1)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(N, T, 1)).astype(np.float32),
        "next_obs": rng.uniform(size=(N, T, 1)).astype(np.float32),
        "dones": np.zeros((N, T), np.float32),
        "returns": rng.normal(size=(N,)).astype(np.float32),
        "lengths": np.array([T, 3], np.int32),
        "metadata": np.asarray(json.dumps({"env": "driving1d", "obs_dim": 1, "act_dim": 1})),
    }


def _write(path, **changes) -> str:
    """A demo file written around save_demos' own checks, so that broken files can be made."""
    arrays = {**_arrays(), **changes}
    arrays = {k: v for k, v in arrays.items() if v is not None}
    np.savez(path, **arrays)
    return str(path)


def test_valid_file_loads(tmp_path):
    demos = load_demos(_write(tmp_path / "ok.npz"), 1, 1, env="driving1d")
    assert demos.num_episodes == N
    # Steps past lengths[i] are padding and are never returned.
    assert demos.transitions()["obs"].shape == (T + 3, 1)
    np.testing.assert_array_equal(demos.transitions(1)["actions"], _arrays()["actions"][0])


@pytest.mark.parametrize(
    "key, bad, expected_shape",
    [
        ("actions", np.zeros((N, T, 2), np.float32), "[2, 5, 1]"),
        ("obs", np.zeros((N, T, 3), np.float32), "[2, 5, 1]"),
        ("next_obs", np.zeros((N, T - 1, 1), np.float32), "[2, 5, 1]"),
        ("dones", np.zeros((N, T, 1), np.float32), "[2, 5]"),
        ("returns", np.zeros((N + 1,), np.float32), "[2]"),
        ("lengths", np.full((N, 1), T, np.int32), "[2]"),
    ],
)
def test_wrong_shape_names_key_and_expected_shape(tmp_path, key, bad, expected_shape):
    path = _write(tmp_path / "bad.npz", **{key: bad})
    with pytest.raises(DemoError) as err:
        load_demos(path, 1, 1, env="driving1d")
    assert f"'{key}'" in str(err.value) and expected_shape in str(err.value), str(err.value)


def test_env_sizes_are_checked(tmp_path):
    with pytest.raises(DemoError, match=r"'obs' must have shape \[2, 5, 4\]"):
        load_demos(_write(tmp_path / "ok.npz"), 4, 1)


@pytest.mark.parametrize("key", ["obs", "actions", "next_obs", "dones", "returns", "metadata"])
def test_missing_key_is_named(tmp_path, key):
    with pytest.raises(DemoError, match=f"missing key.*'{key}'"):
        load_demos(_write(tmp_path / "bad.npz", **{key: None}), 1, 1)


@pytest.mark.parametrize("key", ["obs", "actions", "next_obs", "returns"])
def test_nan_is_refused(tmp_path, key):
    bad = _arrays()[key].copy()
    bad.flat[1] = np.nan
    with pytest.raises(DemoError, match=f"'{key}' contains NaN"):
        load_demos(_write(tmp_path / "bad.npz", **{key: bad}), 1, 1)


def test_wrong_dtype_is_refused(tmp_path):
    with pytest.raises(DemoError, match="'obs' must be a float array, got dtype int32"):
        load_demos(_write(tmp_path / "bad.npz", obs=np.zeros((N, T, 1), np.int32)), 1, 1)
    with pytest.raises(DemoError, match="'lengths' must be integer"):
        load_demos(_write(tmp_path / "bad.npz", lengths=np.full((N,), T, np.float32)), 1, 1)


def test_wrong_env_is_refused(tmp_path):
    path = _write(tmp_path / "reach.npz", metadata=np.asarray(json.dumps({"env": "fetch_reach"})))
    with pytest.raises(DemoError, match="recorded on env 'fetch_reach', not 'driving1d'"):
        load_demos(path, 1, 1, env="driving1d")


def test_actions_outside_action_space_and_unreadable_files(tmp_path):
    with pytest.raises(DemoError, match=r"\[-1, 1\]"):
        load_demos(_write(tmp_path / "bad.npz", actions=np.full((N, T, 1), 1.5, np.float32)), 1, 1)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DemoError, match="not a readable"):
        load_demos(str(tmp_path / "junk.npz"), 1, 1)
    with pytest.raises(DemoError, match="not found"):
        load_demos(str(tmp_path / "absent.npz"), 1, 1)


def test_round_trip_is_exact(tmp_path):
    a = _arrays()
    path = str(tmp_path / "rt.npz")
    save_demos(path, obs=a["obs"], actions=a["actions"], next_obs=a["next_obs"], dones=a["dones"],
               returns=a["returns"], lengths=a["lengths"], env="driving1d", source="test", note="x")
    demos = load_demos(path, 1, 1, env="driving1d")
    for key in ("obs", "actions", "next_obs", "dones", "returns", "lengths"):
        loaded = getattr(demos, key)
        assert loaded.dtype == a[key].dtype, key
        np.testing.assert_array_equal(loaded, a[key], err_msg=key)
    assert demos.metadata["env"] == "driving1d" and demos.metadata["note"] == "x"
    assert demos.metadata["obs_dim"] == 1 and demos.metadata["num_episodes"] == N
    assert not list(tmp_path.glob("*.tmp"))  # the atomic write leaves no temp file behind


def test_save_refuses_bad_arrays(tmp_path):
    a = _arrays()
    with pytest.raises(DemoError, match="'dones'"):
        save_demos(str(tmp_path / "x.npz"), obs=a["obs"], actions=a["actions"], next_obs=a["next_obs"],
                   dones=np.zeros((N,)), returns=a["returns"], env="driving1d", source="test")
    assert not (tmp_path / "x.npz").exists()


def test_normaliser_turns_zero_std_into_one():
    obs = np.stack([np.full(10, 3.0), np.arange(10.0)], axis=-1)
    mean, std = normaliser(obs)
    np.testing.assert_allclose(mean, [3.0, 4.5])
    np.testing.assert_allclose(std, [1.0, np.std(np.arange(10.0))], rtol=1e-6)
    assert mean.dtype == std.dtype == np.float32


def test_normaliser_std_floor_raises_only_the_small_stds():
    rng = np.random.default_rng(0)
    obs = np.stack([np.full(50, 2.0), 0.01 * rng.normal(size=50), 3.0 * rng.normal(size=50)], axis=-1)
    _, plain = normaliser(obs)
    _, floored = normaliser(obs, std_floor=0.1)
    np.testing.assert_allclose(floored, [0.1, 0.1, plain[2]], rtol=1e-6)  # the constant one too
    assert plain[1] < 0.02 and plain[0] == 1.0


def test_obs_std_floor_reaches_the_trainer_and_keeps_old_hashes(driving_spec, toy_demos):
    cfg = TrainConfig(algo="gail", normalise_obs=True, total_steps=100)
    floored = cfg.replace(obs_std_floor=5.0)
    assert np.all(np.asarray(Trainer(driving_spec, floored, toy_demos).obs_std) >= 5.0)
    assert np.all(np.asarray(Trainer(driving_spec, cfg, toy_demos).obs_std) < 5.0)
    with pytest.raises(ValueError, match="obs_std_floor"):
        Trainer(driving_spec, cfg.replace(obs_std_floor=-1.0), toy_demos)
    # runs written before the setting existed keep their hash (and resume); a floor changes it
    assert "obs_std_floor" in cfg.to_dict() and cfg.hash() != floored.hash()
    legacy = {k: v for k, v in cfg.to_dict().items() if k != "obs_std_floor"}
    assert TrainConfig.from_dict(legacy).hash() == cfg.hash()


def test_driving_demos_are_the_expert(toy_demos):
    """The demos the AIL tests use: expert actions along expert trajectories that reach the goal."""
    t = toy_demos.transitions()
    np.testing.assert_allclose(t["actions"][:, 0], driving1d.expert_action(t["obs"][:, 0]), atol=1e-5)
    np.testing.assert_allclose(t["next_obs"], np.minimum(t["obs"] + t["actions"], 1.0), atol=1e-5)
    assert np.all(toy_demos.dones[np.arange(toy_demos.num_episodes), toy_demos.lengths - 1] == 1.0)
    assert toy_demos.returns.max() > -1e-3  # the expert's return is ~0


@pytest.mark.parametrize("env", KNOWN_ENVS)
def test_shipped_demos_the_runs_use_are_not_the_falls(env):
    """The runs imitate the file's first `expert_episodes` (1 on the Mujoco tasks): those must be the
    expert at its level, not a fall (ant's file once began with a 9-step episode of return -0.2)."""
    path = os.path.join(DEMO_DIR, f"{env}.npz")
    if not os.path.exists(path):
        pytest.skip(f"no shipped demo file for {env}")
    n = compose([f"env={env}"]).config.expert_episodes  # what a run of that env resolves to
    with np.load(path) as data:
        returns = data["returns"]
    assert n <= len(returns)
    used = float(returns[:n].mean())
    assert used >= float(returns.mean() - returns.std()) - 1e-6, (env, used, returns[:n])
