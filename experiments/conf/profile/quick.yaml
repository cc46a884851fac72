# @package _global_
# A small budget that finishes on a 2-core laptop CPU in minutes (what `python -m experiments.run`
# with no arguments runs). The settings and networks are the paper's; only the budget is cut.
total_steps: 3000
eval_every: 1000
seeds: 2
