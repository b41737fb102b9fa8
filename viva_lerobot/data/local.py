"""Open a LeRobot dataset from a local folder, and only from there.

lerobot's `LeRobotDataset(repo_id, root=...)` downloads `repo_id` from the hub whenever a local
file it needs is missing: offline that is a traceback about the network, online it quietly fills
the folder with someone else's dataset of that name. Reading a local root must never reach the
network, so `open_local_dataset` first checks that every file the dataset's metadata refers to is
there (one line naming what is missing), and opens it with a subclass whose download step refuses.
"""

from __future__ import annotations

import json
from pathlib import Path

from viva_lerobot.errors import VivaError

_MAX_NAMED = 3


class DamagedDataset(VivaError):
    """A local dataset folder with files missing or unreadable."""


def _names(paths: list[str]) -> str:
    shown = ", ".join(paths[:_MAX_NAMED])
    return shown + (f" and {len(paths) - _MAX_NAMED} more" if len(paths) > _MAX_NAMED else "")


def check_info_numbers(info: dict, where: Path) -> None:
    """The parts of meta/info.json every reader relies on, as lerobot writes them: `features` a table of features
    each with a dtype, `fps` a positive number, the counts non-negative integers (an edited file otherwise fails
    deep inside lerobot or numpy)."""
    import math

    feats = info.get("features")
    if not isinstance(feats, dict) or not feats or not all(isinstance(f, dict) and "dtype" in f for f in feats.values()):
        raise DamagedDataset(f"{where}: damaged dataset metadata (no `features` table of features with a dtype)")
    fps = info.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise DamagedDataset(f"{where}: damaged dataset metadata (fps is {fps!r}; a positive number)")
    for key in ("total_episodes", "total_frames", "total_tasks"):
        n = info.get(key)
        if key in info and (isinstance(n, bool) or not isinstance(n, int) or n < 0):
            raise DamagedDataset(f"{where}: damaged dataset metadata ({key} is {n!r}; a count, 0 or more)")


def check_local_dataset(root: str | Path) -> dict:
    """Check that `root` holds a complete LeRobot v3 dataset; returns its meta/info.json.

    Raises DamagedDataset naming the folder and the first missing or unreadable files."""
    import pyarrow.parquet as pq

    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not root.is_dir():
        raise DamagedDataset(f"{root}: dataset folder not found" if not root.exists()
                             else f"{root}: is a file, not a dataset folder")
    if not info_path.is_file():
        raise DamagedDataset(f"{root}: not a LeRobot dataset (no meta/info.json)")
    try:
        info = json.loads(info_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DamagedDataset(f"{info_path}: damaged dataset metadata ({e})") from e
    if not isinstance(info, dict):
        raise DamagedDataset(f"{info_path}: damaged dataset metadata (a JSON {type(info).__name__}, not an object)")
    check_info_numbers(info, info_path)
    missing = [p for p in ("meta/tasks.parquet",) if not (root / p).is_file()]
    episode_files = sorted((root / "meta" / "episodes").glob("*/*.parquet")) if (root / "meta" / "episodes").is_dir() else []
    if not episode_files:
        missing.append("meta/episodes/*/*.parquet")
    if missing:
        raise DamagedDataset(f"{root}: damaged dataset, missing {_names(missing)}")
    video_keys = [k for k, f in info.get("features", {}).items() if f.get("dtype") == "video"]
    needed: set[str] = set()
    for f in episode_files:
        try:
            table = pq.read_table(f)
        except Exception as e:  # pyarrow raises several types for a damaged file
            raise DamagedDataset(f"{f}: damaged episode metadata ({type(e).__name__}: {e})") from e
        cols = table.column_names
        rows = table.to_pydict()
        for i in range(table.num_rows):
            if "data/chunk_index" in cols and info.get("data_path"):
                needed.add(info["data_path"].format(chunk_index=rows["data/chunk_index"][i],
                                                    file_index=rows["data/file_index"][i]))
            for key in video_keys:
                c = f"videos/{key}/chunk_index"
                if c in cols and info.get("video_path"):
                    needed.add(info["video_path"].format(video_key=key, chunk_index=rows[c][i],
                                                         file_index=rows[f"videos/{key}/file_index"][i]))
    missing = sorted(p for p in needed if not (root / p).is_file())
    if missing:
        raise DamagedDataset(f"{root}: damaged dataset, {len(missing)} file(s) its metadata lists are missing: "
                             f"{_names(missing)} (nothing is downloaded for a local folder)")
    empty = sorted(p for p in needed if (root / p).stat().st_size == 0)
    if empty:
        raise DamagedDataset(f"{root}: damaged dataset, empty file(s) {_names(empty)}")
    return info


def _local_only_class():
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    class LocalLeRobotDataset(LeRobotDataset):
        """LeRobotDataset that never downloads: a local folder lacking data is an error."""

        def _download(self, download_videos: bool = True, *, token=None) -> None:
            raise DamagedDataset(f"{self.root}: lerobot found the local dataset incomplete and would download "
                                 f"{self.repo_id!r} from the hub; refused (a local folder is read as it is)")

    return LocalLeRobotDataset


def open_local_dataset(root: str | Path, repo_id: str | None = None, **kwargs):
    """lerobot's LeRobotDataset for the local folder `root`, checked first and never downloaded
    (`kwargs`: LeRobotDataset's, e.g. `episodes`, `delta_timestamps`)."""
    root = Path(root)
    check_local_dataset(root)
    try:
        return _local_only_class()(repo_id or f"local/{root.name}", root=root, **kwargs)
    except VivaError:
        raise
    except Exception as e:  # a damaged parquet, a metadata inconsistency: name the folder, keep it one line
        text = " ".join(str(e).split())[:300]
        raise DamagedDataset(f"{root}: cannot read the dataset ({type(e).__name__}: {text})") from e


def open_local_metadata(root: str | Path, repo_id: str | None = None):
    """lerobot's LeRobotDatasetMetadata of a checked local folder."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    root = Path(root)
    check_local_dataset(root)
    try:
        return LeRobotDatasetMetadata(repo_id or f"local/{root.name}", root=root)
    except Exception as e:
        text = " ".join(str(e).split())[:300]
        raise DamagedDataset(f"{root}: cannot read the dataset metadata ({type(e).__name__}: {text})") from e
