name: fetch_push
family: fetch
episode_length: null      # the env's own (20 reach, 30 push)
num_envs: 1
train_every: 20
loops: 10
min_steps: 100
replay_size: 10000
total_steps: 25000
expert_episodes: 64
normalise_obs: false      # SPEC section 4 normalises observations by the expert's mean/std on the Mujoco tasks only
eval_every: 2500
