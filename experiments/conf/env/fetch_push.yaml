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
# HEAD; its Fetch configs are configs/samples/agents/arc_ail_robot.yml and standard_ail_robot.yml). The
# FetchPush table runs at these settings.
# Ours (the three marked ours below, with the penalty on the unclipped logit, ours then) against the reference's four, on this task, 2 seeds: better for ARC
# (-2.05 and -2.18 against -3.18 and -2.50), level for the standard rows (docs/RESULTS.md, FetchPush).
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
                          # FetchPush seeds 0-1, over the last 5 evaluations -2.65 and -2.41 against -2.62 and -2.52 (docs/RESULTS.md)
disc_bn: running          # ours, measured better than the reference's batch mode (docs/RESULTS.md, "FetchPush, 25k env steps, three seeds: the discriminator's batch norm")
bc_style: mean            # ours (the Fetch tables have no BC row)
# The standard rows (their MLP discriminator has no residual blocks, so of the four only the warm-up
# and the penalty apply) take the reference's warm-up too: ours were level with them, not better, 2 seeds
# (f-MAX-RKL and GAIL -4.26 and -5.46 against the reference's -4.75 and -5.54), and with the reference's
# the 5-seed table's -4.82 and -5.68 against ours, -4.49 and -5.60, within one std (docs/RESULTS.md, FetchPush).
family_overrides:
  standard: {random_warmup: false}
