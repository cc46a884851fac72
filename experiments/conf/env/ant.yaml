name: ant
family: mujoco
backend: mjx
# MJX solver options: Brax's own for its MJX ant (Newton, 1 iteration, 4 line-search iterations). The
# shipped expert (Brax's PPO) was trained under them: with 4 iterations, at 1.6-2x the cost per step on
# the CPU, it falls in every episode (benchmarks/physics.py).
# Floor contacts: OURS. Brax's ant touches the floor with its four feet only, so a folded ant's torso sinks
# through the floor below the healthy height 0.2 and its episode ends; Gym's Ant-v2 (the paper's), whose
# geoms all touch the floor, lies on its torso and goes on. With the torso touching too, a fold no longer
# ends the episode (experiments/fall_probe.py) and the expert keeps its walk (5162 against 5029 on Brax's
# floor, every episode 1000 steps; benchmarks/physics.py). Every body geom, as in Gym, costs the expert a
# third (its legs meet the floor) at twice the cost per step. physics=brax: Brax's own, the feet only.
# The imitation runs still learn to end their episodes there, by a jump above the healthy height 1.0 (on
# Brax's floor too), unless the normaliser's std has a floor (below).
physics:
  solver: newton
  iterations: 1
  ls_iterations: 4
  floor_geoms: [fourth_foot_geom, left_foot_geom, right_foot_geom, third_foot_geom, torso_geom]
episode_length: 1000
num_envs: 100          # vectorised (10 env steps each per training call); train_every and loops keep the paper's ratio
train_every: 1000
loops: 100
min_steps: 5000
replay_size: 200000
total_steps: 3000000
expert_episodes: 1
# obs_std_floor: OURS (the reference normalises by the imitated episode's raw std). The walk holds the
# torso's height and orientation nearly still (std 0.015-0.063), so every state that is not the walk lies
# many stds away, the discriminator's logit passes the clip, the reward is negative wherever the policy
# goes and every row with a critic learns to end its episodes by a jump (ARC from 120k, standard from
# 220k). With a floor of 0.3 the critic targets stay positive, the episodes run to the time limit and ARC
# is above standard in both pairs (docs/RESULTS.md, Ant; the runs without it in its appendix).
obs_std_floor: 0.3
# The reference evaluates once per epoch of 100k env steps (configs/samples/agents/arc_ail.yml:75
# num_steps_per_epoch, baselines/adv_smm.py:194-216). A chunk of 100 iterations holds 1000 steps per
# env, one episode: the evaluation rides along the next chunk's acting (eval_along, arc_jax/acting.py).
eval_every: 100000
eval_along: true
# The reference code's Mujoco choices (Ankur-Deka/Actor-Residual-Critic, HEAD, configs/samples/agents/
# arc_ail.yml, arc_ail_halfcheetah.yml, standard_ail*.yml; each setting labelled where it lives there),
# except one that is ours because docs/RESULTS.md measured it better (and obs_std_floor, above):
# - disc_bn: none is OURS. The reference's Mujoco ARC discriminator has batch norm (adv_irl.disc use_bn: true,
#   arc_ail.yml:96, set by its commit "use_bn config corrected") in training mode everywhere ("batch").
#   With batch norm ("batch", two blocks, slope 0.2) ARC-GAIL on hopper reached the expert and then learned to
#   fall by 1M env steps, 5 seeds (docs/RESULTS.md, "Hopper, the paper's 1M env steps, 5 seeds, on a GPU");
#   without it (one block, slope 0.2) five seeds reach the expert and hold to 1M (docs/RESULTS.md, "Hopper
#   ARC-GAIL at 1M env steps with today's default"). The reference's one-block "batch" discriminator itself
#   has not been run: to run it, disc_bn=batch.
# - disc_hidden [128] + disc_blocks 1: the reference's hid_dim 128, num_layer_blocks: 2 = one residual block
#   (baselines/discrim.py:92-102).
# - disc_leaky_slope 0.01: the reference's (nn.LeakyReLU() default, discrim.py:84).
# - gp_logit clipped: the reference's (the penalty differentiates the clamped output, discrim.py:110-111,
#   adv_smm.py:394-401), for every discriminator (its MLPDisc clamps too, discrim.py:60-61).
# - random_warmup false: the reference's AIL loop acts with the policy from the first step (adv_smm.py:196).
# - BC: the reference's mse_bc (arc_jax/bc.py): in-order batches, a sampled action, raw observations
#   (baselines/bc.py:133), 100 passes over one demo: 1000 rows // 256 = 3 batches a pass, 300 gradient steps.
family_overrides:
  arc: {disc_bn: none, disc_hidden: [128], disc_blocks: 1, disc_leaky_slope: 0.01, gp_logit: clipped, random_warmup: false}
  standard: {gp_logit: clipped, random_warmup: false}
  naive: {disc_bn: none, disc_hidden: [128], disc_blocks: 1, disc_leaky_slope: 0.01, gp_logit: clipped, random_warmup: false}
  bc: {bc_style: reference, normalise_obs: false, total_steps: 300, eval_every: 30}
