"""Seeds split over several devices give the per-seed numbers of one device (4 CPU devices)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCRIPT = r"""
import json, jax, numpy as np
from arc_jax.config import TrainConfig
from arc_jax.loop import Trainer
from arc_jax.sharding import place_on_devices
from envs.registry import make_env
assert jax.device_count() == 4, jax.devices()
cfg = TrainConfig(algo="sac", total_steps=300, num_envs=5, train_every=50, loops=2, min_steps=100,
                  replay_size=1000, hidden=(16, 16), eval_episodes=3, eval_every=300)
out = {}
for devices in (1, 4):
    trainer = Trainer(make_env("driving1d"), cfg)
    state = place_on_devices(trainer.init([0, 1, 2, 3]), devices)
    state = trainer.train(state)[0]
    shards = {str(s.device) for s in state.agent.actor_params["params"]["mean"]["kernel"].addressable_shards}
    ev = trainer.evaluate(state, jax.random.PRNGKey(3))
    out[devices] = {"returns": np.asarray(ev["returns"]).tolist(), "devices_used": len(shards),
                    "kernel": np.asarray(state.agent.actor_params["params"]["mean"]["kernel"]).tolist()}
one_seed = {}
for devices in (1, 4):
    trainer = Trainer(make_env("driving1d"), cfg.replace(num_envs=4, train_every=40))
    state = place_on_devices(trainer.init([7]), devices)
    state = trainer.train(state)[0]
    shards = {str(s.device) for s in state.env_state.obs.addressable_shards}
    ev = trainer.evaluate(state, jax.random.PRNGKey(3))
    one_seed[devices] = {"returns": np.asarray(ev["returns"]).tolist(), "devices_used": len(shards),
                         "kernel": np.asarray(state.agent.actor_params["params"]["mean"]["kernel"]).tolist()}
out["one_seed"] = one_seed
try:
    place_on_devices(Trainer(make_env("driving1d"), cfg).init([0, 1, 2]), 4)  # 3 seeds, 5 envs, 4 devices
    out["uneven"] = "accepted"
except ValueError as e:
    out["uneven"] = str(e)
print("RESULT " + json.dumps(out))
"""


def test_four_devices_match_one():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    out = json.loads(line[len("RESULT "):])
    one, four = out["1"], out["4"]
    assert one["devices_used"] == 1 and four["devices_used"] == 4
    import numpy as np

    np.testing.assert_allclose(four["returns"], one["returns"], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(four["kernel"], one["kernel"], rtol=1e-5, atol=1e-6)
    assert len({round(r[0], 4) for r in one["returns"]}) > 1  # the seeds differ, so the match is not trivial
    assert "cannot be split evenly" in out["uneven"]
    # One seed: its 4 envs are split over the 4 devices instead.
    one_env, four_env = out["one_seed"]["1"], out["one_seed"]["4"]
    assert four_env["devices_used"] == 4
    np.testing.assert_allclose(four_env["returns"], one_env["returns"], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(four_env["kernel"], one_env["kernel"], rtol=1e-4, atol=1e-5)


def test_uneven_split_is_refused():
    import jax.numpy as jnp
    import pytest

    from arc_jax.sharding import place_on_devices, resolve_devices

    with pytest.raises(ValueError, match="available"):
        resolve_devices(64)
    with pytest.raises(ValueError, match="count or 'all'"):
        resolve_devices("many")
    assert place_on_devices({"x": jnp.zeros((3, 2))}, 1)["x"].shape == (3, 2)
