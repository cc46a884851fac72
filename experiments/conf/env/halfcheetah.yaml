name: halfcheetah
family: mujoco
backend: mjx
episode_length: 1000
num_envs: 100          # vectorised (10 env steps each per training call); train_every and loops keep the paper's ratio
train_every: 1000
loops: 100
min_steps: 5000
replay_size: 200000
total_steps: 3000000
expert_episodes: 1
eval_every: 50000
# HalfCheetah's entropy weight (SPEC section 4), for every family that uses alpha; for the ResNet
# families the reference's Mujoco discriminator (its configs' adv_irl.disc: one residual block of
# 128, no batch norm; docs/RESULTS.md, "The reference's Mujoco discriminator").
family_overrides:
  arc: {alpha: 0.05, disc_bn: none, disc_hidden: [128]}
  standard: {alpha: 0.05}
  naive: {alpha: 0.05, disc_bn: none, disc_hidden: [128]}
