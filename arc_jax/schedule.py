"""The static schedule of a run: iterations, warm-up, and chunks of one fixed length.

An *iteration* is `train_every` env steps (over `num_envs` vectorised envs) followed, once the
buffer holds `min_steps`, by `loops` times {1 discriminator step, 1 agent step}; for BC it is one
gradient step. A *chunk* is the evaluation interval: `chunk_iterations` iterations in one compiled
`lax.scan`. Every chunk has that length, so a run compiles its training program once; iterations
of a shorter chunk (the budget's end, or a resume from an iteration between evaluations) are
skipped by a condition on the (unbatched) iteration index, and warm-up, the discriminator's
pre-training and training are chosen the same way.

    schedule = Schedule.of(cfg, bc=False)
    schedule.chunks(0)               # [(0, E), (E, 2E), ...]: one chunk, then one evaluation, each
"""

from __future__ import annotations

from dataclasses import dataclass

from arc_jax.config import TrainConfig


@dataclass(frozen=True)
class Schedule:
    steps_per_iteration: int  # env steps per iteration (BC: 1 gradient step)
    warmup_iterations: int  # iterations that only act (buffer below min_steps)
    total_iterations: int
    chunk_iterations: int  # iterations per compiled chunk = the evaluation interval

    @classmethod
    def of(cls, cfg: TrainConfig, bc: bool = False) -> Schedule:
        per = 1 if bc else cfg.train_every
        total = max(1, cfg.total_steps // per)
        warm = 0 if bc else min(-(-cfg.min_steps // cfg.train_every), total)
        every = max(1, cfg.eval_every // per)
        return cls(per, warm, total, min(every, total))

    def chunk_end(self, first: int) -> int:
        """The iteration a chunk from `first` stops at: the next evaluation point, or the budget."""
        return min((first // self.chunk_iterations + 1) * self.chunk_iterations, self.total_iterations)

    def chunks(self, start_iteration: int = 0) -> list[tuple[int, int]]:
        """(first, stop) iterations of each chunk from `start_iteration` to the end of the budget.

        Chunks end at multiples of `chunk_iterations` (the evaluation points) and at the budget.
        """
        out, it = [], start_iteration
        while it < self.total_iterations:
            out.append((it, self.chunk_end(it)))
            it = out[-1][1]
        return out
