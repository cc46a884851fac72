# python -m experiments.run env=<env> algo=<algo> [seeds=N] [total_steps=N] [run_dir=PATH] [key=value ...]
# Any TrainConfig setting can be given at the top level (e.g. alpha=0.5 critic_steps=5) and wins
# over the env's and the algorithm's files; env.<key>= and algo.<key>= edit those files' values.
defaults:
  - _self_
  - env: fetch_reach
  - algo: arc_gail
  - profile: paper

seeds: 5
run_dir: null          # default: runs/<env>-<algo>-<time>
resume: false          # continue the run in run_dir from its last checkpoint
demo: null             # default: envs/demos/<env>.npz
backend: null          # Brax physics backend for the Mujoco tasks (default: the env file's)
physics: env           # MJX solver options of the Mujoco tasks: env (the env file's physics:) or brax (Brax's own)
devices: 1             # 1, a count, or "all": seeds are split across local devices
checkpoint_every: 1    # evaluations between checkpoints
progress: true
tensorboard: true
eval_seed: 12345
time_budget_s: null    # stop at the first evaluation past this many seconds (resume later)
keep_policies: false   # each seed's evaluated policy at every evaluation: <run_dir>/policies/step<N>_seed<S>.npz (numpy bridge)
