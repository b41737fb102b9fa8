"""The ViVa reward for an offline LeRobot dataset: a NEW dataset whose `next.reward` is the reward
the `viva_reward` step gives online (the source is read, never written).

    from viva_lerobot.rewards.relabel import relabel_dataset
    from viva_lerobot.rewards.reward_step import VivaRewardStepConfig

    relabel_dataset("data/demos", "data/demos_viva",
                    VivaRewardStepConfig(value_path="outputs/icvf/run/final", goal_image="goal.png", beta=0.5))

Frame t of a LeRobot dataset holds s_t, a_t and the reward r_t of that step (`next.reward`,
`next.done`: what gym_manipulator records). Its new reward is `viva_reward` with the same settings
as the online step: V(s_t, g) and V(s_{t+1}, g) from the frames of the same episode; the last frame of
an episode has no successor in the data, so s' is that frame itself (what LeRobot's dataset gives
past an episode's end for the `viva_icvf` reward model's delta indices), and with terminal_potential
a frame whose `next.done` is true has m = 0 (lerobot.rl's learner treats `next.done` as terminal).
A dataset without `next.reward` gets r = 0 and the column; one without `next.done` has no terminal.
The frames are read by the toolkit's `EpisodeIndex` (what viva-rl reads prior data with: decoded
once into its frame cache, only the value's key).

Writing: the dataset's files (meta/, data/, videos/, images/, README.md) are copied to a temporary
folder beside the output; there the `next.reward` column of every data file is replaced (schema,
row groups of other columns and video files as they were), the feature added to meta/info.json when
it was missing, its per-episode statistics (meta/episodes) and global ones (meta/stats.json)
recomputed with lerobot's own `compute_episode_stats` / `aggregate_stats`, and meta/viva_relabel.json
records what was done; then the folder is moved into place. An existing output is refused unless
`overwrite` (and then only a LeRobot dataset or an empty folder is replaced, as the converters do).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from viva_lerobot import features as F
from viva_lerobot.errors import VivaError
from viva_lerobot.rewards.reward_step import VivaRewardStepConfig
from viva_lerobot.rl.reward import viva_reward

log = logging.getLogger(__name__)

RELABEL_META_FILE = "meta/viva_relabel.json"
REWARD_SPEC = {"dtype": "float32", "shape": [1], "names": None}  # what gym_manipulator records
COPIED = ("meta", "data", "videos", "images", "README.md", ".gitattributes")  # a LeRobot dataset's files


def viva_rewards(model, viva: VivaRewardStepConfig, index, batch_size: int = 4096) -> dict[str, np.ndarray]:
    """For every frame of `index` (an EpisodeIndex of one dataset): V(s_t), V(s_{t+1}) (the last frame of
    an episode: its own), the env reward r_t, the terminal mask and the ViVa reward."""
    key = model.obs_key
    n = index.num_frames
    v = np.zeros(n, np.float32)
    for s in range(0, n, batch_size):
        rows = np.arange(s, min(n, s + batch_size))
        v[rows] = model.frame_values(torch.from_numpy(np.ascontiguousarray(index.get(key, rows)))).float().cpu().numpy()
    if not np.all(np.isfinite(v)):
        bad = int(np.flatnonzero(~np.isfinite(v))[0])
        raise VivaError(f"the value is NaN or inf on frame {bad} (and maybe others); the rewards would be too")
    nxt = np.arange(n) + 1
    nxt[index.dones] -= 1  # an episode's last frame: its own successor
    r = (index.get(F.REWARD, np.arange(n)).reshape(n).astype(np.float32) if F.REWARD in index.keys
         else np.zeros(n, np.float32))
    done = (index.get(F.DONE, np.arange(n)).reshape(n).astype(bool) if F.DONE in index.keys
            else np.zeros(n, bool))
    masks = torch.from_numpy((~done).astype(np.float32)) if viva.terminal_potential else None
    shaped = viva_reward(torch.from_numpy(r), viva.reward_shift, viva.beta, viva.reward_form, viva.gamma,
                         torch.from_numpy(v), torch.from_numpy(v[nxt]), viva.reward_scale, viva.value_of, masks)
    return {"value": v, "next_value": v[nxt], "env_reward": r, "done": done,
            "reward": shaped.numpy().astype(np.float32)}


def relabel_dataset(source: str | Path, output: str | Path, viva: VivaRewardStepConfig, *,
                    repo_id: str | None = None, output_repo_id: str | None = None, overwrite: bool = False,
                    batch_size: int = 4096, command: str | None = None) -> dict:
    """Write the dataset at `source` again at `output` with `next.reward` the ViVa reward. Returns a summary."""
    from viva_lerobot.data import dataset_folder as writer
    from viva_lerobot.data.index import EpisodeIndex, dataset_columns
    from viva_lerobot.files import check_output_path

    viva.check_settings()
    if batch_size < 1:
        raise VivaError(f"--batch_size must be >= 1, got {batch_size}")
    src = Path(source).expanduser().resolve()
    dst = Path(output).expanduser().resolve()
    if not writer.is_lerobot_dataset(src):
        raise VivaError(f"{src}: not a LeRobot dataset (no meta/info.json)")
    from viva_lerobot.data.local import check_local_dataset

    check_local_dataset(src)  # complete, and its info.json sound, before any work
    if dst == src or src in dst.parents or dst in src.parents:
        raise VivaError(f"--output.root={dst}: the relabelled dataset is a new folder, neither the source {src} "
                        "nor inside or above it (the source is never changed)")
    check_output_path(dst, "--output.root", beside=True, no_glob=True)
    writer.restore_interrupted_replacement(dst)
    if dst.exists() or dst.is_symlink():
        if not dst.is_dir():
            raise VivaError(f"{dst}: exists and is not a folder; choose another --output.root")
        if not overwrite:
            raise VivaError(f"{dst}: output folder already exists (pass --overwrite=true to replace it)")
        writer.check_replaceable(dst)

    model = viva.build_reward_model()
    index = EpisodeIndex([src], repo_ids=[repo_id] if repo_id else None, progress=False,
                         keys=[model.obs_key, *(k for k in (F.REWARD, F.DONE) if k in _features(src))])
    part = index.parts[0]
    glob, ep, _ = dataset_columns(src, part.repo_id, index)
    out = viva_rewards(model, viva, index, batch_size)
    by_index = dict(zip(glob.tolist(), range(len(glob))))

    dst.parent.mkdir(parents=True, exist_ok=True)
    writer.clean_stale_temporaries(dst)
    tmp = writer.tmp_folder_of(dst)
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
        for name in COPIED:
            p = src / name
            if p.is_dir():
                shutil.copytree(p, tmp / name, symlinks=False)
            elif p.is_file():
                shutil.copy2(p, tmp / name)
        info_path = tmp / "meta" / "info.json"
        info = json.loads(info_path.read_text())
        added = F.REWARD not in info["features"]
        if added:
            info["features"][F.REWARD] = dict(REWARD_SPEC)
            info_path.write_text(json.dumps(info, indent=4))
        features = info["features"]
        for path in sorted((tmp / "data").rglob("*.parquet")):
            _replace_reward_column(path, out["reward"], by_index, features)
        ep_stats = _write_episode_stats(tmp, out["reward"], index, ep, features[F.REWARD])
        _write_global_stats(tmp, ep_stats)
        if output_repo_id and (tmp / "meta" / "viva.json").is_file():  # the toolkit's own record names it
            viva_meta = json.loads((tmp / "meta" / "viva.json").read_text())
            viva_meta["repo_id"] = output_repo_id
            (tmp / "meta" / "viva.json").write_text(json.dumps(viva_meta, indent=2))
        summary = _provenance(src, part, viva, model, out, index, added, command, output_repo_id)
        (tmp / RELABEL_META_FILE).write_text(json.dumps(summary, indent=2))
        writer.move_into_place(tmp, dst, overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("relabelled %s -> %s: %d frames", src, dst, index.num_frames)
    return {"path": str(dst), **summary}


def _features(root: Path) -> dict:
    return json.loads((root / "meta" / "info.json").read_text())["features"]


def _replace_reward_column(path: Path, rewards: np.ndarray, by_index: dict[int, int], features: dict) -> None:
    """`next.reward` of one data file set to `rewards` (rows found by the dataset's `index` column); the
    other columns and the schema metadata as they were (the datasets library's feature record updated
    for a column that is new)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.feature_utils import get_hf_features_from_features

    table = pq.read_table(path)
    try:
        rows = np.fromiter((by_index[int(i)] for i in table.column("index").to_numpy()), np.int64, table.num_rows)
    except KeyError as e:
        raise VivaError(f"{path}: frame index {e.args[0]} is in no episode of meta/episodes") from None
    # lerobot reads info.json's shapes as tuples (io_utils.load_info), and so the parquet types it expects.
    hf = get_hf_features_from_features({k: {**v, "shape": tuple(v["shape"])} for k, v in features.items()})
    schema = hf.arrow_schema
    metadata = dict(table.schema.metadata or {})
    values = pa.array(rewards[rows].astype(np.float32), type=pa.float32())
    if F.REWARD in table.column_names:
        kind = table.schema.field(F.REWARD).type  # as the source stores it (a float, or a list of one)
        table = table.set_column(table.column_names.index(F.REWARD), F.REWARD, _as_type(values, kind))
    else:
        table = table.append_column(F.REWARD, _as_type(values, schema.field(F.REWARD).type))
        metadata[b"huggingface"] = schema.metadata[b"huggingface"]
    table = table.replace_schema_metadata(metadata)
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp, compression="snappy")
    os.replace(tmp, path)


def _as_type(values, kind):
    """A float32 column as `kind`: a float type, or a (fixed-size) list of one."""
    import pyarrow as pa

    if pa.types.is_fixed_size_list(kind):
        return pa.FixedSizeListArray.from_arrays(values.cast(kind.value_type), kind.list_size)
    if pa.types.is_list(kind) or pa.types.is_large_list(kind):
        offsets = pa.array(np.arange(len(values) + 1), type=pa.int32() if pa.types.is_list(kind) else pa.int64())
        return type(pa.array([], type=kind)).from_arrays(offsets, values.cast(kind.value_type))
    return values.cast(kind)


def _write_episode_stats(folder: Path, rewards: np.ndarray, index, ep: np.ndarray, spec: dict) -> list[dict]:
    """The `stats/next.reward/*` columns of meta/episodes (lerobot's compute_episode_stats per episode)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.compute_stats import compute_episode_stats

    per_episode = {}
    for s, t in zip(index.ep_start, index.ep_end):
        stats = compute_episode_stats({F.REWARD: rewards[s:t].reshape(-1, 1)}, {F.REWARD: spec})
        per_episode[int(ep[s])] = stats
    for path in sorted((folder / "meta" / "episodes").rglob("*.parquet")):
        table = pq.read_table(path)
        eps = table.column("episode_index").to_pylist()
        missing = [e for e in eps if e not in per_episode]
        if missing:
            raise VivaError(f"{path}: episode {missing[0]} has no frames in the data files")
        metadata = table.schema.metadata
        for stat in per_episode[eps[0]][F.REWARD] if eps else ():
            name = f"stats/{F.REWARD}/{stat}"
            values = [np.asarray(per_episode[e][F.REWARD][stat]).reshape(-1).tolist() for e in eps]
            kind = pa.list_(pa.int64() if stat == "count" else pa.float64())
            if name in table.column_names:
                kind = table.schema.field(name).type
                table = table.set_column(table.column_names.index(name), name, pa.array(values, type=kind))
            else:
                table = table.append_column(name, pa.array(values, type=kind))
        table = table.replace_schema_metadata(metadata)
        tmp = path.with_name(path.name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    return list(per_episode.values())


def _write_global_stats(folder: Path, ep_stats: list[dict]) -> None:
    """meta/stats.json's `next.reward` aggregated from the episodes (lerobot's aggregate_stats); the
    other features' statistics as they were."""
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.io_utils import load_stats, write_stats

    stats = load_stats(folder) or {}
    stats[F.REWARD] = aggregate_stats(ep_stats)[F.REWARD]
    write_stats(stats, folder)


def _provenance(src: Path, part, viva: VivaRewardStepConfig, model, out: dict, index, added: bool,
                command: str | None, output_repo_id: str | None) -> dict:
    from viva_lerobot import __version__

    r = out["reward"]
    return {
        "viva_lerobot_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "command": command,
        "source": {"root": str(src), "repo_id": part.repo_id, "fingerprint": part.fingerprint},
        "repo_id": output_repo_id,
        "reward": viva.settings(),
        "value": {"obs_key": model.obs_key, "obs_shape": list(model.obs_shape),
                  "goal_in_weights": bool(model.config.goal_in_weights)},
        "formula": "next.reward = viva_lerobot.rl.reward.viva_reward(r, reward_shift, beta, reward_form, gamma, "
                   "V(s_t, g), V(s_t+1, g), reward_scale, value_of, masks=1 - next.done if terminal_potential); "
                   "an episode's last frame is its own successor",
        "env_reward": "the source's next.reward" if not added else "none in the source: r = 0",
        "episodes": int(index.num_episodes),
        "frames": int(index.num_frames),
        "reward_range": [float(r.min()), float(r.max())] if len(r) else None,
    }
