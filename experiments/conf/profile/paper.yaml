# @package _global_
# The SPEC's budgets: nothing changed.
{}
