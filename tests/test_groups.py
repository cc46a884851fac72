"""Algorithms that differ only in their reward run as one vmapped program with the numbers of separate runs."""

from __future__ import annotations

import jax
import numpy as np

from arc_jax.algorithms import learner_groups
from arc_jax.config import TrainConfig
from arc_jax.loop import Trainer

PAIR = dict(hidden=(16, 16), disc_hidden=(16, 16), num_envs=10, train_every=50, loops=3, min_steps=100,
            batch_size=64, total_steps=150, eval_every=150, eval_episodes=3, expert_episodes=8, replay_size=2000,
            critic_steps=2)


def test_learner_groups_pair_the_reward_variants_only():
    configs = [TrainConfig(a) for a in ("arc_gail", "gail", "bc", "f_max_rkl", "arc_f_max_rkl", "naive_diff_gail",
                                        "sac", "naive_diff_f_max_rkl", "sarc")]
    assert learner_groups(configs) == [[0, 4], [1, 3], [2], [5, 7], [6], [8]]
    # A setting that differs keeps two otherwise pairable runs apart.
    assert learner_groups([TrainConfig("gail"), TrainConfig("f_max_rkl", alpha=0.3)]) == [[0], [1]]


def _flat(tree, rows) -> np.ndarray:
    """Every float leaf's `rows` members, flattened into one vector."""
    leaves = [np.asarray(x) for x in jax.tree.leaves(tree)]
    return np.concatenate([x[rows].ravel() for x in leaves if x.dtype.kind == "f"])


def _mean_gap(x, y) -> float:
    return float(np.mean(np.abs(x - y)))


def _run(trainer, state, key):
    returns = []
    for first, stop in trainer.schedule.chunks(0):
        state, _ = trainer.chunk(state, first, stop)
        returns.append(trainer.evaluate(state, jax.random.fold_in(key, stop))["returns"].mean(-1))
    return jax.device_get(state), np.stack(returns, -1)  # [members, evaluations]


def test_a_pair_vmapped_together_equals_the_two_run_apart(driving_spec, toy_demos):
    # Two warm-up iterations and one training iteration (3 x {disc step, agent step}): RL amplifies
    # the round-off of other batch shapes over longer runs, so the comparison stops there.
    key, seeds = jax.random.PRNGKey(5), [0, 1]
    # The ARC pair here; the standard pair through experiments.suite (tests/test_cli.py).
    for algos in (("arc_gail", "arc_f_max_rkl"),):
        cfgs = [TrainConfig(a, **PAIR) for a in algos]
        transforms = [Trainer(driving_spec, c, toy_demos).transform for c in cfgs]
        together = Trainer(driving_spec, cfgs[0], toy_demos, transforms=transforms)
        state, both = _run(together, together.init(seeds * 2, [t for t in transforms for _ in seeds]), key)
        for j, cfg in enumerate(cfgs):
            alone = Trainer(driving_spec, cfg, toy_demos)
            alone_state, alone_returns = _run(alone, alone.init(seeds), key)
            rows = slice(2 * j, 2 * j + 2)
            np.testing.assert_allclose(both[rows], alone_returns, rtol=1e-4, atol=1e-4, err_msg=str(algos))
            # Adam's first steps are about lr (1e-3) x sign(grad): round-off in a near-zero gradient moves
            # a few weights by a fraction of lr, so the weights are compared by their mean difference;
            # a member trained on the other reward differs in most weights (checked below).
            assert _mean_gap(_flat(state.agent, rows), _flat(alone_state.agent, slice(0, 2))) < 2e-5, algos
        # The two members of each seed really learnt from different rewards.
        assert _mean_gap(_flat(state.agent, slice(0, 2)), _flat(state.agent, slice(2, 4))) > 1e-4, algos
