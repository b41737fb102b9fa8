"""ICVF training with accelerate: the same code runs on this CPU and on many GPUs.

Reading order: the frame index the trainer reads from, the batch stream (sampler + frame fetch
+ crop augmentation, run by DataLoader workers), checkpoints, and `train`, the loop itself.

- Data: every batch is a pure function of (seed, process rank, step): the stream seeds a fresh
  numpy Generator per step, so workers, kills and resumes do not change what is sampled, and a
  resumed run continues the exact same loss curve.
- Checkpoints: output_dir/checkpoints/<step>/ (model, target, optimizer, RNG states, step, the
  config), written to a temporary folder and moved into place with os.replace; `last` is a
  symlink to the newest one. `--resume=true` continues from it to the same final step count.
- Outputs: output_dir/final/ (ICVFValue.from_pretrained reads it), metrics.json, log.jsonl
  (one line per logged step), train_config.yaml and the tracker's logs (tensorboard or wandb).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import os
import random
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import draccus
import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch.utils.data import DataLoader, IterableDataset, get_worker_info
from tqdm import tqdm

from viva_lerobot.errors import VivaError
from viva_lerobot.features import OBS_STATE, is_image_key
from viva_lerobot.files import check_output_path, read_json_object, read_jsonl
from viva_lerobot.icvf.config import TrainConfig, model_config_from_dict, model_config_to_dict
from viva_lerobot.icvf.loss import icvf_loss, polyak_update
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.icvf.sampler import ICVFSampler

log = logging.getLogger(__name__)

CHECKPOINTS_DIR = "checkpoints"
LAST_LINK = "last"
FINAL_DIR = "final"
LOG_FILE = "log.jsonl"
METRICS_FILE = "metrics.json"
CONFIG_FILE = "train_config.yaml"


CHECKSUMS_FILE = "checksums.json"
# A checkpoint is "healthy" when its weights are finite and below this bound and its loss is finite and
# within LOSS_BLOWUP of the lowest loss of the run so far. A value net's weights are O(1); a diverging
# update sends them far past the bound long before the loss itself turns inf.
WEIGHT_BOUND = 1e6
LOSS_BLOWUP = 1e3


class NonFiniteLossError(VivaError):
    def __init__(self, step: int, value: float, healthy: Path | None, latest: Path | None = None,
                 latest_why: str = ""):
        if healthy is not None:
            kept = f"the last healthy checkpoint is {healthy}"
            if latest is not None and latest != healthy:
                kept += f" (the later {latest.name} is not: {latest_why})"
        elif latest is not None:
            kept = f"no healthy checkpoint was written ({latest} is not: {latest_why})"
        else:
            kept = "no checkpoint was written yet"
        super().__init__(
            f"non-finite loss ({value}) at step {step}: training stopped before applying that update; {kept}. "
            "Lower the learning rate (--optimizer.lr) or check the data for NaN/inf."
        )
        self.step = step
        self.healthy = healthy


# --- the frame index ----------------------------------------------------------------------------


class FrameIndex(Protocol):
    """What the trainer reads: viva_lerobot.data.index.EpisodeIndex, or ArrayIndex below."""

    num_frames: int
    dones: np.ndarray  # (N,) bool, True at every episode's last frame
    dataset_of_frame: np.ndarray  # (N,) int
    keys: Sequence[str]
    image_keys: Sequence[str]

    def get(self, key: str, idx: np.ndarray) -> np.ndarray: ...


class ArrayIndex:
    """A FrameIndex over in-memory arrays (synthetic data, tests and benchmarks)."""

    def __init__(self, frames: dict[str, np.ndarray], dones: np.ndarray, dataset_of_frame: np.ndarray | None = None,
                 name: str = "<in-memory>"):
        self.frames = frames
        self.dones = np.asarray(dones, dtype=bool)
        self.num_frames = len(self.dones)
        for key, arr in frames.items():
            if len(arr) != self.num_frames:
                raise VivaError(f"{name}: {key!r} has {len(arr)} frames, dones has {self.num_frames}")
        self.dataset_of_frame = (np.zeros(self.num_frames, dtype=np.int64) if dataset_of_frame is None
                                 else np.asarray(dataset_of_frame))
        self.keys = list(frames)
        self.image_keys = [k for k in self.keys if is_image_key(k)]
        self.roots = [name]

    def get(self, key: str, idx: np.ndarray) -> np.ndarray:
        return self.frames[key][idx]


def open_index(cfg: TrainConfig, share: tuple[int, int] | None = None) -> FrameIndex:
    """The episode index and frame cache of the configured dataset(s); with `share` (rank, world)
    only that process's share of the episodes."""
    from viva_lerobot.data.index import EpisodeIndex  # the dataset layer (foundation issue)

    roots = dataset_roots(cfg)
    repo_ids = [cfg.dataset.repo_id] if isinstance(cfg.dataset.repo_id, str) else cfg.dataset.repo_id
    if repo_ids is not None and len(repo_ids) != len(roots):
        raise VivaError(f"got {len(repo_ids)} dataset.repo_id for {len(roots)} dataset.root")
    # With the observation named, only it is read: datasets with other extra features mix (COG
    # datasets of different tasks carry different `next.info.*` flags).
    keys = [cfg.dataset.obs_key] if cfg.dataset.obs_key else None
    return EpisodeIndex(roots, repo_ids=repo_ids, cache_dir=cfg.dataset.cache_dir, keys=keys, share=share)


def dataset_roots(cfg: TrainConfig) -> list[Path]:
    d = cfg.dataset
    if d.root is not None:
        roots = [Path(r) for r in ([d.root] if isinstance(d.root, str) else d.root)]
        missing = [str(r) for r in roots if not r.is_dir()]
        if missing:
            raise VivaError(f"dataset root(s) not found: {', '.join(missing)}")
        return roots
    if d.repo_id is not None:
        from huggingface_hub import snapshot_download
        from lerobot.utils.constants import HF_LEROBOT_HOME

        ids = [d.repo_id] if isinstance(d.repo_id, str) else d.repo_id
        # A local dataset in lerobot's own location first (where viva-convert writes by default).
        roots = []
        for r in ids:
            local = Path(HF_LEROBOT_HOME) / r
            if (local / "meta" / "info.json").is_file():
                roots.append(local)
                continue
            try:
                roots.append(Path(snapshot_download(r, repo_type="dataset", local_dir=local)))
            except Exception as e:  # offline, no such repo, no access
                raise VivaError(f"dataset {r!r} is not in {local} and the hub download failed ({type(e).__name__}: "
                                f"{str(e).splitlines()[0][:200] if str(e) else ''}); set --dataset.root to a local copy") from e
        return roots
    raise VivaError("no dataset: set --dataset.root=<folder> (or a list) or --dataset.repo_id=<hub id>")


def _where(index: FrameIndex) -> str:
    """The dataset root(s) behind an index, for error messages."""
    roots = getattr(index, "roots", None) or [p.root for p in getattr(index, "parts", [])] or ["<dataset>"]
    return ", ".join(str(r) for r in roots)


def resolve_obs_key(index: FrameIndex, requested: str | None) -> str:
    where = _where(index)
    if requested is not None:
        if requested not in index.keys:
            raise VivaError(f"dataset {where} has no feature {requested!r}; it has {sorted(index.keys)}")
        return requested
    if OBS_STATE in index.keys:
        return OBS_STATE
    if len(index.image_keys) == 1:
        return index.image_keys[0]
    raise VivaError(
        f"dataset {where}: cannot choose the observation (no {OBS_STATE!r}, image keys {list(index.image_keys)}); "
        "set --dataset.obs_key"
    )


def state_stats(index: FrameIndex, key: str, accelerator=None, chunk: int = 1 << 16) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and std of a state feature over every frame (float64 sums); with an
    `accelerator` whose processes hold shares of the data, over all the shares together."""
    total = total_sq = None
    for start in range(0, index.num_frames, chunk):
        x = index.get(key, np.arange(start, min(start + chunk, index.num_frames))).astype(np.float64)
        total = x.sum(0) if total is None else total + x.sum(0)
        total_sq = (x * x).sum(0) if total_sq is None else total_sq + (x * x).sum(0)
    count = float(index.num_frames)
    if accelerator is not None and accelerator.num_processes > 1:
        packed = torch.tensor(np.concatenate([total, total_sq, [count]]), dtype=torch.float64, device=accelerator.device)
        packed = accelerator.reduce(packed, "sum")
        total, total_sq, count = (packed[:len(total)].cpu().numpy(), packed[len(total):-1].cpu().numpy(),
                                  float(packed[-1]))
    mean = total / count
    std = np.sqrt(np.maximum(total_sq / count - mean * mean, 0.0))
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std))):
        raise VivaError(f"dataset {_where(index)}: feature {key!r} contains NaN or inf: cannot normalise it")
    return mean.astype(np.float32), std.astype(np.float32)


# --- the batch stream ---------------------------------------------------------------------------


def random_crop(images: np.ndarray, padding: int, rng: np.random.Generator) -> np.ndarray:
    """Random crop with edge padding, an independent offset per image: (B, H, W, C) -> same shape."""
    b, h, w, _ = images.shape
    padded = np.pad(images, ((0, 0), (padding, padding), (padding, padding), (0, 0)), mode="edge")
    dy, dx = rng.integers(0, 2 * padding + 1, size=(2, b))
    rows = dy[:, None] + np.arange(h)  # (B, H)
    cols = dx[:, None] + np.arange(w)  # (B, W)
    return padded[np.arange(b)[:, None, None], rows[:, :, None], cols[:, None, :]]


class BatchStream(IterableDataset):
    """Yields whole sampled batches, forever; the batch for `step` depends only on (seed, rank, step).

    A batch is {"frames": (4B, *obs) = [s; s'; s+; z], "reward_outcome", ..., "step"}. With W
    workers, worker w produces steps start+1+w, start+1+w+W, ...; the DataLoader returns them
    in step order.
    """

    def __init__(self, index: FrameIndex, sampler: ICVFSampler, obs_key: str, batch_size: int, seed: int,
                 rank: int = 0, start_step: int = 0, crop_padding: int = 0):
        self.index, self.sampler, self.obs_key = index, sampler, obs_key
        self.batch_size, self.seed, self.rank, self.start_step = batch_size, seed, rank, start_step
        self.crop_padding = crop_padding if is_image_key(obs_key) else 0

    def batch_at(self, step: int) -> dict[str, torch.Tensor | int]:
        rng = np.random.default_rng([self.seed, self.rank, step])
        ids = self.sampler.sample(self.batch_size, rng)
        idx = np.concatenate([ids.obs, ids.next_obs, ids.outcome, ids.intent])
        frames = self.index.get(self.obs_key, idx)  # one fetch for the four observations
        if self.crop_padding:
            frames = random_crop(frames, self.crop_padding, rng)
        batch: dict[str, torch.Tensor | int] = {"frames": torch.from_numpy(np.ascontiguousarray(frames)), "step": step}
        for name in ("reward_outcome", "mask_outcome", "reward_intent", "mask_intent"):
            batch[name] = torch.from_numpy(getattr(ids, name))
        return batch

    def __iter__(self):
        info = get_worker_info()
        worker, num_workers = (info.id, info.num_workers) if info is not None else (0, 1)
        step = self.start_step + 1 + worker
        while True:
            yield self.batch_at(step)
            step += num_workers


def batch_to_device(batch: dict, device: torch.device) -> dict[str, torch.Tensor]:
    frames = batch["frames"].to(device, non_blocking=True)
    out = dict(zip(("obs", "next_obs", "outcome", "intent"), frames.chunk(4)))
    for name in ("reward_outcome", "mask_outcome", "reward_intent", "mask_intent"):
        out[name] = batch[name].to(device, non_blocking=True)
    return out


def make_loader(stream: BatchStream, num_workers: int, pin_memory: bool) -> DataLoader:
    return DataLoader(stream, batch_size=None, num_workers=num_workers, pin_memory=pin_memory,
                      prefetch_factor=4 if num_workers > 0 else None)


# --- checkpoints --------------------------------------------------------------------------------


def _rng_state() -> dict:
    np_state = np.random.get_state(legacy=False)
    return {
        "python": random.getstate(),
        "numpy": {**np_state, "state": {"key": np_state["state"]["key"].tolist(), "pos": np_state["state"]["pos"]}},
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def _set_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np_state = state["numpy"]
    np.random.set_state({**np_state, "state": {"key": np.asarray(np_state["state"]["key"], dtype=np.uint32),
                                               "pos": np_state["state"]["pos"]}})
    torch.set_rng_state(state["torch"])
    if state["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _tensors(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}


def _sha256(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def max_abs_weight(module: torch.nn.Module) -> float:
    """The largest |parameter| of a module (inf or nan when some parameter is not finite)."""
    worst = 0.0
    for p in module.parameters():
        if not torch.isfinite(p).all():
            return float("inf")
        if p.numel():
            worst = max(worst, p.detach().abs().max().item())
    return worst


def checkpoint_health(state: dict, lowest_loss: float | None) -> str:
    """'' when a checkpoint's recorded state is healthy (see WEIGHT_BOUND), else why it is not."""
    w, loss = state.get("max_abs_weight"), state.get("loss_avg")
    if w is not None and not (math.isfinite(w) and w <= WEIGHT_BOUND):
        return f"its weights reach {w:.3g} (bound {WEIGHT_BOUND:g})"
    if loss is not None and not math.isfinite(loss):
        return f"its loss was {loss}"
    if loss is not None and lowest_loss is not None and loss > LOSS_BLOWUP * max(lowest_loss, 1e-12):
        return f"its loss {loss:.3g} is over {LOSS_BLOWUP:g}x the run's lowest ({lowest_loss:.3g})"
    return ""


def save_checkpoint(output_dir: Path, step: int, model: ICVFValue, target: ICVFValue,
                    optimizer: torch.optim.Optimizer, cfg: TrainConfig, loss_avg: float | None = None) -> Path:
    """Write checkpoints/<step>/ atomically, with a sha256 of every file (checksums.json) so a damaged
    checkpoint is recognised on resume, and the step's loss and largest weight (state.json)."""
    root = output_dir / CHECKPOINTS_DIR
    root.mkdir(parents=True, exist_ok=True)
    final, tmp = root / f"{step:09d}", root / f".tmp-{step:09d}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    save_file(_tensors(model), tmp / "model.safetensors")
    save_file(_tensors(target), tmp / "target.safetensors")
    torch.save(optimizer.state_dict(), tmp / "optimizer.pt")
    torch.save(_rng_state(), tmp / "rng.pt")
    (tmp / "model_config.json").write_text(json.dumps(model_config_to_dict(model.config), indent=2))
    (tmp / "state.json").write_text(json.dumps({"step": step, "loss_avg": loss_avg,
                                                "max_abs_weight": max_abs_weight(model)}))
    with open(tmp / CONFIG_FILE, "w") as f:
        draccus.dump(cfg, f)
    sums = {p.name: _sha256(p) for p in sorted(tmp.iterdir())}
    (tmp / CHECKSUMS_FILE).write_text(json.dumps(sums, indent=2))
    if final.exists():  # the same step written again (a resumed run): replace it
        shutil.rmtree(final)
    os.replace(tmp, final)
    link_tmp = root / f".{LAST_LINK}.tmp"
    link_tmp.unlink(missing_ok=True)
    link_tmp.symlink_to(final.name)
    os.replace(link_tmp, root / LAST_LINK)
    return final


def last_checkpoint(output_dir: Path) -> Path | None:
    link = output_dir / CHECKPOINTS_DIR / LAST_LINK
    return link.resolve() if link.exists() else None


def checkpoints(output_dir: Path) -> list[Path]:
    """The run's checkpoint folders, newest first."""
    root = output_dir / CHECKPOINTS_DIR
    if not root.is_dir():
        return []
    return sorted((p for p in root.iterdir() if p.is_dir() and not p.is_symlink() and p.name.isdigit()),
                  key=lambda p: int(p.name), reverse=True)


def verify_checkpoint(ckpt: Path) -> None:
    """Raise VivaError naming the file when a checkpoint is incomplete or its bytes changed since it was written."""
    sums_path = ckpt / CHECKSUMS_FILE
    if not sums_path.exists():  # written before checksums existed: the loaders below still check the files
        return
    try:
        sums = json.loads(sums_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise VivaError(f"{sums_path}: damaged ({e})") from e
    for name, digest in sums.items():
        f = ckpt / name
        if not f.exists():
            raise VivaError(f"{f}: missing from the checkpoint")
        if _sha256(f) != digest:
            raise VivaError(f"{f}: damaged (its sha256 differs from the one written with the checkpoint)")


def load_checkpoint(ckpt: Path) -> tuple[int, ICVFValue, ICVFValue, dict, dict]:
    """(step, model, target, optimizer state, rng state) of a checkpoint folder; VivaError naming the file
    when any part of it is missing or damaged."""
    verify_checkpoint(ckpt)
    current = ckpt / "model_config.json"
    try:
        model_cfg = model_config_from_dict(json.loads(current.read_text()))
        model, target = ICVFValue(model_cfg), ICVFValue(model_cfg)
        for module, name in ((model, "model.safetensors"), (target, "target.safetensors")):
            current = ckpt / name
            module.load_state_dict(load_file(current))
        current = ckpt / "optimizer.pt"
        optim_state = torch.load(current, weights_only=True)
        current = ckpt / "rng.pt"
        rng_state = torch.load(current, weights_only=True)
        current = ckpt / "state.json"
        step = json.loads(current.read_text())["step"]
    except VivaError:
        raise
    except Exception as e:  # safetensors, pickle, json and shape errors all mean: this file is unusable
        raise VivaError(f"{current}: cannot be read ({type(e).__name__}: {str(e).splitlines()[0][:200] if str(e) else ''})") from e
    return step, model, target, optim_state, rng_state


def load_latest_good_checkpoint(output_dir: Path) -> tuple[Path, tuple]:
    """The newest checkpoint that loads; a damaged newer one is skipped with a warning that says so."""
    found = checkpoints(output_dir)
    if not found:
        raise VivaError(f"--resume=true but {output_dir / CHECKPOINTS_DIR} holds no checkpoint")
    problems = []
    for ckpt in found:
        try:
            loaded = load_checkpoint(ckpt)
        except VivaError as e:
            problems.append(str(e))
            log.warning("checkpoint %s is damaged (%s); trying the one before it", ckpt.name, e)
            continue
        if problems:
            log.warning("resuming from %s, the newest checkpoint that is intact (skipped %d damaged)",
                        ckpt, len(problems))
        return ckpt, loaded
    raise VivaError(f"--resume=true but every checkpoint in {output_dir / CHECKPOINTS_DIR} is damaged; "
                    f"the newest: {problems[0]}")


def save_final(output_dir: Path, model: ICVFValue) -> Path:
    final, tmp = output_dir / FINAL_DIR, output_dir / f".{FINAL_DIR}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    model.save_pretrained(tmp)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


# --- a cheap in-training diagnostic -------------------------------------------------------------


def episode_value_spearman(model: ICVFValue, index: FrameIndex, obs_key: str, num_episodes: int, seed: int,
                           max_frames: int = 128) -> float:
    """Mean over episodes of the rank correlation of V(s_t, g) with t, g the episode's last frame
    (V should rise toward the goal). Same episodes every call (fixed seed)."""
    from scipy.stats import spearmanr

    ends = np.flatnonzero(index.dones)
    starts = np.concatenate([[0], ends[:-1] + 1])
    long_enough = np.flatnonzero(ends - starts >= 3)
    if len(long_enough) == 0:
        return float("nan")
    rng = np.random.default_rng(seed)
    chosen = rng.choice(long_enough, size=min(num_episodes, len(long_enough)), replace=False)
    rhos = []
    for e in chosen:
        t = np.unique(np.linspace(starts[e], ends[e], min(max_frames, ends[e] - starts[e] + 1)).astype(np.int64))
        s = index.get(obs_key, t)
        g = index.get(obs_key, np.array([ends[e]]))
        v = model.value(s, g).float().cpu().numpy()
        rhos.append(spearmanr(v, t).statistic)
    return float(np.nanmean(rhos))


def maze_spearman(model: ICVFValue, index: FrameIndex, obs_key: str, num_pairs: int, seed: int) -> dict:
    """On maze state data (meta/viva.json names the maze): Spearman of V(s, g) with minus the true
    distance over random pairs, whole maze and removed region (`diagnostics.maze_value_metrics`,
    the figures viva-eval-value reports), as eval_spearman_all / eval_spearman_removed. Else {}."""
    from viva_lerobot import diagnostics as D

    metas = getattr(index, "metas", None)
    if not num_pairs or not metas or obs_key != OBS_STATE:
        return {}
    extra = metas[0].get("extra", {})
    frame = D.MazeFrame.from_meta(extra)
    if frame is None:
        return {}
    states = index.get(obs_key, np.arange(index.num_frames))
    m = D.maze_value_metrics(lambda s, g: model.value(s, g).float().cpu().numpy(), states, frame,
                             extra.get("corruption"), num_pairs, seed)
    return {f"eval_{k}": m[k] for k in ("spearman_all", "spearman_removed", "greedy_eval_goal", "greedy_random_goals")
            if m.get(k) is not None}


# --- training -----------------------------------------------------------------------------------


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}/"))
        else:
            out[f"{prefix}{k}"] = v if isinstance(v, (int, float, str, bool)) else str(v)
    return out


def _tracker_name(key: str) -> str:
    """CleanRL-style metric names: charts/SPS, losses/icvf_loss, values/v_mean, eval/..."""
    if key == "steps_per_s":
        return "charts/SPS"
    if key.startswith("loss"):
        return f"losses/icvf_{key}"
    if key.startswith("eval_"):
        return f"eval/{key[len('eval_'):]}"
    return f"values/{key}"


def _read_log(path: Path, up_to_step: int) -> list[str]:
    """The log's records up to a checkpoint's step, as lines (a damaged log is a VivaError naming it)."""
    records = read_jsonl(path, "move it away (or delete its bad lines) to resume")
    return [json.dumps(r) for r in records if isinstance(r.get("step"), int) and r["step"] <= up_to_step]


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Adam:
    """Adam (icvf.md); the fused kernel (one pass over all parameters) on CPU and CUDA."""
    fused = next(model.parameters()).device.type in ("cpu", "cuda")
    return torch.optim.Adam(model.parameters(), lr=cfg.optimizer.lr, eps=cfg.optimizer.eps, fused=fused)


def update_step(accelerator, model, target: ICVFValue, optimizer, batch: dict[str, torch.Tensor],
                cfg: TrainConfig) -> tuple[float, dict | None]:
    """One ICVF update: loss, backward, Adam step, Polyak target update.

    Returns (loss value, metrics); metrics is None when the loss is not finite on some process,
    in which case nothing was updated."""
    with accelerator.autocast():
        loss, metrics = icvf_loss(model, target, batch, cfg.icvf)
    loss_value = loss.item()
    finite = math.isfinite(loss_value)
    if accelerator.num_processes > 1:  # every process stops together
        finite = bool(accelerator.reduce(torch.tensor(float(finite), device=accelerator.device), "min").item())
    if not finite:
        return loss_value, None
    optimizer.zero_grad(set_to_none=True)
    accelerator.backward(loss)
    if cfg.optimizer.grad_clip_norm is not None:
        accelerator.clip_grad_norm_(model.parameters(), cfg.optimizer.grad_clip_norm)
    optimizer.step()
    polyak_update(target, accelerator.unwrap_model(model), cfg.icvf.tau)
    return loss_value, metrics


def train(cfg: TrainConfig, index: FrameIndex | None = None) -> dict:
    """Train an ICVF value; returns the final metrics (also written to output_dir/metrics.json)."""
    from accelerate import Accelerator, PartialState
    from accelerate.state import AcceleratorState
    from accelerate.utils import parse_flag_from_env, set_seed

    from viva_lerobot import precision as P
    from viva_lerobot.distributed import check_launch, threads_per_process

    out = Path(cfg.output_dir)
    check_output_path(out, "--output_dir")
    # The process state first (as Accelerator would make it: ACCELERATE_USE_CPU selects gloo on CPU), to
    # check the launch and choose threads and precision before the Accelerator exists.
    state = PartialState(cpu=parse_flag_from_env("ACCELERATE_USE_CPU"))
    check_launch(state)
    threads = threads_per_process(state, cfg.torch_threads)
    if threads:
        torch.set_num_threads(threads)
    launcher = os.environ.get("ACCELERATE_MIXED_PRECISION", "no").lower()
    if cfg.mixed_precision == "auto" and launcher in ("bf16", "fp16"):  # `accelerate launch --mixed_precision=bf16`
        chosen = P.resolve(launcher, state.device)
        chosen = P.Precision(chosen.name, f"accelerate launch --mixed_precision={launcher}; {chosen.reason}")
    else:
        chosen = P.resolve(cfg.mixed_precision, state.device)
    # train() may run several times in one process (tests, sweeps) with another mixed precision:
    # start from a fresh accelerate state (the distributed PartialState is kept).
    AcceleratorState._reset_state()
    accelerator = Accelerator(
        mixed_precision=chosen.name,
        log_with=None if cfg.tracker == "none" else cfg.tracker,
        project_dir=str(out),
    )
    main = accelerator.is_main_process
    if main:
        log.info("viva-train %s", chosen.describe())

    if not cfg.resume and (out / CHECKPOINTS_DIR).is_dir() and any((out / CHECKPOINTS_DIR).iterdir()):
        raise VivaError(f"{out} already holds checkpoints: pass --resume=true to continue that run, or choose "
                        "another --output_dir")
    # A finished run without checkpoints (save_every past --steps, or checkpoints moved away): its final/
    # and metrics.json would be replaced by this run's, so ask first, as the converters' --overwrite does.
    finished = [n for n in (FINAL_DIR, METRICS_FILE) if (out / n).exists()]
    if finished and not cfg.resume and not cfg.overwrite:
        raise VivaError(f"{out} already holds a trained value ({', '.join(finished)}): pass --overwrite=true to "
                        "replace it, or choose another --output_dir")
    resume_from, loaded = None, None
    kept_log: list[str] = []  # the log lines a resumed run keeps (read before anything is written)
    if cfg.resume:
        if not (out / CHECKPOINTS_DIR).is_dir():
            raise VivaError(f"--resume=true but {out / CHECKPOINTS_DIR} does not exist (nothing to resume)")
        resume_from, loaded = load_latest_good_checkpoint(out)
        done_step = loaded[0]
        if done_step > cfg.steps:
            raise VivaError(f"--resume=true: the checkpoint {resume_from} is at step {done_step}, past --steps="
                            f"{cfg.steps}; pass --steps={done_step} or more to continue that run")
        if done_step == cfg.steps and (out / METRICS_FILE).exists() and (out / FINAL_DIR / "config.json").exists():
            log.info("%s already finished at step %d; nothing to do (raise --steps to train further)", out, done_step)
            accelerator.end_training()
            return read_json_object(out / METRICS_FILE, "delete it and resume again to write it anew")
        kept_log = _read_log(out / LOG_FILE, done_step)

    # Data: the index (with --dataset.shard_by_rank, this process's share of the episodes), the observation,
    # the sampler.
    share = (accelerator.process_index, accelerator.num_processes) if cfg.dataset.shard_by_rank else None
    index = index if index is not None else open_index(cfg, share if share and share[1] > 1 else None)
    obs_key = resolve_obs_key(index, cfg.dataset.obs_key)
    sampler = ICVFSampler(index.dones, cfg.icvf, segments=index.dataset_of_frame, weights=cfg.dataset.weights)
    obs_shape = list(index.get(obs_key, np.array([0])).shape[1:])
    if cfg.optimizer.batch_size % accelerator.num_processes:
        raise VivaError(f"optimizer.batch_size {cfg.optimizer.batch_size} does not split over "
                        f"{accelerator.num_processes} processes")
    batch_size = cfg.optimizer.batch_size // accelerator.num_processes

    # Model and target: from the last checkpoint, from a pretrained value, or new.
    set_seed(cfg.seed)
    start_step, optim_state, rng_state = 0, None, None
    if resume_from is not None:
        start_step, model, target, optim_state, rng_state = loaded
        log.info("resuming %s from step %d", out, start_step)
    else:
        if cfg.init_from is not None:
            model = ICVFValue.from_pretrained(cfg.init_from)
            if model.config.obs_key != obs_key or list(model.config.obs_shape) != obs_shape:
                raise VivaError(f"init_from {cfg.init_from} reads {model.config.obs_key!r} {model.config.obs_shape}, "
                                f"but this dataset's observation is {obs_key!r} {obs_shape}")
            if cfg.reset_heads:
                model.reset_heads()
            log.info("initialised from %s (its architecture and normalisation; --model is ignored)", cfg.init_from)
        else:
            model = ICVFValue(dataclasses.replace(cfg.model, obs_key=obs_key, obs_shape=obs_shape))
            if not model.is_image:
                model.set_normalization(*state_stats(index, obs_key, accelerator if share else None))
        target = copy.deepcopy(model)
    target.requires_grad_(False)

    device = accelerator.device
    model.to(device)
    target.to(device)
    optimizer = make_optimizer(model, cfg)
    if optim_state is not None:
        optimizer.load_state_dict(optim_state)
    if rng_state is not None:
        _set_rng_state(rng_state)
    model, optimizer = accelerator.prepare(model, optimizer)
    unwrapped: ICVFValue = accelerator.unwrap_model(model)

    # Outputs: the config, the loss log (cut back to the checkpoint when resuming), trackers.
    log_path = out / LOG_FILE
    if main:
        out.mkdir(parents=True, exist_ok=True)
        with open(out / CONFIG_FILE, "w") as f:
            draccus.dump(cfg, f)
        log_path.write_text("".join(line + "\n" for line in kept_log))
    if cfg.tracker != "none":
        init_kwargs = {"wandb": {"dir": str(out)}} if cfg.tracker == "wandb" else {}
        accelerator.init_trackers("icvf", config=_flat(draccus.encode(cfg)), init_kwargs=init_kwargs)

    stream = BatchStream(index, sampler, obs_key, batch_size, cfg.seed, accelerator.process_index, start_step,
                         cfg.crop_padding)
    batches = iter(make_loader(stream, cfg.num_workers, pin_memory=device.type == "cuda"))

    pbar = tqdm(total=cfg.steps, initial=start_step, desc="icvf", dynamic_ncols=True,
                disable=not accelerator.is_local_main_process)
    t_start = t_log = time.perf_counter()
    window: list[float] = []
    last_record: dict = {}
    saved, healthy, saved_why = resume_from, resume_from, ""
    lowest_loss: float | None = None
    for step in range(start_step + 1, cfg.steps + 1):
        batch = next(batches)
        assert batch["step"] == step, f"batch stream out of order: got {batch['step']} at step {step}"
        loss_value, metrics = update_step(accelerator, model, target, optimizer,
                                          batch_to_device(batch, device), cfg)
        if metrics is None:
            pbar.close()
            accelerator.end_training()
            raise NonFiniteLossError(step, loss_value, healthy, saved, saved_why)
        window.append(loss_value)
        pbar.update(1)

        if step % cfg.log_every == 0 or step == cfg.steps:
            now = time.perf_counter()
            record = {"step": step, "loss": loss_value, "loss_avg": float(np.mean(window)),
                      **{k: v.item() for k, v in metrics.items() if k != "loss"},
                      "steps_per_s": len(window) / (now - t_log)}
            if cfg.eval.every and step % cfg.eval.every == 0:
                record["eval_episode_spearman"] = episode_value_spearman(
                    unwrapped, index, obs_key, cfg.eval.num_episodes, cfg.seed)
                record.update(maze_spearman(unwrapped, index, obs_key, cfg.eval.maze_pairs, cfg.seed))
            window, t_log, last_record = [], now, record
            if math.isfinite(record["loss_avg"]):
                lowest_loss = record["loss_avg"] if lowest_loss is None else min(lowest_loss, record["loss_avg"])
            accelerator.log({_tracker_name(k): v for k, v in record.items() if k != "step"}, step=step)
            if main:
                with open(log_path, "a") as f:
                    f.write(json.dumps(record) + "\n")
            pbar.set_postfix(loss=f"{record['loss_avg']:.4f}", sps=f"{record['steps_per_s']:.1f}")

        if step % cfg.save_every == 0 or step == cfg.steps:
            if main:
                # The loss over the steps since the last log line (just logged: that line's average).
                loss_avg = float(np.mean(window)) if window else last_record.get("loss_avg", loss_value)
                saved = save_checkpoint(out, step, unwrapped, target, optimizer, cfg, loss_avg=loss_avg)
                saved_why = checkpoint_health(json.loads((saved / "state.json").read_text()), lowest_loss)
                if not saved_why:
                    healthy = saved
            accelerator.wait_for_everyone()
    pbar.close()
    wall = time.perf_counter() - t_start

    metrics_out = {
        "steps": cfg.steps,
        "start_step": start_step,
        "final_loss": last_record.get("loss_avg"),
        "steps_per_s": (cfg.steps - start_step) / wall if wall > 0 else None,
        "wall_time_s": wall,
        "obs_key": obs_key,
        "precision": chosen.label,
        "precision_reason": chosen.reason,
        "model_type": unwrapped.config.type,
        "final_dir": str(out / FINAL_DIR),
    }
    if main:
        from viva_lerobot.icvf.card import training_info
        from viva_lerobot.scripts.cli import command_line

        init_card = unwrapped.card_info if cfg.init_from is not None else None  # read by from_pretrained
        unwrapped.card_info = training_info(cfg, index, metrics_out, command_line(), init_card)  # the model card's record
        save_final(out, unwrapped)
        (out / METRICS_FILE).write_text(json.dumps(metrics_out, indent=2))
    accelerator.wait_for_everyone()
    accelerator.end_training()
    return metrics_out
