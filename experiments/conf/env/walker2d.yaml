name: walker2d
family: mujoco
backend: mjx
# MJX solver options (experiments.run physics=brax: Brax's own, the xml's Newton with 4 iterations and
# MuJoCo's 50 line-search iterations). The line search capped at 4, the iterations kept: the shipped
# expert's 20 returns and its first 100 steps' observations are those of Brax's own, at 2-5x less
# per step on the CPU; 1 iteration changes the task (walker2d's expert falls). benchmarks/physics.py.
physics: {solver: newton, iterations: 4, ls_iterations: 4}
episode_length: 1000
num_envs: 100          # vectorised (10 env steps each per training call); train_every and loops keep the paper's ratio
train_every: 1000
loops: 100
min_steps: 5000
replay_size: 200000
total_steps: 5000000
expert_episodes: 1
eval_every: 50000
# The reference's Mujoco discriminator for the ResNet families (its configs' adv_irl.disc: one
# residual block of 128, no batch norm; docs/RESULTS.md, "The reference's Mujoco discriminator").
family_overrides:
  arc: {disc_bn: none, disc_hidden: [128]}
  naive: {disc_bn: none, disc_hidden: [128]}
