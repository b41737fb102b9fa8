"""`viva-merge-meta`: rebuild `meta/viva.json` and the card of a dataset merged by lerobot's tools.

    lerobot-edit-dataset --new_repo_id=me/mazes --new_root=data/mazes --operation.type=merge \
        --operation.repo_ids='[me/a, me/b]' --operation.roots='[data/a, data/b]'
    viva-merge-meta --dataset.root=data/mazes --parts='[data/a, data/b]'

lerobot's merge does not carry `meta/viva.json`; this rebuilds it from the parts (in the order
they were merged; checked against the merged episode lengths). See `viva_lerobot.data.merge`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from viva_lerobot.errors import VivaError
from viva_lerobot.refs import DatasetRef
from viva_lerobot.scripts import cli


@dataclass
class MergeMetaConfig:
    dataset: DatasetRef = field(default_factory=DatasetRef)  # the merged dataset (repo_id default: its own)
    parts: list[str] = field(default_factory=list)  # the datasets it was merged from, in order


def merge_meta(cfg: MergeMetaConfig) -> dict:
    from viva_lerobot.data.merge import rebuild_merged_meta

    if cfg.dataset.root is None:
        raise VivaError("--dataset.root=<merged dataset> is required")
    summary = rebuild_merged_meta(cfg.dataset.root, cfg.parts, cfg.dataset.repo_id)
    print(f"{cfg.dataset.root}: meta/viva.json and README.md rebuilt from {len(cfg.parts)} parts "
          f"({summary['episodes']} episodes, {summary['frames']} frames)")
    for key, why in summary["extra_conflicts"].items():
        print(f"  not merged: extra.{key}: {why}")
    return summary


def main(argv: list[str] | None = None) -> None:
    cli.run("viva-merge-meta", MergeMetaConfig, merge_meta, argv)


if __name__ == "__main__":
    main()
