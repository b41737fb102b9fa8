r"""`viva-relabel`: a new LeRobot dataset whose `next.reward` is the ViVa reward (the source is never changed).

    viva-relabel --dataset.root=data/demos --output.root=data/demos_viva \
        --value.path=outputs/icvf/run/final --viva_reward.goal_image=goal.png \
        --viva_reward.beta=0.5 --viva_reward.reward_form=potential --viva_reward.gamma=0.99

`--value.path` is the value (the step's `value_path`); the `--viva_reward.*` settings are those of
`viva-hilserl` (the `viva_reward` processor step,
`viva_lerobot.rewards.reward_step.VivaRewardStepConfig`), so an offline dataset for lerobot.rl's
learner and the actor's online transitions carry the same reward. What is computed and how the
dataset is written: `viva_lerobot.rewards.relabel`. An existing `--output.root` is refused unless
`--overwrite=true`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from viva_lerobot.errors import VivaError
from viva_lerobot.invocation import command_line
from viva_lerobot.refs import DatasetRef, ValueRef
from viva_lerobot.rewards.reward_step import VivaRewardStepConfig
from viva_lerobot.scripts import cli


@dataclass
class RelabelOutputConfig:
    root: Path | None = None  # the new dataset
    repo_id: str | None = None  # recorded in its meta/viva.json and meta/viva_relabel.json


@dataclass
class RelabelConfig:
    dataset: DatasetRef = field(default_factory=DatasetRef)  # the source LeRobot dataset (read only)
    output: RelabelOutputConfig = field(default_factory=RelabelOutputConfig)
    # The value (viva-train's <output_dir>/final), the reward step's value_path; or --viva_reward.pretrained_path.
    value: ValueRef = field(default_factory=ValueRef)
    viva_reward: VivaRewardStepConfig = field(default_factory=VivaRewardStepConfig)
    overwrite: bool = False
    batch_size: int = 4096


def relabel(cfg: RelabelConfig) -> dict:
    from viva_lerobot.rewards.relabel import relabel_dataset

    if cfg.dataset.root is None:
        raise VivaError("--dataset.root is required (the LeRobot dataset to relabel; it is not changed)")
    if cfg.output.root is None:
        raise VivaError("--output.root is required (the new dataset)")
    if cfg.value.path is not None:
        cfg.viva_reward.value_path = str(cfg.value.path)
    if cfg.viva_reward.value_path is None and cfg.viva_reward.pretrained_path is None:
        raise VivaError("--value.path=<viva-train output_dir>/final (or --viva_reward.pretrained_path= a "
                        "saved viva_icvf reward model) is required")
    out = relabel_dataset(cfg.dataset.root, cfg.output.root, cfg.viva_reward, repo_id=cfg.dataset.repo_id,
                          output_repo_id=cfg.output.repo_id, overwrite=cfg.overwrite, batch_size=cfg.batch_size,
                          command=command_line())
    lo, hi = out["reward_range"] or (float("nan"), float("nan"))
    print(f"relabelled {out['frames']} frames ({out['episodes']} episodes) of {cfg.dataset.root}: next.reward is the "
          f"ViVa reward ({cfg.viva_reward.reward_form} form, {lo:.4g} .. {hi:.4g}) -> {out['path']}")
    return out


def main(argv: list[str] | None = None) -> None:
    cli.run("viva-relabel", RelabelConfig, relabel, argv)


if __name__ == "__main__":
    main()
