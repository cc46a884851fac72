"""TrainConfig: every setting of one training run, flat and hashable (it is a static jit argument)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


class ConfigError(ValueError):
    """A setting, or a combination of env, algorithm and settings, that cannot run."""


# setting -> the default it was added with (see TrainConfig.hash)
_ADDED_LATER = {
    "logit_clip": 10.0,
    "obs_std_floor": 0.0,
    "critic_unroll": 1,
    "loop_unroll": 1,
    "disc_blocks": None,
    "disc_leaky_slope": 0.2,
    "gp_logit": "raw",
    "bc_style": "mean",
    "eval_along": False,
    "train_terminations": True,
    "eval_sampled": False,
}


@dataclass(frozen=True)
class TrainConfig:
    algo: str
    # schedule (SPEC section 4); env steps are counted over all vectorised envs
    total_steps: int = 25_000
    num_envs: int = 1
    episode_length: int | None = None  # None: the env's own
    train_every: int = 20
    loops: int = 10
    min_steps: int = 100
    replay_size: int = 10_000
    batch_size: int = 256
    # until the buffer holds min_steps: True, uniform random actions (SAC's start steps; ours for AIL);
    # False, the initial stochastic policy (the reference's AIL loop, baselines/adv_smm.py:196)
    random_warmup: bool = True
    # True: a termination ends a training episode and is stored with done = 1 (SPEC, the paper's).
    # False: the training envs step on through terminations to the time limit, every transition stored
    # with done = 0 (no way out of an episode to learn); the evaluation still ends at a termination,
    # and the training return sums the whole episode. A diagnostic, not the paper's setting.
    train_terminations: bool = True
    # agent
    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    actor_lr: float = 1e-3
    critic_lr: float = 1e-3
    alpha: float = 0.2
    learn_alpha: bool = False
    target_entropy: float | None = None
    gamma: float = 0.99
    polyak: float = 0.995
    critic_steps: int = 1
    # lax.scan unroll factors of the critic steps and of the `loops` {disc, agent} steps: speed
    # only (fewer loop iterations on the accelerator, a longer compile); the numbers stay the same
    critic_unroll: int = 1
    loop_unroll: int = 1
    # discriminator and reward
    # The MLP's layer widths; for the ResNet, disc_hidden[0] is its width and disc_blocks its number
    # of residual blocks (None: one per disc_hidden entry, so (128, 128) is two blocks of 128). The
    # reference's `num_layer_blocks: N` is N - 1 blocks (baselines/discrim.py:95): its configs' 2 is one.
    disc_hidden: tuple[int, ...] = (128, 128)
    disc_blocks: int | None = None
    # negative slope of the ResNet's LeakyReLU (ours 0.2; the reference's is PyTorch's default 0.01)
    disc_leaky_slope: float = 0.2
    disc_activation: str = "tanh"
    disc_lr: float = 3e-4
    disc_beta1: float = 0.0
    gp_weight: float = 4.0
    # the logit the gradient penalty differentiates: "raw" (ours) or "clipped" to +-logit_clip (the
    # reference's: its discriminator clamps in forward, so beyond the clip the input gradient is 0)
    gp_logit: str = "raw"
    # "running": the agent's reward r(s, a~) uses the running batch-norm statistics of the
    # discriminator's (mixed expert + policy) training batches. "batch" is the reference's: the
    # statistics of the batch the reward is computed on, a batch of policy actions alone, which
    # normalises away what every policy sample shares; measured to lose the reward's signal
    # (docs/RESULTS.md, `experiments.analyses.reward_probe`). "none": the ResNet has no batch norm, as in
    # the reference's Mujoco configs (its Fetch configs use batch norm).
    disc_bn: str = "running"
    disc_pretrain_steps: int = 100
    # |logit| bound in the discriminator's loss and the reward (SPEC: 10); beyond it the reward is
    # flat in the action (experiments.analyses.reward_probe reports the share of policy pairs there)
    logit_clip: float = 10.0
    reward_transform: str | None = None  # None: the algorithm's
    reward_scale: float = 1.0
    # data
    expert_episodes: int = 64
    normalise_obs: bool = True
    # lower bound on the normaliser's per-dimension std (0: none). An expert that barely moves in a
    # dimension (the earlier standing ant expert's torso height and orientation: std 0.026 and 0.002) otherwise
    # puts any other state hundreds of stds away, which saturates the discriminator
    obs_std_floor: float = 0.0
    # behaviour cloning: total_steps counts gradient steps. bc_style "mean" (ours): random batches,
    # MSE of tanh(mean); "reference": in-order passes over the expert rows, squared error summed over
    # action dims of a tanh'd policy sample (arc_jax/bc.py)
    bc_batch_size: int = 256
    bc_style: str = "mean"
    # evaluation
    eval_every: int = 5_000
    eval_episodes: int = 20
    # True: the evaluation of the state at a chunk's start rides along the chunk's acting, its
    # episodes stepped in the same vectorised env step as the training envs (no evaluation program,
    # almost no time on an accelerator), when the chunk holds an episode (eval_every / num_envs >=
    # episode_length) and the algorithm acts; else, and with False, a separate rollout after the chunk
    eval_along: bool = False
    # True: each evaluation also runs the sampled (stochastic) policy over `eval_episodes` episodes
    # from the same starts (the reference logs both, "Real Det Return" and "Real Sto Return");
    # the tables report the deterministic policy's
    eval_sampled: bool = False

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"unknown setting(s) {unknown}; valid settings: {sorted(names)}")
        out = {}
        for k, v in d.items():
            if isinstance(v, list):
                v = tuple(v)
            out[k] = v
        return cls(**out)

    def validate(self) -> None:
        """Check every setting against its row of `CHECKS`, in the table's order.

        Raises ConfigError with one line naming the setting, its value and the valid range.
        """
        missing = [f.name for f in dataclasses.fields(self) if f.name not in CHECKS]
        if missing:
            raise ConfigError(f"setting(s) {missing} have no range check: add a row to CHECKS in arc_jax/config.py")
        for name, check in CHECKS.items():
            value = getattr(self, name)
            if not check.holds(value, self):
                raise ConfigError(f"setting '{name}' = {value!r} is out of range; valid: {check.describe(self)}")

    def hash(self) -> str:
        """A short stable digest, stored in checkpoints and exports to tell configs apart.

        Settings added after checkpoints were first written (`_ADDED_LATER`) count only when they
        differ from the default they were added with, so earlier runs keep their hash and resume.
        """
        d = {k: v for k, v in self.to_dict().items() if k not in _ADDED_LATER or v != _ADDED_LATER[k]}
        blob = json.dumps(d, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


# -- the range of every setting ------------------------------------------------------------------
@dataclass(frozen=True)
class Check:
    """The valid values of one setting: a predicate over (value, whole config), the range in words
    (formatted with the config's fields, e.g. "{replay_size}"), and one invalid value (for the tests)."""

    ok: Callable[[Any, TrainConfig], bool]
    valid: str | Callable[[], str]
    bad: Any

    def holds(self, value: Any, cfg: TrainConfig) -> bool:
        try:
            return bool(self.ok(value, cfg))
        except Exception:  # a wrong type (a string where a number belongs), or another setting out of range
            return False

    def describe(self, cfg: TrainConfig) -> str:
        text = self.valid() if callable(self.valid) else self.valid
        return text.format(**cfg.to_dict())


def _int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _at_least(lo: int) -> Check:
    return Check(lambda v, c: _int(v) and v >= lo, f"an integer >= {lo}", lo - 1)


def _up_to_replay_size(lo: int) -> Check:
    valid = f"an integer in {lo} .. replay_size ({{replay_size}})"
    return Check(lambda v, c: _int(v) and lo <= v <= c.replay_size, valid, lo - 1)


def _positive(bad: float = 0.0) -> Check:
    return Check(lambda v, c: _num(v) and v > 0, "a finite number > 0", bad)


def _flag() -> Check:
    return Check(lambda v, c: isinstance(v, bool), "true or false", "yes")


def _sizes() -> Check:
    return Check(lambda v, c: isinstance(v, tuple) and len(v) > 0 and all(_int(n) and n >= 1 for n in v),
                 "a non-empty list of layer sizes >= 1, like [256,256]", ())


def _choice(names: Callable[[], Any], what: str, optional: bool = False) -> Check:
    """One of `names()` (imported when checked: the lists live beside the code that uses them)."""
    none = " or null (the algorithm's)" if optional else ""
    return Check(lambda v, c: (optional and v is None) or v in names(),
                 lambda: f"{what}, one of {', '.join(names())}{none}", "nonsense")


def _algorithms():
    from arc_jax.algorithms import ALGORITHMS

    return tuple(ALGORITHMS)


def _activations():
    from arc_jax.networks import ACTIVATIONS

    return tuple(ACTIVATIONS)


def _bn_modes():
    from arc_jax.ail import BN_MODES

    return BN_MODES


def _transforms():
    from arc_jax.ail import REWARD_TRANSFORMS

    return tuple(REWARD_TRANSFORMS)


def _gp_logits():
    from arc_jax.ail import GP_LOGITS

    return GP_LOGITS


def _bc_styles():
    from arc_jax.bc import BC_STYLES

    return BC_STYLES


# One row per TrainConfig field: a field added without a row fails TrainConfig.validate() and
# tests/test_rundir.py. Rows are checked in this order, so a row may rely on the settings above it
# (num_envs and replay_size come first: other rows are bounded by them).
CHECKS: dict[str, Check] = {
    "algo": _choice(_algorithms, "an algorithm"),
    "num_envs": _at_least(1),
    "replay_size": _at_least(1),
    "total_steps": _at_least(1),
    "episode_length": Check(lambda v, c: v is None or (_int(v) and v >= 1), "an integer >= 1, or null (the env's)", 0),
    "train_every": Check(lambda v, c: _int(v) and v >= 1 and v % c.num_envs == 0 and v <= c.replay_size,
                         "a multiple of num_envs ({num_envs}) in 1 .. replay_size ({replay_size})", 0),
    "loops": _at_least(1),
    "min_steps": _up_to_replay_size(0),
    "batch_size": _up_to_replay_size(1),
    "random_warmup": _flag(),
    "train_terminations": _flag(),
    "hidden": _sizes(),
    "activation": _choice(_activations, "an activation"),
    "actor_lr": _positive(),
    "critic_lr": _positive(),
    "alpha": Check(lambda v, c: _num(v) and v >= 0, "a finite number >= 0", -1.0),
    "learn_alpha": _flag(),
    "target_entropy": Check(lambda v, c: v is None or _num(v), "a finite number, or null (-action_size)", float("nan")),
    "gamma": Check(lambda v, c: _num(v) and 0 <= v < 1, "a number in [0, 1)", 1.5),
    "polyak": Check(lambda v, c: _num(v) and 0 < v <= 1, "a number in (0, 1]", 0.0),
    "critic_steps": _at_least(1),
    "critic_unroll": _at_least(1),
    "loop_unroll": _at_least(1),
    "disc_hidden": _sizes(),
    "disc_blocks": Check(lambda v, c: v is None or (_int(v) and v >= 0),
                         "an integer >= 0, or null (one block per disc_hidden entry)", -1),
    "disc_leaky_slope": Check(lambda v, c: _num(v) and 0 <= v < 1, "a number in [0, 1)", 1.0),
    "disc_activation": _choice(_activations, "an activation"),
    "disc_lr": _positive(),
    "disc_beta1": Check(lambda v, c: _num(v) and 0 <= v < 1, "a number in [0, 1)", 1.0),
    "gp_weight": Check(lambda v, c: _num(v) and v >= 0, "a finite number >= 0", -4.0),
    "disc_bn": _choice(_bn_modes, "a batch-norm mode"),
    "gp_logit": _choice(_gp_logits, "the logit the gradient penalty differentiates"),
    "disc_pretrain_steps": _at_least(0),
    "logit_clip": _positive(),
    "reward_transform": _choice(_transforms, "a reward transform", optional=True),
    "reward_scale": Check(lambda v, c: _num(v) and v != 0, "a finite number other than 0", 0.0),
    "expert_episodes": _at_least(1),
    "normalise_obs": _flag(),
    "obs_std_floor": Check(lambda v, c: _num(v) and v >= 0, "a finite number >= 0 (0: no floor)", -1.0),
    "bc_batch_size": _at_least(1),
    "bc_style": _choice(_bc_styles, "a behaviour-cloning style"),
    "eval_every": _at_least(1),
    "eval_episodes": _at_least(1),
    "eval_along": _flag(),
    "eval_sampled": _flag(),
}
