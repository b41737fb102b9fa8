"""`viva-progress`: per-frame progress of a LeRobot dataset for LeRobot's RA-BC sample weighting.

    viva-progress --value.path=outputs/icvf/run/final --dataset.root=data/so100_pick
    lerobot-train ... --sample_weighting.type=rabc \
        --sample_weighting.progress_path=data/so100_pick/viva_progress.parquet

For every frame s_t of every episode: V(s_t, g) of a value saved by `viva-train`, min-max normalised to [0, 1]
over the whole dataset (`--normalise=dataset`, the default: an episode that never nears the goal keeps low
progress and small steps, so RA-BC weights it below one that gets there), or within each episode
(`--normalise=episode`: lerobot's own `normalize_rewards`, TOPReward's RA-BC writer; every episode then rises to 1,
successful or not), written as the parquet file that
lerobot 0.6.1's `RABCWeights` (lerobot/rewards/sarm/rabc.py) reads: columns `index`,
`episode_index`, `frame_index` (int64, the dataset's own) and `progress_sparse`,
`progress_dense` (float32; the same numbers, since a value has one head: either
`--sample_weighting.head_mode` reads it). The goal g (`--goal.*`, `viva_lerobot.rl.prior.GoalConfig`): by
default the task's goal where the dataset labels success (`next.success`, else `next.reward` > 0;
viva_lerobot/data/labels.py): the frame the first successful episode's successful step reached; without labels
each episode's own last frame; or one goal given for every episode: a frame of a LeRobot dataset
(`--goal.dataset.root`, `--goal.episode`, `--goal.frame` or `--goal.at_success`), an image or .npy file
(`--goal.file`) or a state (`--goal.state`). The parquet's schema metadata holds
`reward_model_path` (the key lerobot's own writers use) and `viva_progress` (JSON: the value,
the goal, the dataset and its fingerprint, the normalisation, the toolkit version, the command).
The file is written to a temporary name and renamed, so a reader never sees half of it; it is checked before any
work (viva_lerobot/outputs.py): never an input nor inside one (but a file at the top of the weighted dataset, the
default), and an existing file is replaced only when viva-progress wrote it.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from viva_lerobot.data.index import dataset_columns
from viva_lerobot.device import resolve_device
from viva_lerobot.errors import VivaError
from viva_lerobot.invocation import command_line
from viva_lerobot.outputs import check_output_file
from viva_lerobot.outputs import resolve as resolve_output
from viva_lerobot.refs import DatasetRef, ValueRef
from viva_lerobot.rl.prior import GoalConfig
from viva_lerobot.scripts import cli

log = logging.getLogger(__name__)

DEFAULT_FILENAME = "viva_progress.parquet"
PROGRESS_COLUMNS = ("index", "episode_index", "frame_index", "progress_sparse", "progress_dense")
METADATA_KEY = b"viva_progress"
NORMALISATIONS = {
    "dataset": "min-max over the whole dataset (a constant value: 1)",
    "episode": ("min-max within each episode (lerobot.rewards.topreward.compute_rabc_weights.normalize_rewards; "
                "one frame or a constant value: 1)"),
}


ValuePathConfig = ValueRef  # the names these had before viva_lerobot.refs
ProgressDatasetConfig = DatasetRef


@dataclass
class ProgressConfig:
    value: ValueRef = field(default_factory=ValueRef)  # a folder written by viva-train (<output_dir>/final)
    dataset: DatasetRef = field(default_factory=DatasetRef)
    # Default (none of dataset / file / state given): each episode's own last frame.
    goal: GoalConfig = field(default_factory=GoalConfig)
    output_path: Path | None = None  # default: <dataset.root>/viva_progress.parquet
    normalise: str = "dataset"  # dataset (over all frames) | episode (within each, TOPReward's)
    # Each episode's own last frame as its goal even where the dataset labels success (with --normalise=episode:
    # TOPReward's form of RA-BC progress); a goal given with --goal.* wins.
    goal_per_episode: bool = False
    batch_size: int = 4096
    device: str | None = None  # None: the GPU when there is one (cuda, else mps), else cpu (viva_lerobot.device)

    def __post_init__(self):
        self.device = resolve_device(self.device)
        if self.normalise not in NORMALISATIONS:
            raise VivaError(f"--normalise must be one of {', '.join(NORMALISATIONS)}, got {self.normalise!r}")


def episode_progress(values: np.ndarray) -> np.ndarray:
    """One episode's values as progress in [0, 1], normalised as lerobot's RA-BC writers do."""
    from lerobot.rewards.topreward.compute_rabc_weights import normalize_rewards

    return normalize_rewards(np.asarray(values, np.float64))


def goal_source(goal: GoalConfig) -> dict:
    """What the goal was, for the provenance record."""
    from viva_lerobot.provenance import file_sha256

    if goal.state is not None:
        return {"source": "state", "state": [float(x) for x in goal.state]}
    if goal.file is not None:
        path = Path(goal.file)
        return {"source": "file", "file": str(path.resolve()),
                "sha256": file_sha256(path) if path.is_file() else None}
    if goal.dataset.is_set():
        return {"source": "dataset", "dataset": str(Path(goal.dataset.root).expanduser().resolve()),
                "episode": goal.episode, **({"at_success": True} if goal.at_success else {"frame": goal.frame})}
    return {"source": "episode_end", "description": "each episode's own last frame"}


def fixed_goal(goal: GoalConfig, value) -> np.ndarray | None:
    """The one goal of every episode, or None for each episode's own last frame."""
    from viva_lerobot.rl.prior import goal_observation

    if not goal.is_given():
        return None
    # No dataset is refused as the goal's source: weighting imitation data by progress toward a
    # frame of that same data (a successful demonstration's end) is what RA-BC is for.
    return goal_observation(goal, value.key, value.shape, trained_on=[])


def compute_progress(value, index, goal: np.ndarray | None, batch_size: int = 4096,
                     normalise: str = "dataset") -> tuple[np.ndarray, np.ndarray]:
    """(V(s_t, g), progress) for every frame of `index`: g is `goal`, or each episode's last frame; progress is V
    min-max normalised over the dataset or within each episode (`normalise`)."""
    raw = np.zeros(index.num_frames, np.float32)
    progress = np.zeros(index.num_frames, np.float32)
    for e, (s, t) in enumerate(zip(index.ep_start, index.ep_end)):
        obs = index.get(value.key, np.arange(s, t))
        g = goal if goal is not None else np.array(obs[-1])
        v = value.values(obs, g, batch_size)
        if not np.all(np.isfinite(v)):
            raise VivaError(f"the value is NaN or inf on episode {e} (frames {s}..{t - 1}); RA-BC would skip "
                            "those frames silently")
        raw[s:t] = v
        progress[s:t] = episode_progress(v)
    if normalise == "dataset" and len(raw):
        lo, hi = float(raw.min()), float(raw.max())
        progress = ((raw - lo) / (hi - lo)).astype(np.float32) if hi > lo else np.ones_like(raw)
    return raw, progress


def task_goal(value, index) -> tuple[np.ndarray | None, dict | None]:
    """The default goal where `index` labels success (viva_lerobot/data/labels.py): the frame the first successful
    episode's successful step reached, and its record; (None, None) without labels or successes."""
    from viva_lerobot.data import labels

    key = labels.label_key(index.keys)
    successes, name = labels.episode_successes(index, key)
    if successes is None or not successes.any():
        return None, None
    row = labels.success_frame(index, -1, key)
    episode = int(np.flatnonzero(successes)[0])
    return (np.asarray(index.get(value.key, np.array([row]))[0]),
            {"source": "task_success", "episode": episode, "frame": int(row - index.ep_start[episode]), "label": name,
             "description": f"the frame episode {episode}'s first successful step reached ({name})"})


def write_progress_parquet(path: Path, index: np.ndarray, episode_index: np.ndarray, frame_index: np.ndarray,
                           progress: np.ndarray, provenance: dict) -> Path:
    """The RA-BC progress file, sorted by `index`, written atomically (temporary file + os.replace)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    order = np.argsort(index, kind="stable")
    p = np.asarray(progress, np.float32)[order]
    table = pa.table({
        "index": np.asarray(index, np.int64)[order],
        "episode_index": np.asarray(episode_index, np.int64)[order],
        "frame_index": np.asarray(frame_index, np.int64)[order],
        "progress_sparse": p,
        "progress_dense": p.copy(),
    }).replace_schema_metadata({b"reward_model_path": str(provenance["value"]["path"]).encode(),
                                METADATA_KEY: json.dumps(provenance).encode()})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _is_progress_file(path: Path) -> bool:
    """Whether `path` is a progress file viva-progress wrote (its schema carries the viva_progress record)."""
    import pyarrow.parquet as pq

    return METADATA_KEY in (pq.read_schema(path).metadata or {})


def read_provenance(path: Path) -> dict:
    """The `viva_progress` record of a progress file written by viva-progress."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    if METADATA_KEY not in meta:
        raise VivaError(f"{path}: not written by viva-progress (no {METADATA_KEY.decode()} metadata)")
    return json.loads(meta[METADATA_KEY])


def progress(cfg: ProgressConfig) -> dict:
    from viva_lerobot import __version__
    from viva_lerobot.data.index import EpisodeIndex
    from viva_lerobot.rl.frozen_value import FrozenValue

    if cfg.value.path is None:
        raise VivaError("--value.path is required (a folder written by viva-train, e.g. <output_dir>/final)")
    if cfg.dataset.root is None:
        raise VivaError("--dataset.root is required (the LeRobot dataset to weight)")
    if cfg.batch_size < 1:
        raise VivaError(f"--batch_size must be >= 1, got {cfg.batch_size}")
    root = resolve_output(cfg.dataset.root, "--dataset.root")
    # The output is checked before any work (viva_lerobot/outputs.py): never an input or inside one, but a file at
    # the top of the dataset it weights (LeRobot's place for RA-BC progress); never a file viva-progress did not write.
    out = check_output_file(cfg.output_path if cfg.output_path is not None else root / DEFAULT_FILENAME,
                            "--output_path", "viva-progress", owned=_is_progress_file,
                            inputs={"dataset": root, "value": cfg.value.path, "goal dataset": cfg.goal.dataset.root,
                                    "goal file": cfg.goal.file},
                            top_file_of=["dataset"])
    from viva_lerobot.data.labels import LABEL_KEYS
    from viva_lerobot.data.local import open_local_metadata

    value = FrozenValue(Path(cfg.value.path), cfg.device)
    goal = fixed_goal(cfg.goal, value)
    features = open_local_metadata(root, cfg.dataset.repo_id).features
    index = EpisodeIndex([root], repo_ids=[cfg.dataset.repo_id] if cfg.dataset.repo_id else None,
                         keys=[value.key, *(k for k in LABEL_KEYS if k in features and k != value.key)], progress=False)
    goal_record = goal_source(cfg.goal)
    if goal is None and not cfg.goal_per_episode:  # the task's goal where the data labels success, else each episode's end
        goal, found = task_goal(value, index)
        goal_record = found or goal_record
    part = index.parts[0]
    glob, ep, frame = dataset_columns(root, part.repo_id, index)
    raw, prog = compute_progress(value, index, goal, cfg.batch_size, cfg.normalise)
    card = getattr(value.model, "card_info", None) or {}
    provenance = {
        "viva_lerobot_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "command": command_line(),
        "value": {"path": str(Path(cfg.value.path).expanduser().resolve()), "obs_key": value.key,
                  "obs_shape": list(value.shape), "model_type": value.model.config.type,
                  "steps": card.get("steps"),
                  "trained_on": [d.get("repo_id") or d.get("root") for d in card.get("datasets") or []]},
        "goal": goal_record,
        "dataset": {"repo_id": part.repo_id, "root": str(root), "fingerprint": part.fingerprint,
                    "episodes": int(index.num_episodes), "frames": int(index.num_frames)},
        "progress": f"V(s_t, g), {NORMALISATIONS[cfg.normalise]}",
        "normalise": cfg.normalise,
        "columns": {"progress_sparse": "the progress", "progress_dense": "the same progress (a value has one head)"},
        "value_range": [float(raw.min()), float(raw.max())] if len(raw) else None,
    }
    existed = out.exists()
    write_progress_parquet(out, glob, ep, frame, prog, provenance)
    print(f"progress of {index.num_frames} frames ({index.num_episodes} episodes) toward "
          f"{provenance['goal'].get('description') or cfg.goal.describe()} -> {out}"
          + (" (replaced)" if existed else ""))
    print(f"  lerobot-train ... --sample_weighting.type=rabc --sample_weighting.progress_path={out}")
    return {"path": str(out), "frames": int(index.num_frames), "episodes": int(index.num_episodes),
            "provenance": provenance}


def main(argv: list[str] | None = None) -> None:
    cli.run("viva-progress", ProgressConfig, progress, argv)


if __name__ == "__main__":
    main()
