"""The paper's analyses, each a command: `python -m experiments.analyses.<name>`.

gridworld (appendix E.1), gradient_accuracy (D.2), snr (A.2), theorem2 (A.1), driving_report (every
algorithm on the driving toy), reward_probe (what an AIL run's reward sees).
"""
