"""The one dataset writer that every converter uses.

Episodes (dicts of per-step arrays) become a LeRobot v3 dataset written with lerobot's own
`LeRobotDataset.create / add_frame / save_episode / finalize`. The dataset is written into a
temporary folder beside the destination and moved into place only once it is complete, so a
failed or interrupted conversion leaves neither a folder nor half a dataset behind. A dataset
card (README.md) and `meta/viva.json` record the provenance: source files, converter and
version, the full command, counts of episodes and frames, what was dropped and why, and any
source-specific metadata (for mazes: the corruption goal and radius).

Large sources (thousands of video clips) hand over `ShardedEpisodes` instead of an iterable:
worker processes write each shard as a complete dataset in a work folder beside the
destination, lerobot's `aggregate_datasets` joins them, and a rerun reuses finished shards.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from viva_lerobot import __version__
from viva_lerobot.errors import SourceError, VivaError
from viva_lerobot.features import LEROBOT_INDEX_KEYS
from viva_lerobot.files import check_output_path
from viva_lerobot.invocation import command_line

log = logging.getLogger(__name__)

VIVA_META_FILE = "meta/viva.json"
DEFAULT_TASK = "navigate"


@dataclass
class Episode:
    """One trajectory: `frames[key]` is an array with one row per step; `task` its instruction."""

    frames: dict[str, np.ndarray]
    task: str = DEFAULT_TASK
    source: str = ""  # the file (and position in it) that this episode came from

    def __len__(self) -> int:
        return len(next(iter(self.frames.values()))) if self.frames else 0


@dataclass
class Provenance:
    converter: str
    source_files: list[str] = field(default_factory=list)
    command: str = field(default_factory=command_line)
    dropped: dict[str, int] = field(default_factory=dict)  # reason -> count
    skipped: list[dict[str, str]] = field(default_factory=list)  # per-file reasons (video clips)
    extra: dict[str, Any] = field(default_factory=dict)  # source-specific metadata
    config: dict[str, Any] = field(default_factory=dict)  # the command's fully resolved config
    source_sha256: dict[str, str] = field(default_factory=dict)  # file -> sha256 (filled in by the writer)


class NoEpisodes(VivaError):
    """Every episode of the source was dropped or skipped: there is nothing to write."""


@dataclass
class Shard:
    """One part of a large conversion, written by one worker process as a dataset of its own.

    `read(provenance)` yields the shard's episodes and records what it skips in `provenance`
    (`skipped`, `dropped`, and numbers under `extra["counts"]`, which are summed over shards);
    lists under `extra["per_episode"]` (one entry per written episode) are joined in shard order.
    It must be picklable: a dataclass instance with `__call__`, or a module-level function.
    `name` must change whenever the shard's contents would: a rerun reuses a finished shard
    of the same name.
    """

    name: str
    read: Callable[[Provenance], Iterable[Episode]]


@dataclass
class ShardedEpisodes:
    """Episodes that `write_dataset` writes shard by shard and then aggregates.

    Finished shards wait in `.<output name>.shards/` beside the output; once every shard is
    there, lerobot's `aggregate_datasets` joins them (in this order) into the output, which
    appears atomically, and the work folder is removed.
    """

    shards: list[Shard]
    num_workers: int = 1  # worker processes; 1 writes the shards in this process
    max_shards_per_run: int | None = None  # write at most this many new shards, then stop (rerun to go on)


def shard_name(index: int, identity: Any) -> str:
    """`shard-00012-<hash>`: the position in the plan and a hash of what decides its contents."""
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return f"shard-{index:05d}-{digest}"


def _check_episode(ep: Episode, features: Mapping[str, dict], number: int) -> None:
    where = ep.source or f"episode {number}"
    if len(ep) == 0:
        raise VivaError(f"{where}: episode has no frames")
    missing = [k for k in features if k not in ep.frames]
    if missing:
        raise VivaError(f"{where}: missing feature(s) {missing}")
    n = len(ep)
    for key, spec in features.items():
        arr = ep.frames[key]
        if len(arr) != n:
            raise VivaError(f"{where}: feature {key!r} has {len(arr)} steps, expected {n}")
        shape = tuple(spec["shape"])
        if tuple(arr.shape[1:]) != shape:
            raise VivaError(f"{where}: feature {key!r} has shape {tuple(arr.shape[1:])} per step, expected {shape}")
        if spec["dtype"] in ("image", "video") and arr.dtype != np.uint8:
            raise VivaError(f"{where}: image feature {key!r} has dtype {arr.dtype}, expected uint8")
        if spec["dtype"] not in ("image", "video", "string") and not np.all(np.isfinite(arr.astype(np.float64))):
            raise VivaError(f"{where}: feature {key!r} contains NaN or inf")


def _tmp_path(root: Path) -> Path:
    return root.parent / f".{root.name}.tmp-{os.getpid()}"


def is_lerobot_dataset(folder: Path) -> bool:
    return (Path(folder) / "meta" / "info.json").is_file()


# What a LeRobot dataset folder consists of (lerobot's v3.0 and v2.1 layouts, and this toolkit's
# card and meta/viva.json): top-level entry -> the file suffixes allowed anywhere below it.
# `--overwrite=true` deletes the whole folder, so it may replace only a folder holding nothing else.
_DATASET_LAYOUT = {"meta": (".json", ".jsonl", ".parquet"), "data": (".parquet",), "videos": (".mp4",),
                   "images": (".png", ".jpg", ".jpeg")}
_DATASET_TOP_FILES = ("README.md", ".gitattributes")


def foreign_files(folder: Path, limit: int = 3) -> list[str]:
    """Up to `limit` paths (relative to `folder`) that are not part of a LeRobot dataset: files
    outside the layout above, files of other kinds inside it, links; and meta/info.json itself
    when it is not lerobot's (a JSON object with a codebase_version)."""
    folder = Path(folder)
    found: list[str] = []
    for top in sorted(folder.iterdir()):
        if top.is_symlink() or (top.is_file() and top.name not in _DATASET_TOP_FILES):
            found.append(top.name)
        elif top.is_dir():
            if top.name not in _DATASET_LAYOUT:
                found.append(top.name + "/")
            else:
                for p in sorted(top.rglob("*")):
                    if p.is_symlink() or (not p.is_dir() and p.suffix.lower() not in _DATASET_LAYOUT[top.name]):
                        found.append(str(p.relative_to(folder)))
                        break  # one per folder is enough to name
        elif not top.is_file():  # a socket, a fifo, ...
            found.append(top.name)
        if len(found) >= limit:
            return found
    info = folder / "meta" / "info.json"
    if info.is_file():
        try:
            ok = "codebase_version" in json.loads(info.read_text())
        except (ValueError, TypeError, OSError, UnicodeDecodeError):
            ok = False
        if not ok:
            found.append("meta/info.json (not a LeRobot dataset's)")
    return found[:limit]


def check_output_folder(root: Path, overwrite: bool) -> None:
    """Refuse to write over anything but a LeRobot dataset or an empty folder.

    `--overwrite=true` replaces a dataset; it must never empty a folder of someone's other files. A root
    that could not be written (names too long, below a file, a read-only folder) or read back (glob
    characters) is refused here too, before anything is written. A replacement that a kill interrupted is undone
    first (`restore_interrupted_replacement`)."""
    check_output_path(root, "--dataset.root", beside=True, no_glob=True)
    restore_interrupted_replacement(root)
    if not root.exists() and not root.is_symlink():
        return
    if not root.is_dir():
        raise VivaError(f"{root}: exists and is not a folder; choose another --dataset.root")
    if not overwrite:
        raise VivaError(f"{root}: output folder already exists (pass --overwrite=true to replace it)")
    _check_replaceable(root)


def _check_replaceable(root: Path) -> None:
    """An empty folder, or a LeRobot dataset and nothing else: what --overwrite=true may delete."""
    if not any(root.iterdir()):
        return
    foreign = foreign_files(root)
    if foreign or not is_lerobot_dataset(root):
        shown = ", ".join(foreign) if foreign else ", ".join(sorted(p.name for p in root.iterdir())[:3])
        raise VivaError(f"{root}: --overwrite=true replaces only a LeRobot dataset (meta/, data/, videos/, images/, "
                        f"README.md) or an empty folder, and this one holds other files ({shown}); nothing was "
                        "changed: choose another --dataset.root or move those files yourself")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    return True


def restore_interrupted_replacement(root: Path) -> Path | None:
    """Put back the dataset that an `--overwrite=true` replacement had moved aside when a kill stopped it.

    `_move_into_place` replaces a dataset in two renames (the old one to `.<name>.old-<pid>`, the new one into
    place); SIGKILL between them leaves `root` missing and the old dataset beside it, which the stale clean-up
    would delete. So, when `root` is missing and a dead process's `.old-` folder is there, it is moved back (the
    interrupted command did not finish: its own output is discarded by the clean-up). Returns what was restored."""
    if root.exists() or root.is_symlink() or not root.parent.is_dir():
        return None
    for p in sorted(root.parent.glob(f".{root.name}.old-*")):
        pid = p.name.rpartition("-")[2]
        if p.is_dir() and not p.is_symlink() and pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            os.replace(p, root)
            log.warning("%s: restored the dataset that conversion process %s (no longer running) had moved aside to "
                        "replace it", root, pid)
            return root
    return None


def clean_stale_temporaries(root: Path) -> list[Path]:
    """Remove what killed conversions into `root` left beside it: `.<name>.tmp-<pid>` and
    `.<name>.old-<pid>` folders whose process is gone (SIGKILL skips every clean-up). Returns them."""
    removed = []
    if not root.parent.is_dir():
        return removed
    for p in root.parent.glob(f".{root.name}.*-*"):
        kind, _, pid = p.name[len(root.name) + 2:].rpartition("-")
        if kind not in ("tmp", "old") or not pid.isdigit() or int(pid) == os.getpid() or _pid_alive(int(pid)):
            continue
        log.warning("removing %s, left by conversion process %s that is no longer running", p, pid)
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        removed.append(p)
    return removed


def write_dataset(
    episodes: Iterable[Episode] | ShardedEpisodes,
    *,
    repo_id: str,
    root: str | Path,
    fps: int,
    features: dict[str, dict],
    provenance: Provenance,
    robot_type: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
    total: int | None = None,
    streaming_encoding: bool = True,
) -> Path:
    """Write `episodes` as a LeRobot dataset at `root`, atomically. Returns `root`.

    `features` uses LeRobot's spec (dtype, shape, names) for the user features only; lerobot
    adds its index columns itself. Raises VivaError (with nothing written) on bad episodes.
    `episodes` may be `ShardedEpisodes`: then shards are written by worker processes and
    aggregated (see `_write_sharded`).
    """
    from datasets.utils.logging import disable_progress_bar
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm.auto import tqdm

    disable_progress_bar()  # one bar per conversion, not one per saved episode

    root = Path(root).expanduser().resolve()
    check_output_folder(root, overwrite)
    for k in features:
        if k in LEROBOT_INDEX_KEYS:
            raise VivaError(f"feature {k!r} is reserved by lerobot")
    root.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temporaries(root)
    if isinstance(episodes, ShardedEpisodes):
        return _write_sharded(episodes, repo_id=repo_id, root=root, fps=fps, features=features,
                              provenance=provenance, robot_type=robot_type, overwrite=overwrite, progress=progress)
    tmp = _tmp_path(root)
    shutil.rmtree(tmp, ignore_errors=True)
    has_video = any(f["dtype"] == "video" for f in features.values())
    start = time.time()
    n_episodes = n_frames = 0
    ds = None
    try:
        ds = LeRobotDataset.create(
            repo_id=repo_id,
            fps=fps,
            features={k: dict(v) for k, v in features.items()},
            root=tmp,
            robot_type=robot_type,
            use_videos=has_video,
            streaming_encoding=streaming_encoding and has_video,
        )
        tasks: dict[str, int] = {}
        bar = tqdm(episodes, total=total, desc=f"writing {root.name}", unit="ep", disable=not progress)
        for ep in bar:
            _check_episode(ep, features, n_episodes)
            cols = {k: ep.frames[k] for k in features}
            for t in range(len(ep)):
                frame = {k: _frame_value(v[t], features[k]) for k, v in cols.items()}
                frame["task"] = ep.task
                ds.add_frame(frame)
            ds.save_episode()
            tasks[ep.task] = tasks.get(ep.task, 0) + 1
            n_episodes += 1
            n_frames += len(ep)
            bar.set_postfix(frames=n_frames)
        if n_episodes == 0:
            raise NoEpisodes(f"{provenance.converter}: no episodes to write (all were dropped or the source is empty)")
        ds.finalize()
        _write_provenance(tmp, features, provenance, repo_id=repo_id, fps=fps, episodes=n_episodes,
                          frames=n_frames, tasks=tasks, seconds=time.time() - start)
        _move_into_place(tmp, root, overwrite)
    except BaseException:
        _abort(ds)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("wrote %s: %d episodes, %d frames", root, n_episodes, n_frames)
    return root


def _write_provenance(folder: Path, features: Mapping[str, dict], provenance: Provenance, *, repo_id: str,
                      fps: int, episodes: int, frames: int, tasks: dict[str, int], seconds: float) -> None:
    """meta/viva.json and the dataset card (README.md) of a finished dataset in `folder`."""
    from viva_lerobot.provenance import recipe_of, source_hashes

    if not provenance.source_sha256:
        provenance.source_sha256 = source_hashes(provenance.source_files, progress=True)
    summary = {
        "viva_lerobot_version": __version__,
        "repo_id": repo_id,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "episodes": episodes,
        "frames": frames,
        "fps": fps,
        "tasks": tasks,
        "seconds": round(seconds, 1),
        "recipe": recipe_of(provenance.command) if provenance.command else None,
        **asdict(provenance),
    }
    (folder / VIVA_META_FILE).write_text(json.dumps(summary, indent=2, default=_json_default))
    (folder / "README.md").write_text(dataset_card(summary, features))


def _abort(ds) -> None:
    """Stop lerobot's background writers (video encoder, image threads) before the folder goes."""
    if ds is None:
        return
    try:
        if ds.has_pending_frames():
            ds.clear_episode_buffer()
        ds.finalize()
    except Exception:  # the dataset is being thrown away; the original error is what matters
        log.debug("ignoring an error while aborting the dataset writer", exc_info=True)


def _frame_value(x: np.ndarray, spec: dict):
    if spec["dtype"] in ("image", "video"):
        return x
    if x.ndim == 0:
        x = x.reshape(1)
    return x.astype(spec["dtype"], copy=False)


def _move_into_place(tmp: Path, root: Path, overwrite: bool) -> None:
    if root.exists():
        try:
            if not overwrite:
                raise VivaError("")
            _check_replaceable(root)  # again: the folder may have changed while converting
        except VivaError:
            raise VivaError(f"{root}: a folder appeared there while converting, or files were added to it, and it "
                            "is not a dataset this conversion may replace; the conversion was discarded and that "
                            "folder left as it is") from None
        old = root.parent / f".{root.name}.old-{os.getpid()}"
        os.replace(root, old)
        os.replace(tmp, root)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, root)


# --- sharded writing: worker processes, one dataset per shard, lerobot's aggregation at the end ---

def shard_work_dir(root: Path) -> Path:
    """Where the finished shards of a conversion into `root` wait: `.<name>.shards/` beside it."""
    return root.parent / f".{root.name}.shards"


def _write_sharded(sharded: ShardedEpisodes, *, repo_id: str, root: Path, fps: int, features: dict[str, dict],
                   provenance: Provenance, robot_type: str | None, overwrite: bool, progress: bool) -> Path:
    from tqdm.auto import tqdm

    if sharded.max_shards_per_run is not None and sharded.max_shards_per_run < 1:
        raise VivaError(f"max_shards_per_run must be at least 1, got {sharded.max_shards_per_run}")
    start = time.time()
    work = shard_work_dir(root)
    names = [s.name for s in sharded.shards]
    if len(set(names)) != len(names):
        raise VivaError("shard names must be unique")
    with _WorkDir(work, keep=set(names)) as done:
        pending = [s for s in sharded.shards if s.name not in done]
        if done:
            log.info("resuming: %d of %d shards were written by an earlier run (%s)", len(done), len(names), work)
        todo = pending[: sharded.max_shards_per_run] if sharded.max_shards_per_run else pending
        bar = tqdm(total=len(names), initial=len(names) - len(pending), unit="shard", disable=not progress,
                   desc=f"converting {root.name}")
        args = (work, repo_id, fps, features, robot_type, provenance.converter)
        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints a screen of settings per video otherwise
        try:
            _run_shards(todo, args, sharded.num_workers, bar)
        finally:
            bar.close()
        if len(todo) < len(pending):
            raise VivaError(f"stopped after {len(todo)} new shard(s) as asked (max_shards_per_run); "
                            f"{len(names) - len(pending) + len(todo)} of {len(names)} shards are done in {work}; "
                            "rerun the same command to go on")
        prov = aggregate_shards(work, names, repo_id=repo_id, root=root, fps=fps, features=features,
                                provenance=provenance, overwrite=overwrite, start=start, reused=len(done))
    shutil.rmtree(work, ignore_errors=True)
    log.info("wrote %s from %d shards; %d file(s) skipped (listed in its card)", root, len(names), len(prov.skipped))
    return root


def aggregate_shards(work: Path, names: list[str], *, repo_id: str, root: Path, fps: int, features: dict[str, dict],
                     provenance: Provenance, overwrite: bool, start: float, reused: int) -> Provenance:
    """Join the finished shards `names` of `work` (in this order) into `root` with lerobot's own
    aggregation, write the provenance, move it into place atomically. Returns the merged provenance.
    Used by the in-process writer and by the datatrove engine's final step."""
    from lerobot.datasets.aggregate import aggregate_datasets

    results = [_shard_result(work, n) for n in names]
    written = [n for n, r in zip(names, results) if r["episodes"] > 0]
    prov = _merge_shard_provenance(provenance, results)
    prov.extra["shards"] = {"count": len(names), "reused_from_earlier_run": reused,
                            "without_episodes": len(names) - len(written),
                            "seconds_writing": round(sum(r.get("seconds", 0.0) for r in results), 1)}
    if not written:
        raise NoEpisodes(f"{provenance.converter}: no episodes to write: {len(prov.skipped)} file(s) skipped"
                         + (f", the first: {prov.skipped[0]['file']}: {prov.skipped[0]['reason']}" if prov.skipped else ""))
    tmp = _tmp_path(root)
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        log.info("aggregating %d shards into %s", len(written), root)
        # One video and one data file per shard: appending to a growing file would rewrite it
        # once per shard (quadratic in the number of shards).
        aggregate_datasets([repo_id] * len(written), repo_id, roots=[work / n for n in written], aggr_root=tmp,
                           concatenate_videos=False, concatenate_data=False)
        tasks: dict[str, int] = {}
        for r in results:
            for t, n in r.get("tasks", {}).items():
                tasks[t] = tasks.get(t, 0) + n
        _write_provenance(tmp, features, prov, repo_id=repo_id, fps=fps, episodes=sum(r["episodes"] for r in results),
                          frames=sum(r["frames"] for r in results), tasks=tasks, seconds=time.time() - start)
        _move_into_place(tmp, root, overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return prov


def shard_finished(work: Path, name: str) -> bool:
    """Whether a shard of that name is finished in `work` (a dataset, or a record that it had no episodes)."""
    return (work / name / VIVA_META_FILE).exists() or (work / f"{name}.empty.json").exists()


class _WorkDir:
    """The shard work folder, locked while a conversion uses it; yields the names of finished shards.

    Leftovers of an interrupted shard (temporary folders) and shards that the current plan no
    longer has are removed on entry.
    """

    def __init__(self, path: Path, keep: set[str]):
        self.path, self.keep = path, keep

    def __enter__(self) -> set[str]:
        import fcntl

        self.path.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.path / ".lock", "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise VivaError(f"{self.path}: another conversion into the same output is running") from None
        done = set()
        for p in self.path.iterdir():
            name = p.name.removesuffix(".empty.json")
            if p.name == ".lock":
                continue
            if name in self.keep and (p.is_file() or (p / VIVA_META_FILE).exists()):
                done.add(name)
                continue
            log.info("removing %s from the shard folder (unfinished, or not in this conversion's plan)", p.name)
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        return done

    def __exit__(self, exc_type, exc, tb) -> None:
        """On failure, keep the folder only where a rerun can use it: when it holds finished shards
        with episodes (and the failure is not "nothing to write"); else remove it, lock included."""
        finished = [p for p in self.path.iterdir() if p.is_dir() and (p / VIVA_META_FILE).exists()]
        self._lock.close()
        if exc_type is None:
            return  # the caller removes the folder once the output is in place
        if finished and not issubclass(exc_type, NoEpisodes):
            log.warning("kept %d finished shard(s) in %s: rerun the same command to reuse them "
                        "(or delete that folder to start over)", len(finished), self.path)
            (self.path / ".lock").unlink(missing_ok=True)
            return
        shutil.rmtree(self.path, ignore_errors=True)


def _run_shards(todo: list[Shard], args: tuple, num_workers: int, bar) -> None:
    if num_workers <= 1 or len(todo) <= 1:
        for shard in todo:
            _raise_shard_error(_write_shard(shard, *args))
            bar.update(1)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # forkserver: workers start from a clean process that imported the heavy modules once,
    # not from a fork of this (threaded) one nor a fresh interpreter each.
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["viva_lerobot.data.writer", "lerobot.datasets.lerobot_dataset",
                                type(todo[0].read).__module__])
    from viva_lerobot.distributed import thread_share

    workers = min(num_workers, len(todo))
    # Each worker gets its share of the cores for torch's and OpenCV's pools (a shard may also set
    # its own, smaller share, as the kitchen renderer does): workers that each start a pool of all
    # cores spin-wait on each other's cores.
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                             initargs=(thread_share(workers),)) as pool:
        futures = [pool.submit(_write_shard, shard, *args) for shard in todo]
        try:
            for f in as_completed(futures):
                _raise_shard_error(f.result())
                bar.update(1)
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def _init_worker(threads: int) -> None:
    from viva_lerobot.distributed import limit_threads

    limit_threads(threads)
    # force: an imported module may have configured logging already, without times.
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s", force=True)


def _write_shard(shard: Shard, work: Path, repo_id: str, fps: int, features: dict, robot_type: str | None,
                 converter: str) -> tuple:
    """Write one shard as a dataset in `work/<name>` (or `<name>.empty.json` when nothing in it was usable).

    Returns ("ok",) or the error as plain values, since SourceError does not survive pickling.
    """
    prov = Provenance(converter=converter, command="")
    try:
        write_dataset(shard.read(prov), repo_id=repo_id, root=work / shard.name, fps=fps, features=features,
                      provenance=prov, robot_type=robot_type, overwrite=True, progress=False)
    except NoEpisodes:
        empty = work / f"{shard.name}.empty.json"
        tmp = empty.with_name(f".{empty.name}.tmp-{os.getpid()}")
        tmp.write_text(json.dumps({"episodes": 0, "frames": 0, "tasks": {}, **asdict(prov)}, default=_json_default))
        os.replace(tmp, empty)
    except SourceError as e:
        return ("source_error", e.path, e.problem)
    except VivaError as e:
        return ("error", str(e))
    return ("ok",)


def _raise_shard_error(result: tuple) -> None:
    if result[0] == "source_error":
        raise SourceError(result[1], result[2])
    if result[0] == "error":
        raise VivaError(result[1])


def _shard_result(work: Path, name: str) -> dict:
    p = work / name / VIVA_META_FILE
    return json.loads((p if p.exists() else work / f"{name}.empty.json").read_text())


def _merge_shard_provenance(base: Provenance, results: list[dict]) -> Provenance:
    """The conversion's provenance plus what the shards recorded: skipped files, drops, summed counts."""
    prov = Provenance(**{k: v for k, v in asdict(base).items()})
    counts: dict[str, float] = dict(prov.extra.get("counts", {}))
    per_episode: dict[str, list] = {}
    for r in results:
        prov.skipped.extend(r.get("skipped", []))
        for why, n in r.get("dropped", {}).items():
            prov.dropped[why] = prov.dropped.get(why, 0) + n
        for k, v in r.get("extra", {}).get("counts", {}).items():
            counts[k] = counts.get(k, 0) + v
        for k, v in r.get("extra", {}).get("per_episode", {}).items():
            per_episode.setdefault(k, []).extend(v)
    if counts:
        prov.extra["counts"] = counts
    if per_episode:
        prov.extra["per_episode"] = per_episode
    return prov


def _json_default(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x)}")


def dataset_card(summary: dict, features: Mapping[str, dict]) -> str:
    """A hub-style dataset card (YAML header + markdown) with the dataset's provenance."""
    lines = [
        "---",
        "license: apache-2.0",
        "task_categories:",
        "- robotics",
        "tags:",
        "- LeRobot",
        "- viva-lerobot",
        "configs:",
        "- config_name: default",
        "  data_files: data/*/*.parquet",
        "---",
        f"# {summary['repo_id']}",
        "",
        f"Converted by viva-lerobot {summary['viva_lerobot_version']} with the `{summary['converter']}` "
        f"converter on {summary['created']}.",
        "",
        "## Contents",
        f"- episodes: {summary['episodes']}",
        f"- frames: {summary['frames']} at {summary['fps']} fps",
        f"- tasks: {', '.join(f'{t} ({n})' for t, n in summary['tasks'].items())}",
        "- features: " + ", ".join(f"`{k}` {v['dtype']}{list(v['shape'])}" for k, v in features.items()),
        "",
        "## Provenance",
        f"- command: `{summary['command']}`",
    ]
    recipe = summary.get("recipe")
    if recipe:
        lines.append(f"- recipe: `{recipe['path']}` (sha256 `{recipe['sha256']}`)")
    lines.append("- source files (sha256 of each file's bytes):")
    srcs = summary["source_files"]
    hashes = summary.get("source_sha256") or {}
    lines += [f"  - `{s}`" + (f" sha256 `{hashes[s]}`" if s in hashes else "") for s in srcs[:50]]
    if len(srcs) > 50:
        lines.append(f"  - ... and {len(srcs) - 50} more (see meta/viva.json)")
    dropped = summary["dropped"]
    lines.append("- dropped: " + (", ".join(f"{n} {why}" for why, n in dropped.items()) if dropped else "nothing"))
    if summary["skipped"]:
        lines.append(f"- skipped files: {len(summary['skipped'])}")
        lines += [f"  - `{s['file']}`: {s['reason']}" for s in summary["skipped"][:50]]
    # Per-episode records (one entry per episode) stay in meta/viva.json: the card would be pages long.
    extra = {k: v for k, v in summary["extra"].items() if k != "per_episode"}
    if extra:
        lines += ["", "## Source metadata", "```json", json.dumps(extra, indent=2, default=_json_default), "```"]
    if "per_episode" in summary["extra"]:
        lines += ["", "Per-episode records (" + ", ".join(f"`{k}`" for k in summary["extra"]["per_episode"])
                  + ") are in `meta/viva.json` under `extra.per_episode`."]
    if summary.get("config"):
        lines += ["", "## Resolved config", "The command's config with every default filled in:", "```json",
                  json.dumps(summary["config"], indent=2, default=_json_default), "```"]
    lines += ["", "Full metadata: `meta/viva.json`.", ""]
    return "\n".join(lines)


def read_viva_meta(root: str | Path) -> dict:
    """The provenance written by `write_dataset` (an empty dict for datasets made elsewhere)."""
    p = Path(root) / VIVA_META_FILE
    if not p.exists():
        return {}
    try:
        meta = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise VivaError(f"{p}: damaged provenance file ({e}); reconvert the dataset or delete that file") from e
    if not isinstance(meta, dict):
        raise VivaError(f"{p}: damaged provenance file (a JSON {type(meta).__name__}, not an object); reconvert "
                        "the dataset or delete that file")
    return meta


def push_to_hub(root: str | Path, repo_id: str, private: bool = False) -> None:
    """Upload with lerobot's own `push_to_hub`; offline, fail clearly and keep the local dataset.

    lerobot uploads the folder (README.md included) and then replaces README.md with a card it
    generates from `meta/info.json`. Its card template has a `dataset_description` slot: the body
    of this toolkit's card (the provenance) goes there, and its licence and tags into the card's
    header, so the published card is lerobot's card with the provenance in it.
    """
    from viva_lerobot.data.local import open_local_dataset

    root = Path(root)
    license_, tags, description = _card_parts(root)
    ds = open_local_dataset(root, repo_id)  # a damaged folder is one line, and is never "repaired" from the hub
    try:
        ds.push_to_hub(private=private, license=license_, tags=tags, dataset_description=description)
    except Exception as e:  # the hub client raises many types (connection, auth, http)
        raise VivaError(
            f"push to the hub as {repo_id!r} failed ({type(e).__name__}: {str(e).splitlines()[0][:200]}); "
            f"the local dataset is kept at {root}"
        ) from e


def _card_parts(root: Path) -> tuple[str, list[str], str | None]:
    """(licence, extra tags, markdown body) of the dataset card in `root`, for lerobot's card."""
    from huggingface_hub import DatasetCard

    card_path = root / "README.md"
    if not card_path.exists():
        return "apache-2.0", ["viva-lerobot"], None
    card = DatasetCard.load(card_path)
    data = card.data.to_dict()
    tags = [t for t in data.get("tags") or [] if t != "LeRobot"] or ["viva-lerobot"]
    body = card.text.strip()
    if body.startswith("# "):  # lerobot's template puts the description under its own headings
        body = body.split("\n", 1)[1].lstrip() if "\n" in body else ""
    return data.get("license") or "apache-2.0", tags, body
