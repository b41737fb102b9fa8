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

The writer's parts have a module each: the episodes and their checks (data/episodes.py), the output folder's
safety (data/dataset_folder.py), the record and card (data/card.py).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from collections.abc import Iterable, Mapping
from dataclasses import asdict
from pathlib import Path

import numpy as np

from viva_lerobot import __version__
from viva_lerobot.data.card import VIVA_META_FILE, dataset_card, json_default
from viva_lerobot.data.dataset_folder import (
    check_output_folder,
    clean_stale_temporaries,
    move_into_place,
    tmp_folder_of,
)
from viva_lerobot.data.episodes import Episode, NoEpisodes, Provenance, Shard, ShardedEpisodes, check_episode
from viva_lerobot.errors import SourceError, VivaError
from viva_lerobot.features import LEROBOT_INDEX_KEYS

log = logging.getLogger(__name__)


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
    tmp = tmp_folder_of(root)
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
            check_episode(ep, features, n_episodes)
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
        move_into_place(tmp, root, overwrite)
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
    (folder / VIVA_META_FILE).write_text(json.dumps(summary, indent=2, default=json_default))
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
    tmp = tmp_folder_of(root)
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
        move_into_place(tmp, root, overwrite)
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
        tmp.write_text(json.dumps({"episodes": 0, "frames": 0, "tasks": {}, **asdict(prov)}, default=json_default))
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


