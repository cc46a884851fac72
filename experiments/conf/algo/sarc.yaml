name: sarc
# SARC on a known differentiable true reward (driving1d).
activation: tanh
actor_lr: 1.0e-3
critic_lr: 1.0e-3
alpha: 0.01
reward_scale: 1.0
critic_steps: 10
