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
normalise_obs: false      # the reference's (arc_ail_robot.yml adv_irl.normalize: false); SPEC section 4 normalises on the Mujoco tasks only
eval_every: 2500
# The reference code's choices, each labelled as ours or the reference's (Ankur-Deka/Actor-Residual-Critic,
# HEAD; its Fetch configs are configs/samples/agents/arc_ail_robot.yml and standard_ail_robot.yml). Ours
# (random warm-up, two blocks, slope 0.2, the penalty on the unclipped logit) against the reference's four,
# on this task, 2 seeds: better for ARC (-2.05 and -2.18 against -3.18 and -2.50), level for the standard
# rows (docs/RESULTS.md, FetchPush). Which of them makes the difference was measured on FetchReach: the two
# blocks, so they are ours and the rest the reference's (as in fetch_reach.yaml).
random_warmup: false      # the reference's: the policy acts from the first step (baselines/adv_smm.py:196); ours, uniform random
                          # actions until min_steps, measured level, not better: FetchReach ARC-GAIL seeds 0-1, -0.98 with
                          # ours against -0.93 with the reference's (docs/RESULTS.md, FetchReach, "One setting at a time")
disc_hidden: [128, 128]   # the reference's: width 128 (hid_dim); the MLP discriminator's two layers of 128
disc_blocks: null         # ours: one residual block per disc_hidden entry, two; the reference's num_layer_blocks: 2 builds one (baselines/discrim.py:95)
                          # measured: the reference's one block alone takes FetchReach ARC-GAIL from -0.98 to -1.82 (seeds 0-1, docs/RESULTS.md)
gp_logit: clipped         # the reference's (clamp in discrim.py:110-111); ours, the unclipped logit, measured level, not better:
                          # FetchReach seeds 0-1, ARC-GAIL -0.98 and ARC-f-MAX-RKL -0.82 with it against -0.96 and -0.86;
                          # FetchPush seeds 0-1, over the last 5 evaluations -2.65 and -2.41 against -2.62 and -2.52 (docs/RESULTS.md)
disc_bn: running          # ours, measured better than the reference's batch mode (docs/RESULTS.md, "FetchPush, 25k env steps, three seeds: the discriminator's batch norm")
bc_style: mean            # ours (the Fetch tables have no BC row)
# The ResNet discriminator's LeakyReLU (the ARC and Naive-Diff rows; the standard rows' MLP has none): the
# reference's slope, PyTorch's default 0.01 (discrim.py:84); ours, 0.2, measured level, not better: FetchReach
# ARC-GAIL seeds 0-1, -0.98 with ours against -1.08 ± 0.20 with the reference's (as above).
family_overrides:
  arc: {disc_leaky_slope: 0.01}
  naive: {disc_leaky_slope: 0.01}
