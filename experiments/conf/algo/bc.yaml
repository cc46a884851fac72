name: bc
# Behaviour cloning: MSE on expert actions, Adam lr 1e-3, batch 256; total_steps counts gradient steps.
activation: relu
actor_lr: 1.0e-3
bc_batch_size: 256
total_steps: 10000
eval_every: 2000
