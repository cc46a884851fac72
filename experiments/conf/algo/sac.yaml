name: sac
# Plain SAC on the env's true reward (experts), learned temperature.
activation: relu
actor_lr: 3.0e-4
critic_lr: 3.0e-4
alpha: 0.2
learn_alpha: true
reward_scale: 1.0
critic_steps: 1
