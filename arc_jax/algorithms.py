"""The algorithm table: each name is data (which reward, which critic, which discriminator).

| name                   | learner | critic | reward source  | transform | discriminator |
| ---------------------- | ------- | ------ | -------------- | --------- | ------------- |
| `gail`                 | agent   | q      | discriminator  | gail      | mlp           |
| `f_max_rkl`            | agent   | q      | discriminator  | f_max_rkl | mlp           |
| `arc_gail`             | agent   | c      | discriminator  | gail      | resnet        |
| `arc_f_max_rkl`        | agent   | c      | discriminator  | f_max_rkl | resnet        |
| `naive_diff_gail`      | agent   | none   | discriminator  | gail      | resnet        |
| `naive_diff_f_max_rkl` | agent   | none   | discriminator  | f_max_rkl | resnet        |
| `airl`, `arc_airl`     | agent   | q / c  | discriminator  | airl      | mlp / resnet  |
| `bc`                   | bc      | -      | expert actions | -         | -             |
| `sac`                  | agent   | q      | env (stored)   | -         | -             |
| `sarc`                 | agent   | c      | env reward_fn  | -         | -             |

The critic decides whether the actor differentiates the reward: "q" holds it constant (SAC);
"c" and "none" differentiate r(s, a~) through the discriminator or the known reward.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Algorithm:
    name: str
    family: str  # "standard" | "arc" | "naive" | "bc" | "rl": selects the SPEC's settings
    learner: str = "agent"  # "agent" | "bc"
    critic: str = "q"
    reward_source: str = "disc"  # "disc" | "env" (stored reward) | "env_fn" (differentiable reward)
    transform: str | None = None
    discriminator: str | None = None

    @property
    def imitation(self) -> bool:
        """Whether the algorithm learns from expert demonstrations."""
        return self.reward_source == "disc" or self.learner == "bc"


def _ail(name: str, family: str, critic: str, transform: str, disc: str) -> Algorithm:
    return Algorithm(name, family, critic=critic, transform=transform, discriminator=disc)


ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        _ail("gail", "standard", "q", "gail", "mlp"),
        _ail("f_max_rkl", "standard", "q", "f_max_rkl", "mlp"),
        _ail("airl", "standard", "q", "airl", "mlp"),
        _ail("arc_gail", "arc", "c", "gail", "resnet"),
        _ail("arc_f_max_rkl", "arc", "c", "f_max_rkl", "resnet"),
        _ail("arc_airl", "arc", "c", "airl", "resnet"),
        _ail("naive_diff_gail", "naive", "none", "gail", "resnet"),
        _ail("naive_diff_f_max_rkl", "naive", "none", "f_max_rkl", "resnet"),
        Algorithm("bc", "bc", learner="bc", critic="none", reward_source="expert"),
        Algorithm("sac", "rl", critic="q", reward_source="env"),
        Algorithm("sarc", "rl", critic="c", reward_source="env_fn"),
    )
}


class UnknownAlgorithmError(ValueError):
    pass


def get_algorithm(name: str) -> Algorithm:
    if name not in ALGORITHMS:
        raise UnknownAlgorithmError(f"unknown algo '{name}'; known algos: {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name]


def learner_groups(configs) -> list[list[int]]:
    """Indices of `configs` (TrainConfigs) grouped by shared learner, in order of first appearance.

    Two runs share a learner, and so one vmapped program, when their algorithms differ only in the
    reward transform (e.g. gail and f_max_rkl; arc_gail and arc_f_max_rkl; the Naive-Diff pair) and
    every other setting is equal. The transform then is data per member (`Trainer(transforms=...)`).
    """

    def key(cfg):
        a = get_algorithm(cfg.algo)
        shape = (a.family, a.learner, a.critic, a.reward_source, a.discriminator)
        if a.reward_source != "disc":  # no reward transform to vary: a group of its own
            shape += (a.name,)
        return shape, cfg.replace(algo="", reward_transform=None)

    groups: dict = {}
    for i, cfg in enumerate(configs):
        groups.setdefault(key(cfg), []).append(i)
    return list(groups.values())
