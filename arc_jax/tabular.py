"""Tabular policy iteration with the residual critic C (Algorithm 1) and with Q (Algorithm 3).

A finite MDP is a bundle of arrays (`TabularMDP`): transition probabilities P[s, a, s'], rewards
r[s, a] and a discount. A deterministic policy is an integer action per state, `policy: [S]`.

Both policy iterations share everything except the evaluation sweep:

    C-sweep:  C_{n+1}(s,a) = gamma * sum_s' P(s'|s,a) sum_a' pi(a'|s') (r(s',a') + C_n(s',a'))
    Q-sweep:  Q_{n+1}(s,a) = r(s,a) + gamma * sum_s' P(s'|s,a) sum_a' pi(a'|s') Q_n(s',a')

and the improvement pi(s) = argmax_a (r(s,a) + C(s,a)) for C, argmax_a Q(s,a) for Q. The two are
expressed as data (`METHODS`: name -> sweep and score functions), not as two copies of the loop.

Terminal states are absorbing with zero reward (P[g, a, g] = 1, r[g, a] = 0), so no `done` mask
is needed in the sweeps. Loops are `lax.while_loop`s so that one jitted call runs the whole
policy iteration and returns its counters.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

# Moves in the order of the brief. The order is also the tie-break order: among actions whose
# values are equal (to `tie_tol`), the first one in this list is chosen, for both methods.
MOVES: tuple[str, ...] = ("L", "D", "R", "U")
ARROWS: dict[str, str] = {"L": "\u2190", "D": "\u2193", "R": "\u2192", "U": "\u2191"}
# (row, column) displacement of each move; row 0 is the top of the grid.
_DELTAS: tuple[tuple[int, int], ...] = ((0, -1), (1, 0), (0, 1), (-1, 0))


class TabularMDP(NamedTuple):
    """A finite MDP.

    transition: [S, A, S] P(s'|s, a); rows sum to 1.
    reward:     [S, A] r(s, a), the reward for taking a in s.
    gamma:      discount factor.
    terminal:   [S] bool, absorbing zero-reward states (for display only; the arrays encode it).
    """

    transition: jax.Array
    reward: jax.Array
    gamma: float
    terminal: jax.Array


class PIResult(NamedTuple):
    """Outcome of one policy iteration.

    policy:            [S] int, the final greedy policy.
    values:            [S, A] the converged C (for "c") or Q (for "q") of the final policy.
    q_values:          [S, A] Q of the final policy (r + C for "c"; the Q table itself for "q").
    improvement_steps: number of improvement steps run, including the last one that changed nothing.
    eval_sweeps:       total number of evaluation sweeps over all evaluations.
    """

    policy: jax.Array
    values: jax.Array
    q_values: jax.Array
    improvement_steps: jax.Array
    eval_sweeps: jax.Array


def make_gridworld(size: int = 4, gamma: float = 0.9) -> tuple[TabularMDP, int, int]:
    """The grid world of appendix E.1 as a `TabularMDP`.

    States are s = row * size + col, start (0, 0) top-left, goal (size-1, size-1) bottom-right.
    A move off the grid leaves the agent in place. Entering the goal gives reward 1; the goal is
    absorbing and gives no further reward.

    Returns (mdp, start_state, goal_state); mdp.transition: [S, 4, S], mdp.reward: [S, 4].
    """
    n_states = size * size
    goal = n_states - 1
    rows = jnp.arange(n_states) // size
    cols = jnp.arange(n_states) % size
    deltas = jnp.asarray(_DELTAS)  # [A, 2]
    next_rows = jnp.clip(rows[:, None] + deltas[None, :, 0], 0, size - 1)  # [S, A]
    next_cols = jnp.clip(cols[:, None] + deltas[None, :, 1], 0, size - 1)
    next_state = next_rows * size + next_cols
    is_goal = jnp.arange(n_states) == goal
    # The goal is absorbing: every action keeps the agent there.
    next_state = jnp.where(is_goal[:, None], goal, next_state)
    transition = jax.nn.one_hot(next_state, n_states)  # [S, A, S]
    reward = ((next_state == goal) & ~is_goal[:, None]).astype(jnp.float32)
    return TabularMDP(transition, reward, gamma, is_goal), 0, goal


def policy_matrix(policy: jax.Array, n_actions: int) -> jax.Array:
    """Deterministic policy [S] -> pi(a|s) as a one-hot [S, A]."""
    return jax.nn.one_hot(policy, n_actions)


def c_sweep(mdp: TabularMDP, pi: jax.Array, c: jax.Array) -> jax.Array:
    """One Bellman backup of C (Lemma 2, Algorithm 1). pi: [S, A], c: [S, A] -> [S, A]."""
    next_value = jnp.sum(pi * (mdp.reward + c), axis=-1)  # [S'] E_a'[r(s',a') + C(s',a')]
    return mdp.gamma * mdp.transition @ next_value


def q_sweep(mdp: TabularMDP, pi: jax.Array, q: jax.Array) -> jax.Array:
    """One Bellman backup of Q (Algorithm 3). pi: [S, A], q: [S, A] -> [S, A]."""
    next_value = jnp.sum(pi * q, axis=-1)  # [S'] E_a'[Q(s',a')]
    return mdp.reward + mdp.gamma * mdp.transition @ next_value


def c_score(mdp: TabularMDP, c: jax.Array) -> jax.Array:
    """What the improvement step maximises for C: r + C. [S, A] -> [S, A]."""
    return mdp.reward + c


def q_score(mdp: TabularMDP, q: jax.Array) -> jax.Array:
    """What the improvement step maximises for Q: Q itself. [S, A] -> [S, A]."""
    del mdp
    return q


Sweep = Callable[[TabularMDP, jax.Array, jax.Array], jax.Array]
Score = Callable[[TabularMDP, jax.Array], jax.Array]
# The only difference between Algorithm 1 and Algorithm 3.
METHODS: dict[str, tuple[Sweep, Score]] = {"c": (c_sweep, c_score), "q": (q_sweep, q_score)}


def greedy(score: jax.Array, tie_tol: float) -> jax.Array:
    """argmax_a score[s, a] with a deterministic tie-break: the first action within `tie_tol` of the max.

    Plain argmax would let float rounding (Q computed as r + gamma PQ versus r + C) pick different
    members of a tie for the two methods; the tolerance makes them pick the same one.
    score: [S, A] -> [S] int.
    """
    near_best = score >= jnp.max(score, axis=-1, keepdims=True) - tie_tol
    return jnp.argmax(near_best, axis=-1)  # argmax of a bool array: the first True


def evaluate(
    mdp: TabularMDP, sweep: Sweep, policy: jax.Array, init: jax.Array, tol: float, max_sweeps: int
) -> tuple[jax.Array, jax.Array]:
    """Sweep until the largest change is <= tol (or max_sweeps). policy: [S], init: [S, A].

    Returns (values [S, A], number of sweeps run).
    """
    pi = policy_matrix(policy, mdp.reward.shape[-1])

    def cond(carry: tuple[jax.Array, jax.Array, jax.Array]) -> jax.Array:
        _, delta, n = carry
        return (delta > tol) & (n < max_sweeps)

    def body(carry: tuple[jax.Array, jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array, jax.Array]:
        values, _, n = carry
        new_values = sweep(mdp, pi, values)
        return new_values, jnp.max(jnp.abs(new_values - values)), n + 1

    values, _, n = jax.lax.while_loop(cond, body, (init, jnp.array(jnp.inf), jnp.array(0)))
    return values, n


def policy_iteration(
    mdp: TabularMDP,
    method: str,
    tol: float = 1e-7,
    tie_tol: float = 1e-6,
    max_sweeps: int = 10_000,
    max_improvements: int = 1_000,
) -> PIResult:
    """Policy iteration with C ("c", Algorithm 1) or Q ("q", Algorithm 3).

    Starts from the all-first-action policy (all "L" in the grid world) and a zero table; each
    evaluation warm-starts from the previous table (the algorithms initialise C^0 / Q^0 once, outside
    the loop). Stops when an improvement step leaves the policy unchanged.
    """
    sweep, score = METHODS[method]
    n_states, n_actions = mdp.reward.shape

    def cond(carry: tuple[jax.Array, ...]) -> jax.Array:
        _, _, steps, _, stable = carry
        return ~stable & (steps < max_improvements)

    def body(carry: tuple[jax.Array, ...]) -> tuple[jax.Array, ...]:
        policy, values, steps, sweeps, _ = carry
        values, n = evaluate(mdp, sweep, policy, values, tol, max_sweeps)
        new_policy = greedy(score(mdp, values), tie_tol)
        return new_policy, values, steps + 1, sweeps + n, jnp.all(new_policy == policy)

    init = (
        jnp.zeros(n_states, jnp.int32),
        jnp.zeros((n_states, n_actions)),
        jnp.array(0),
        jnp.array(0),
        jnp.array(False),
    )
    policy, values, steps, sweeps, _ = jax.lax.while_loop(cond, body, init)
    q_values = values + mdp.reward if method == "c" else values
    return PIResult(policy, values, q_values, steps, sweeps)


def greedy_values(table: jax.Array, policy: jax.Array) -> jax.Array:
    """table[s, policy[s]]: the value of the policy's own action in each state. [S, A], [S] -> [S]."""
    return jnp.take_along_axis(table, policy[:, None], axis=-1)[:, 0]
