"""Checks of the analyses: grid-world policy iteration, gradient accuracy, SNR, Theorem 2.

Library functions with small budgets; one CLI smoke test (the grid world, the cheapest).
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from arc_jax import tabular
from experiments.analyses import gradient_accuracy, gridworld, snr, theorem2

# ----------------------------------------------------------------------------- grid world


@pytest.fixture(scope="module")
def grid() -> tuple[tabular.TabularMDP, int, int, dict[str, tabular.PIResult]]:
    return gridworld.run_gridworld(size=4, gamma=0.9)


def test_gridworld_same_policy_and_q_equals_r_plus_c(grid) -> None:
    mdp, _, goal, results = grid
    c_res, q_res = results["c"], results["q"]
    assert bool(jnp.all(c_res.policy == q_res.policy))
    # Q* = r + C* for every state and action, not only the greedy ones.
    np.testing.assert_allclose(q_res.values, mdp.reward + c_res.values, atol=1e-6)
    np.testing.assert_allclose(c_res.q_values, q_res.values, atol=1e-6)
    # Both stop with a policy the other method would not change.
    assert int(c_res.improvement_steps) >= 2 and int(q_res.improvement_steps) >= 2


def test_gridworld_values_next_to_goal_and_at_start(grid) -> None:
    mdp, start, goal, results = grid
    c_star, q_star = results["c"].values, results["q"].values
    enters_goal = (mdp.reward == 1.0) & ~mdp.terminal[:, None]
    # The two moves into the goal: from (2, 3) down and from (3, 2) right.
    assert int(enters_goal.sum()) == 2
    np.testing.assert_allclose(c_star[enters_goal], 0.0, atol=1e-7)
    np.testing.assert_allclose(q_star[enters_goal], 1.0, atol=1e-7)
    # Six moves from (0, 0) to (3, 3): the reward arrives on the sixth, discounted five times.
    np.testing.assert_allclose(jnp.max(q_star[start]), 0.9**5, atol=1e-6)
    np.testing.assert_allclose(jnp.max(mdp.reward[start] + c_star[start]), 0.9**5, atol=1e-6)
    # The absorbing goal is worth nothing further.
    np.testing.assert_allclose(q_star[goal], 0.0, atol=1e-7)


def test_gridworld_c_target_with_immediate_reward_fails() -> None:
    """A C sweep that wrongly includes r(s, a) (i.e. a Q sweep) must break the Q = r + C identity."""
    mdp, start, _ = tabular.make_gridworld()
    wrong = dict(tabular.METHODS)
    wrong["c"] = (tabular.q_sweep, tabular.c_score)
    original = tabular.METHODS
    try:
        tabular.METHODS = wrong  # policy_iteration looks the method up at call time
        broken = tabular.policy_iteration(mdp, "c")
    finally:
        tabular.METHODS = original
    q_res = tabular.policy_iteration(mdp, "q")
    assert float(jnp.max(jnp.abs(q_res.values - (mdp.reward + broken.values)))) > 0.5


def test_gridworld_cli_smoke(tmp_path) -> None:
    summary = gridworld.main([f"out={tmp_path}"])
    saved = json.loads((tmp_path / "gridworld.json").read_text())
    assert (tmp_path / "gridworld.png").stat().st_size > 10_000
    assert saved["checks"]["same_policy"] and saved == json.loads(json.dumps(summary))
    policy = saved["methods"]["c"]["policy"]
    assert policy[3][3] == "G" and len(policy) == 4 and all(len(row) == 4 for row in policy)
    for method in ("c", "q"):
        assert saved["methods"][method]["eval_sweeps"] >= saved["methods"][method]["improvement_steps"]


def test_greedy_tie_break_is_first_within_tolerance() -> None:
    score = jnp.array([[0.5, 0.9, 0.9 - 1e-8, 0.1], [1.0, 1.0, 1.0, 1.0]])
    np.testing.assert_array_equal(tabular.greedy(score, 1e-6), [1, 0])
    np.testing.assert_array_equal(tabular.greedy(score[:, ::-1], 1e-6), [1, 0])


# ----------------------------------------------------------------------------- gradient accuracy


def test_rollout_q_matches_hand_computation() -> None:
    # From x = 0.8 with a = 0.15: steps at 0.8 and 0.95 (0.95 + 0.15 >= 1), two rewards.
    x, a = jnp.array([0.8]), jnp.array([0.15])
    q, length = gradient_accuracy.rollout_q(x, a)
    r = lambda pos: -100.0 * (0.15 - (0.1 * (1 - pos) + 0.1)) ** 2
    np.testing.assert_allclose(q, r(0.8) + 0.99 * r(0.95), rtol=1e-5)
    assert int(length[0]) == 2


def test_true_grad_is_smooth_piece_derivative() -> None:
    # Between jumps the rollout Q is quadratic in a; check against jax.grad of the known piece,
    # including a point within h of a jump (x + a = 0.85 + 0.003), where the central stencil straddles it.
    gamma, a_next = 0.99, 0.15
    expert = lambda pos: 0.1 * (1 - pos) + 0.1

    def q_piece(a: jax.Array, x: float, n_later: int) -> jax.Array:
        q = -100.0 * (a - expert(x)) ** 2
        for k in range(n_later):
            q += gamma ** (k + 1) * -100.0 * (a_next - expert(x + a + a_next * k)) ** 2
        return q

    x = jnp.array([0.3, 0.6])
    a = jnp.array([0.2, 0.253])  # x + a = 0.5 (4 later steps), 0.853 (1 later step, jump at 0.85)
    fd = gradient_accuracy.true_grad_a(x, a)
    exact = [jax.grad(q_piece)(a[0], 0.3, 4), jax.grad(q_piece)(a[1], 0.6, 1)]
    np.testing.assert_allclose(fd, exact, atol=2e-2)


def test_decomposition_gives_better_action_gradient() -> None:
    # A small budget (480 Adam steps at a raised learning rate) that still trains the Q network.
    result = gradient_accuracy.run_gradient_accuracy(
        epochs=60, repeats=1, eval_every=30, heatmap_epoch=60, n_data=1024, batch=128, lr=1e-2, grid=24
    )
    curves = result["curves"]
    grad_q, grad_c = curves["grad_err_q_hat"][0, -1], curves["grad_err_r_plus_c_hat"][0, -1]
    assert grad_c < 0.7 * grad_q, (grad_c, grad_q)
    # The comparison is after training, not at initialisation: the Q fit has improved a lot.
    assert curves["grad_err_q_hat"][0, -1] < 0.5 * curves["grad_err_q_hat"][0, 0]
    assert curves["q_err_q_hat"][0, -1] < 0.2 * curves["q_err_q_hat"][0, 0]
    assert result["grad_true"].shape == (24, 24)


# ----------------------------------------------------------------------------- SNR


def test_snr_simulation_matches_formula() -> None:
    nsr = np.logspace(-1, 1, 5)
    # Unequal strengths and a correlation, so that every term of Eq. 26 matters.
    result = snr.run_snr(nsr, rhos=[-0.3, 0.6], s_r_over_s_c=2.0, n_samples=50_000, seed=1)
    for curve in result["curves"]:
        sim, formula, se = (np.asarray(curve[k]) for k in ("sim_with", "formula_with", "sim_with_se"))
        assert np.all(np.abs(sim - formula) < 5 * se), (curve["rho"], sim, formula)
        keys = ("sim_without", "formula_without", "sim_without_se")
        sim_q, snr_q, se_q = (np.asarray(curve[k]) for k in keys)
        assert np.all(np.abs(sim_q - snr_q) < 5 * se_q)
        assert np.all(se < 0.05 * formula)  # the check has teeth: the error bars are a few percent
    # Eq. 26 itself: factor S_r/S_c + 1 + 2 S_rC/S_c with S_rC = rho sqrt(S_r S_c).
    expected = 2.0 + 1.0 + 2.0 * 0.6 * np.sqrt(2.0)
    assert result["curves"][1]["gain_factor"] == pytest.approx(expected)
    np.testing.assert_allclose(snr.net_snr_formula(np.array([3.0]), 2.0, 1.0, 0.5), [3.0 * 4.0])


# ----------------------------------------------------------------------------- Theorem 2


def test_theorem2_bound_and_gradient_error() -> None:
    for eps, big_d in ((0.05, 5.0), (0.01, 20.0)):
        row = theorem2.check_theorem2(eps, big_d, x0=0.5, n_grid=200_001)
        assert row["bound_holds"] and row["max_value_error"] <= eps + theorem2.FLOAT_TOL
        # The grid is dense enough to see the bound reached, so it is not vacuous.
        assert row["max_value_error"] > 0.99 * eps
        np.testing.assert_allclose(row["grad_error_at_x0"], 2 * big_d, rtol=1e-4)
        assert row["grad_error_at_x0"] > big_d


def test_falls_finds_each_seeds_fall_and_copies_the_policies_either_side(tmp_path, capsys) -> None:
    from experiments import falls

    run = tmp_path / "arc_gail"
    (run / "policies").mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"seeds": [3, 7], "expert_return_mean": 1000.0}))
    returns = [[100.0, 120.0], [900.0, 880.0], [850.0, 300.0], [900.0, 910.0], [350.0, 890.0]]
    with open(run / "metrics.jsonl", "w") as f:
        for k, r in enumerate(returns):
            f.write(json.dumps({"iteration": k + 1, "env_steps": 100 * (k + 1), "eval_returns_per_seed": r}) + "\n")
            for seed in (3, 7):
                (run / "policies" / f"step{100 * (k + 1):09d}_seed{seed}.npz").write_bytes(b"x")
    found = falls.falls(str(run), drop=0.5)
    # 880 -> 300 (seed 7, 580 > 500) and 900 -> 350 (seed 3, 550); 850 -> 300 is seed 7's only one
    assert [(f["seed"], f["before_step"], f["step"]) for f in found] == [(7, 200, 300), (3, 400, 500)]
    assert falls.falls(str(run), drop=0.6) == []
    out = tmp_path / "out"
    assert falls.main([str(run), "--out", str(out)]) == 0
    assert sorted(p.name for p in (out / "arc_gail").iterdir()) == [
        "step000000200_seed7.npz", "step000000300_seed7.npz", "step000000400_seed3.npz", "step000000500_seed3.npz"]
    assert "2 fall(s)" in capsys.readouterr().out
    assert falls.main([str(run), "--out", str(tmp_path / "one"), "--max", "1"]) == 0  # the deeper: 880 -> 300
    assert sorted(p.name for p in (tmp_path / "one" / "arc_gail").iterdir()) == [
        "step000000200_seed7.npz", "step000000300_seed7.npz"]
    assert falls.main([str(tmp_path / "nothing")]) == 2
    (run / "run.json").write_text(json.dumps({"seeds": [3, 7]}))  # no expert return to measure a fall by
    assert falls.main([str(run)]) == 2
    assert "no expert_return_mean" in capsys.readouterr().err
