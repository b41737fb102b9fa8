"""Large conversions on datatrove (Hugging Face's engine for large dataset processing), one machine or many.

`viva-convert --engine=datatrove` runs a sharded conversion (the video sources: `ego4d`, `video_folder`;
any source that hands over `ShardedEpisodes`) as two datatrove pipelines:

1. `WriteShards` with N tasks: task r writes the shards r, r + N, r + 2N, ... of the plan (the same plan,
   and the same shard writer, as the in-process path), each a complete LeRobot dataset in the shared work
   folder `.<output>.shards/`. datatrove records each finished task (`<logging_dir>/completions/`), so a
   rerun skips finished tasks; within a task, shards already written are skipped, so a preempted node
   loses at most the shard it was writing.
2. `AggregateShards`, one task, run after every task of (1): lerobot's own aggregation joins the shards
   in plan order into the output (atomically, with the provenance), exactly as the in-process path does;
   the result is the same dataset whichever task wrote which shard.

`LocalPipelineExecutor` runs the tasks as processes on this machine (`--datatrove.workers` at once, each
with its share of the cores); `SlurmPipelineExecutor` submits them as a job array
(`--datatrove.executor=slurm`, docs/scale.md). The in-process path stays the default.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

from viva_lerobot.errors import VivaError

log = logging.getLogger(__name__)
EXECUTORS = ("local", "slurm")


@dataclass
class DatatroveConfig:
    executor: str = "local"  # local | slurm
    tasks: int = 2  # tasks of the shard-writing pipeline (each takes every tasks-th shard)
    workers: int = -1  # local: tasks run at once (-1: all; each gets cores / workers threads); slurm: array parallelism
    logging_dir: str | None = None  # default: inside the work folder, .<output>.shards/datatrove/
    # Slurm only:
    partition: str = "cpu"
    time: str = "04:00:00"
    cpus_per_task: int = 4
    mem_per_cpu_gb: int = 2
    venv_path: str | None = None  # the venv to activate on the nodes (default: this interpreter's)
    job_name: str = "viva-convert"

    def check(self) -> None:
        if self.executor not in EXECUTORS:
            raise VivaError(f"--datatrove.executor must be one of {EXECUTORS}, got {self.executor!r}")
        if self.tasks < 1:
            raise VivaError(f"--datatrove.tasks must be at least 1, got {self.tasks}")

    def concurrent_tasks(self) -> int:
        if self.executor == "slurm":
            return 1  # one task per node: each uses its node's cores
        return self.tasks if self.workers in (-1, 0) else min(self.workers, self.tasks)


def _pipeline_step_base():
    try:
        from datatrove.pipeline.base import PipelineStep
    except ImportError as e:
        raise VivaError("--engine=datatrove needs datatrove: pip install 'viva-lerobot[distributed]'") from e
    return PipelineStep


def _make_steps():
    PipelineStep = _pipeline_step_base()

    class WriteShards(PipelineStep):
        """Task r of N writes shards r, r + N, ... into the work folder (skipping finished ones)."""

        name = "viva-lerobot: write LeRobot shards"
        type = "Writer"

        def __init__(self, shards, work: str, args: tuple):
            super().__init__()
            self.shards, self.work, self.args = shards, work, args

        def run(self, data=None, rank: int = 0, world_size: int = 1):
            from viva_lerobot.data.writer import _raise_shard_error, _write_shard, shard_finished

            work = Path(self.work)
            for i, shard in enumerate(self.shards):
                if i % world_size != rank:
                    continue
                if shard_finished(work, shard.name):
                    self.stat_update("shards reused")
                    continue
                _raise_shard_error(_write_shard(shard, work, *self.args))
                self.stat_update("shards written")
            return data

    class AggregateShards(PipelineStep):
        """One task: lerobot's aggregation of every shard, in plan order, into the output."""

        name = "viva-lerobot: aggregate shards"
        type = "Writer"

        def __init__(self, names: list[str], work: str, kwargs: dict):
            super().__init__()
            self.names, self.work, self.kwargs = names, work, kwargs

        def run(self, data=None, rank: int = 0, world_size: int = 1):
            from viva_lerobot.data.writer import aggregate_shards, shard_finished

            work = Path(self.work)
            missing = [n for n in self.names if not shard_finished(work, n)]
            if missing:
                raise VivaError(f"{work}: {len(missing)} shard(s) are not written (the first: {missing[0]}); "
                                "rerun the conversion to finish them")
            aggregate_shards(work, self.names, **self.kwargs)
            return data

    return WriteShards, AggregateShards


def write_with_datatrove(sharded, *, repo_id: str, root: Path, fps: int, features: dict, provenance,
                         robot_type: str | None, overwrite: bool, cfg: DatatroveConfig) -> Path:
    """Write `sharded` (ShardedEpisodes) into `root` with datatrove executors; see the module docstring."""
    import shutil

    from viva_lerobot.data.dataset_folder import check_output_folder, clean_stale_temporaries
    from viva_lerobot.data.writer import shard_work_dir

    cfg.check()
    WriteShards, AggregateShards = _make_steps()
    root = Path(root).expanduser().resolve()
    check_output_folder(root, overwrite)
    root.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temporaries(root)
    names = [s.name for s in sharded.shards]
    if len(set(names)) != len(names):
        raise VivaError("shard names must be unique")
    work = shard_work_dir(root)
    work.mkdir(parents=True, exist_ok=True)
    logging_dir = Path(cfg.logging_dir) if cfg.logging_dir else work / "datatrove"
    os.environ.setdefault("SVT_LOG", "1")
    args = (repo_id, fps, features, robot_type, provenance.converter)
    start = time.time()
    reused = sum(1 for n in names if (work / n).is_dir() or (work / f"{n}.empty.json").exists())
    write = WriteShards(sharded.shards, str(work), args)
    aggregate = AggregateShards(names, str(work), {"repo_id": repo_id, "root": root, "fps": fps, "features": features,
                                                   "provenance": provenance, "overwrite": overwrite, "start": start,
                                                   "reused": reused})
    if cfg.executor == "local":
        from datatrove.executor import LocalPipelineExecutor

        threads = max(1, _cores() // cfg.concurrent_tasks())
        os.environ["OMP_NUM_THREADS"] = str(threads)  # each task's share of the cores (inherited by the tasks)
        first = LocalPipelineExecutor([write], tasks=cfg.tasks, workers=cfg.workers, logging_dir=str(logging_dir / "shards"))
        last = LocalPipelineExecutor([aggregate], tasks=1, workers=1, logging_dir=str(logging_dir / "aggregate"),
                                     depends=first)
        last.run()
    else:
        from datatrove.executor import SlurmPipelineExecutor

        venv = cfg.venv_path or str(Path(os.sys.executable).parents[1])
        first = SlurmPipelineExecutor([write], tasks=cfg.tasks, time=cfg.time, partition=cfg.partition,
                                      cpus_per_task=cfg.cpus_per_task, mem_per_cpu_gb=cfg.mem_per_cpu_gb,
                                      workers=cfg.workers, job_name=f"{cfg.job_name}-shards", venv_path=venv,
                                      logging_dir=str(logging_dir / "shards"))
        last = SlurmPipelineExecutor([aggregate], tasks=1, time=cfg.time, partition=cfg.partition,
                                     cpus_per_task=cfg.cpus_per_task, mem_per_cpu_gb=cfg.mem_per_cpu_gb,
                                     job_name=f"{cfg.job_name}-aggregate", venv_path=venv, depends=first,
                                     logging_dir=str(logging_dir / "aggregate"))
        last.run()  # submits both jobs; the output appears when the aggregation job has run
        log.info("submitted the conversion of %s to Slurm (logs in %s)", root, logging_dir)
        return root
    if not (root / "meta" / "info.json").exists():
        raise VivaError(f"{root}: the datatrove pipelines finished without writing the dataset; see {logging_dir}")
    shutil.rmtree(work, ignore_errors=True)
    return root


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1
