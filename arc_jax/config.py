"""TrainConfig: every setting of one training run, flat and hashable (it is a static jit argument)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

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
    # dimension (ant's torso height and orientation while it stands: std 0.026 and 0.002) otherwise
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

    def hash(self) -> str:
        """A short stable digest, stored in checkpoints and exports to tell configs apart.

        Settings added after checkpoints were first written (`_ADDED_LATER`) count only when they
        differ from the default they were added with, so earlier runs keep their hash and resume.
        """
        d = {k: v for k, v in self.to_dict().items() if k not in _ADDED_LATER or v != _ADDED_LATER[k]}
        blob = json.dumps(d, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]
