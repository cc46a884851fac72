name: fetch_reach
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
# HEAD; its Fetch configs are configs/samples/agents/arc_ail_robot.yml and standard_ail_robot.yml). The
# FetchReach table runs at these settings. Ours (the three marked ours below, with the penalty on the
# unclipped logit, ours then) against the reference's four, on this task, 2 seeds: better for ARC
# (-0.86 and -0.96 against -1.77 and -1.77), level for the standard rows (docs/RESULTS.md, FetchReach).
random_warmup: true       # ours: uniform random actions until min_steps; the reference acts with the policy (baselines/adv_smm.py:196)
                          # ours with disc_leaky_slope, measured better together: FetchReach, 5 seeds, over the last 5
                          # evaluations ARC-f-MAX-RKL -0.99 and ARC-GAIL -1.11 against the reference's two's -1.18 and
                          # -1.26, every seed of ours above every seed of theirs (level at 25k; docs/RESULTS.md, FetchReach)
disc_hidden: [128, 128]   # the reference's: width 128 (hid_dim); the MLP discriminator's two layers of 128
disc_blocks: null         # ours: one residual block per disc_hidden entry, two; the reference's num_layer_blocks: 2 builds one (baselines/discrim.py:95)
                          # measured: the reference's one block alone takes FetchReach ARC-GAIL from -0.98 to -1.82 (seeds 0-1, docs/RESULTS.md)
disc_leaky_slope: 0.2     # ours, with random_warmup (above); the reference's LeakyReLU is PyTorch's default slope, 0.01
gp_logit: clipped         # the reference's (clamp in discrim.py:110-111); ours, the unclipped logit, measured level, not better:
                          # FetchReach seeds 0-1, ARC-GAIL -0.98 and ARC-f-MAX-RKL -0.82 with it against -0.96 and -0.86;
                          # 5 seeds, -1.09 and -0.79 against -1.10 and -1.03 (docs/RESULTS.md)
disc_bn: running          # ours, measured better than the reference's batch mode (docs/RESULTS.md, "FetchPush, 25k env steps, three seeds: the discriminator's batch norm")
bc_style: mean            # ours (the Fetch tables have no BC row)
# The standard rows (their MLP discriminator has no residual blocks, so of the four only the warm-up
# and the penalty apply) take the reference's warm-up too: ours were level with them, not better, 2 seeds
# (f-MAX-RKL and GAIL -2.13 and -2.94 against the reference's -2.06 and -2.95), and with the reference's
# the 5-seed table's -2.23 and -3.07 against ours, -2.27 and -3.07 (docs/RESULTS.md, FetchReach).
family_overrides:
  standard: {random_warmup: false}
