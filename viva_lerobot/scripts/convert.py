"""`viva-convert`: turn a data source into a LeRobot dataset.

    viva-convert --source.type=pointmaze --source.maze=medium --source.corrupt=true --dataset.repo_id=local/pm
    viva-convert --source.type=d4rl_maze --source.path=antmaze-large-diverse-v2.hdf5 --dataset.root=out/am
    viva-convert --config_path=recipes/data_pointmaze_medium_corrupt.yaml
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import viva_lerobot.converters  # noqa: F401  (registers every --source.type)
from viva_lerobot.converters.base import SourceConfig
from viva_lerobot.converters.pointmaze import PointMazeSource
from viva_lerobot.data.card import push_to_hub, read_viva_meta
from viva_lerobot.data.dataset_folder import check_output_folder
from viva_lerobot.data.datatrove_engine import DatatroveConfig
from viva_lerobot.data.episodes import ShardedEpisodes
from viva_lerobot.data.writer import write_dataset
from viva_lerobot.errors import VivaError
from viva_lerobot.provenance import resolved_config
from viva_lerobot.scripts import cli

ENGINES = ("inprocess", "datatrove")


@dataclass
class ConvertDatasetConfig:
    """The dataset written (`--dataset.repo_id`, `--dataset.root`, as lerobot-record names its output)."""

    repo_id: str = "local/pointmaze_medium"
    # Where the dataset is written; default: lerobot's own location ($HF_LEROBOT_HOME/<repo_id>),
    # where `LeRobotDataset(repo_id)` finds it without being told.
    root: Path | None = None


@dataclass
class ConvertConfig:
    # --help shows the datatrove settings only with --engine=datatrove (viva_lerobot.scripts.cli.help_text).
    HELP_ONLY_WITH: ClassVar[dict[str, tuple[str, tuple[str, ...]]]] = {"datatrove": ("engine", ("datatrove",))}

    source: SourceConfig = field(default_factory=PointMazeSource)
    dataset: ConvertDatasetConfig = field(default_factory=ConvertDatasetConfig)
    overwrite: bool = False
    push_to_hub: bool = False
    private: bool = False
    progress: bool = True
    # inprocess (worker processes of this machine) | datatrove (datatrove executors: local tasks or Slurm;
    # the sharded sources, e.g. ego4d and video_folder; viva_lerobot/data/datatrove_engine.py)
    engine: str = "inprocess"
    datatrove: DatatroveConfig = field(default_factory=DatatroveConfig)


def dataset_root(repo_id: str, root: Path | None) -> Path:
    if root is not None:
        return Path(root).expanduser().resolve()
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(HF_LEROBOT_HOME) / repo_id


def convert(cfg: ConvertConfig) -> Path:
    root = dataset_root(cfg.dataset.repo_id, cfg.dataset.root)
    if cfg.engine not in ENGINES:
        raise VivaError(f"--engine must be one of {ENGINES}, got {cfg.engine!r}")
    check_output_folder(root, cfg.overwrite)  # before the source is read (again when writing)
    if cfg.engine == "datatrove":
        cfg.datatrove.check()
        if hasattr(cfg.source, "num_workers"):  # the plan's decode threads: the cores shared by the tasks at once
            cfg.source.num_workers = cfg.datatrove.concurrent_tasks()
    conv = cfg.source.read()
    conv.provenance.config = resolved_config(cfg)  # recorded in meta/viva.json and the card
    if cfg.engine == "datatrove":
        from viva_lerobot.data.datatrove_engine import write_with_datatrove

        if not isinstance(conv.episodes, ShardedEpisodes):
            raise VivaError(f"--engine=datatrove runs the sharded sources (ego4d, video_folder); "
                            f"--source.type={cfg.source.type} converts in one process")
        write_with_datatrove(conv.episodes, repo_id=cfg.dataset.repo_id, root=root, fps=conv.fps, features=conv.features,
                             provenance=conv.provenance, robot_type=conv.robot_type, overwrite=cfg.overwrite,
                             cfg=cfg.datatrove)
        if cfg.datatrove.executor == "slurm":
            print(f"submitted to Slurm; {root} appears when the aggregation job has run")
            return root
        print(describe(root))
        return root
    write_dataset(
        conv.episodes,
        repo_id=cfg.dataset.repo_id,
        root=root,
        fps=conv.fps,
        features=conv.features,
        provenance=conv.provenance,
        robot_type=conv.robot_type,
        overwrite=cfg.overwrite,
        progress=cfg.progress,
        total=conv.total,
    )
    print(describe(root))
    if cfg.push_to_hub:
        push_to_hub(root, cfg.dataset.repo_id, private=cfg.private)
        print(f"pushed to the hub as {cfg.dataset.repo_id}")
    return root


def describe(root: Path) -> str:
    """A short human summary of a converted dataset: where it is and what it holds."""
    meta = read_viva_meta(root)
    from viva_lerobot.data.local import open_local_metadata

    info = open_local_metadata(root, meta.get("repo_id", root.name))
    lines = [
        f"dataset: {root}",
        f"  repo_id: {info.repo_id}   episodes: {info.total_episodes}   frames: {info.total_frames}   fps: {info.fps}",
        "  features: " + ", ".join(f"{k} {v['dtype']}{list(v['shape'])}" for k, v in info.features.items()
                                   if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")),
    ]
    for why, n in meta.get("dropped", {}).items():
        lines.append(f"  dropped: {n} {why}")
    counts = meta.get("extra", {}).get("counts", {})
    if counts.get("attempts"):  # generated by scripted attempts (roboverse, franka_kitchen)
        # roboverse counts successes and what it kept; franka_kitchen keeps failures and drops successes
        successes = counts.get("successes", counts.get("successes_dropped", 0))
        kept = counts.get("kept", counts.get("failures_kept", 0))
        what = "dropped" if "successes_dropped" in counts else "successful"
        lines.append(f"  attempts: {counts['attempts']}, {what}: {successes} "
                     f"({100 * successes / counts['attempts']:.0f}% successful), kept: {kept}")
    corr = meta.get("extra", {}).get("corruption")
    if corr:
        lines.append(f"  corruption: goal {corr['goal']} radius {corr['radius']} "
                     f"({corr['dropped_episodes']} dropped, {corr['kept_episodes']} kept)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    cli.run("viva-convert", ConvertConfig, convert, argv)


if __name__ == "__main__":
    main()
