name: ant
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
disc_bn: batch         # ARC's reward on the policy's batch alone: near 0, so a fall does not pay (docs/RESULTS.md, hopper)
