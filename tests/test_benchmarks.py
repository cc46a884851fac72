"""The benchmark scripts' plumbing, not their timings: `benchmarks.plot --summary` on every kind of
file the benchmarks write (and on files it must skip), and `benchmarks.peers`' physics settings (each
peer's env reads back the solver options its setting names; a wrong one is refused)."""

from __future__ import annotations

import importlib.util
import json

import pytest

from benchmarks import plot


def _write(tmp_path, name: str, payload) -> str:
    path = tmp_path / name
    path.write_text(payload if isinstance(payload, str) else json.dumps(payload))
    return str(path)


def test_summary_reads_every_kind_and_skips_the_rest(tmp_path, capsys):
    options = {"solver": "newton", "iterations": 4, "ls_iterations": 4}
    files = [
        _write(tmp_path, "learner.json", {"benchmark": "learner", "command": "x", "results": [
            {"label": "today", "algo": "arc_gail", "seeds": 5, "critic_unroll": 10, "loop_unroll": 1,
             "us_per_critic_step": 103.8, "device": "NVIDIA H200", "jax": "0.11.2"}]}),
        _write(tmp_path, "physics.json", {
            "benchmark": "benchmarks.physics", "command": "x", "device": "1x NVIDIA H200 (gpu), jax 0.11.2",
            "settings": {"brax": None, "env": "the env file's physics"}, "tasks": {"hopper": {
                "brax": {"physics": {**options, "ls_iterations": 50},
                         "speed": [{"num_envs": 128, "ms_per_vector_step": 9.89, "env_steps_per_s": 12940.0}]},
                "env": {"physics": options, "same_as": "brax"}}}}),
        _write(tmp_path, "peers.json", {
            "benchmark": "peers", "device": {"device": "cpu", "jax": "0.10.2"}, "skipped": {"rejax": "not installed"},
            "results": [{"physics": "env", "solver_options": options, "peer": "ours", "env_steps_per_s": 1200.0,
                         "compile_s": 40.0}], "ratios": {"ours/brax (physics=env)": 1.5}}),
        _write(tmp_path, "e2e_results.json", {"env": "hopper", "algo": "arc_gail"}),
        _write(tmp_path, "learner_odd.json", {"benchmark": "learner", "rows": []}),
        _write(tmp_path, "broken.json", "{not json"),
    ]
    plot.summarise(files)
    out = capsys.readouterr().out
    assert "## learner: NVIDIA H200 (jax 0.11.2)" in out
    assert "today | arc_gail | 5 | 10 | 1 | 103.8" in out
    assert "hopper | brax | newton it4 ls50 | 128 | 9.89 | 1.294e+04" in out
    assert "hopper | env | newton it4 ls4 | = brax" in out
    assert "env | newton it4 ls4 | ours | 1200 | 40 | " in out
    assert "skipped rejax: not installed" in out
    assert "ours/brax (physics=env): 1.500" in out
    skipped = [line for line in out.splitlines() if line.startswith("## skipped")]
    assert len(skipped) == 3
    for name in ("e2e_results.json", "learner_odd.json", "broken.json"):
        assert sum(name in line for line in skipped) == 1
    assert "Traceback" not in out


def test_peer_envs_step_with_the_named_physics():
    import brax.envs

    from benchmarks import peers

    brax_own, env_file = (peers.resolve_physics("hopper", "mjx", s) for s in ("brax", "env"))
    assert brax_own.options is None
    floor = {"floor_geoms": ["foot_geom"]}  # Brax's hopper: the foot alone touches the floor, in both
    assert brax_own.expected == {"solver": "newton", "iterations": 4, "ls_iterations": 50, **floor}
    assert env_file.expected == {"solver": "newton", "iterations": 4, "ls_iterations": 4, **floor}  # hopper.yaml
    for physics in (brax_own, env_file):
        env = peers.peer_env("hopper", "mjx", physics)
        # Brax's trainer wraps the env it is given; the wrapped env reads back the same options.
        wrapped = brax.envs.training.wrap(env, episode_length=1000, action_repeat=1, randomization_fn=None)
        assert peers.stepped_solver("brax", [env, wrapped], physics) == physics.expected
    with pytest.raises(RuntimeError, match="not physics=env"):
        peers.stepped_solver("brax", [peers.peer_env("hopper", "mjx", brax_own)], env_file)


def test_peers_skips_rejax_in_one_line_when_it_is_missing(tmp_path, capsys, monkeypatch):
    from benchmarks import peers

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "rejax" else find_spec(name, *a))
    result = peers.main(["--peers", "rejax", "--physics", "env", "--out", str(tmp_path / "peers.json")])
    out = capsys.readouterr().out
    assert [line for line in out.splitlines() if "rejax" in line and not line.startswith("wrote")] == [
        "rejax: not installed (pip install rejax==0.1.3 gymnax==0.0.9); skipping that peer"]
    assert result["results"] == [] and "rejax" in result["skipped"]
    assert json.loads((tmp_path / "peers.json").read_text())["skipped"] == result["skipped"]


def test_table_benchmark_writes_its_runs_and_timings(tmp_path, capsys):
    """benchmarks/table.py: the suite's runs into its run folders (which experiments.table reads), and
    per group its timings, per algorithm its evaluations."""
    from benchmarks import table
    from experiments import table as table_cli

    tiny = ["num_envs=5", "train_every=50", "loops=2", "min_steps=100", "replay_size=2000", "hidden=[16,16]",
            "disc_hidden=[16,16]", "eval_episodes=2", "total_steps=200", "eval_every=100"]
    out = table.main(["--env", "driving1d", "--algos", "gail", "f_max_rkl", "--seeds", "1",
                      "--out", str(tmp_path / "t.json"), "--set", *tiny])
    assert json.loads((tmp_path / "t.json").read_text()) == json.loads(json.dumps(out))
    (group,) = out["groups"]
    assert group["algos"] == ["gail", "f_max_rkl"] and group["members"] == 2 and group["programs"] == 3
    for algo in ("gail", "f_max_rkl"):
        points = out["algos"][algo]["evaluations"]
        assert [p["env_steps"] for p in points] == [100, 200] and len(points[-1]["returns_per_seed"]) == 1
        results = json.loads((tmp_path / "t_runs" / algo / "results.json").read_text())
        assert results["eval_returns_per_seed"] == points[-1]["returns_per_seed"]
    capsys.readouterr()
    assert table_cli.main([str(tmp_path / "t_runs" / "gail"), str(tmp_path / "t_runs" / "f_max_rkl")]) == 0
    assert "| gail |" in capsys.readouterr().out


def test_compile_groups_compiles_every_group_of_the_suite():
    """benchmarks.compile_groups: the suite's groups, each trainer's programs compiled (in threads)."""
    from benchmarks.compile_groups import measure

    tiny = ["num_envs=5", "train_every=50", "loops=2", "min_steps=100", "replay_size=2000", "hidden=[16,16]",
            "disc_hidden=[16,16]", "eval_episodes=2", "total_steps=200", "eval_every=100"]
    result = measure("driving1d", ["gail", "bc", "f_max_rkl"], 1, tiny, "threads")
    assert [g["algos"] for g in result["groups"]] == [["gail", "f_max_rkl"], ["bc"]]
    # initialisation, then the chunk and the evaluation (apart here) of each, compiled ahead
    assert all(g["programs"] == 3 for g in result["groups"]) and result["wall_s"] > 0


def _learner_module():
    spec = importlib.util.spec_from_file_location("learner_bench", "benchmarks/learner.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_trace_summary_counts_device_kernels_and_busy_time(tmp_path):
    """benchmarks/learner.py's trace summary: a GPU's events on two streams, overlapping, with the host's
    events left out; busy time is the union of the intervals, not their sum."""
    learner = _learner_module()
    events = [
        {"ph": "M", "pid": 1, "name": "process_name", "args": {"name": "/host:CPU"}},
        {"ph": "M", "pid": 2, "name": "process_name", "args": {"name": "/device:GPU:0"}},
        {"ph": "X", "pid": 1, "tid": 9, "ts": 0.0, "dur": 500.0, "name": "PjitFunction(learn)"},
        {"ph": "X", "pid": 2, "tid": 1, "ts": 10.0, "dur": 4.0, "name": "gemm"},
        {"ph": "X", "pid": 2, "tid": 1, "ts": 20.0, "dur": 4.0, "name": "gemm"},
        {"ph": "X", "pid": 2, "tid": 2, "ts": 22.0, "dur": 6.0, "name": "fusion.3"},
        {"ph": "X", "pid": 2, "tid": 1, "ts": 100.0, "dur": 10.0, "name": "adam_fusion"},
    ]
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"traceEvents": events}))
    summary = learner.summarise_trace(str(path), top=2)
    assert list(summary) == ["/device:GPU:0"]
    gpu = summary["/device:GPU:0"]
    assert gpu["events"] == 4 and gpu["total_us"] == 24.0
    assert gpu["busy_us"] == 4.0 + 8.0 + 10.0 and gpu["span_us"] == 100.0 and gpu["busy_fraction"] == 0.22
    assert gpu["top"] == [{"name": "adam_fusion", "count": 1, "total_us": 10.0},
                          {"name": "gemm", "count": 2, "total_us": 8.0}]


def test_learner_benchmark_traces_and_overlaps_calls(tmp_path):
    """--trace: one more profiled call per row, its summary in the row (here the host's, no GPU);
    --overlap: a last row timing both algorithms' calls one after another and in threads."""
    learner = _learner_module()
    rows = learner.main(["--env", "driving1d", "--algos", "arc_gail", "gail", "--seeds", "1", "--repeats", "1",
                         "--set", "loops=2", "hidden=[16,16]", "disc_hidden=[16,16]", "min_steps=10",
                         "--trace", str(tmp_path / "trace"), "--overlap", "--out", str(tmp_path / "l.json")])
    arc, gail, both = rows
    for row in (arc, gail):
        (device,) = row["trace"]
        assert row["trace"][device]["events"] > 0 and row["trace_events_per_critic_step"][device] > 0
    assert json.loads((tmp_path / "l.json").read_text())["results"][0]["trace"] == arc["trace"]
    assert both["overlap"] == ["arc_gail", "gail"] and both["apart_s"] > 0 and both["threads_s"] > 0
    assert len(both["apart_calls_s"]) == len(both["threads_calls_s"]) == 1
