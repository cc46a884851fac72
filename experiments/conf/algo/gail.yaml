name: gail
activation: relu
actor_lr: 1.0e-3
critic_lr: 1.0e-3
alpha: 0.2
reward_scale: 0.2
critic_steps: 1
