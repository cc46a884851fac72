name: arc_airl
activation: tanh
actor_lr: 1.0e-4
critic_lr: 1.0e-4
alpha: 1.0
reward_scale: 1.0
critic_steps: 10
