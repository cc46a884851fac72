name: naive_diff_gail
# the same networks and settings as ARC (appendix E.2)
activation: tanh
actor_lr: 1.0e-4
critic_lr: 1.0e-4
alpha: 1.0
reward_scale: 1.0
critic_steps: 10
