name: ant
family: mujoco
backend: mjx
# MJX solver options: Brax's own for its MJX ant (Newton, 1 iteration, 4 line-search iterations), so
# physics=brax is the same; 4 iterations give the shipped expert the same return at 1.6-2x the cost
# per step on the CPU (benchmarks/physics.py).
physics: {solver: newton, iterations: 1, ls_iterations: 4}
episode_length: 1000
num_envs: 100          # vectorised (10 env steps each per training call); train_every and loops keep the paper's ratio
train_every: 1000
loops: 100
min_steps: 5000
replay_size: 200000
total_steps: 3000000
expert_episodes: 1
eval_every: 50000
# The reference's Mujoco discriminator for the ResNet families (its configs' adv_irl.disc: one
# residual block of 128, no batch norm; docs/RESULTS.md, "The reference's Mujoco discriminator").
family_overrides:
  arc: {disc_bn: none, disc_hidden: [128]}
  naive: {disc_bn: none, disc_hidden: [128]}
