"""ICVF training with accelerate: the same code runs on this CPU and on many GPUs.

This module is the loop (`train`: one `update_step` after another, logging, checkpointing); its parts have
a module each, as LeRobot's training script has its utils:
- icvf/data.py: the frames the trainer reads (FrameIndex, ArrayIndex, open_index, resolve_obs_key,
  state_stats);
- icvf/augment.py: the crop augmentation; icvf/batches.py: the batch stream (sampler + frame fetch + crop,
  run by DataLoader workers). Every batch is a pure function of (seed, process rank, step), so workers,
  kills and resumes do not change what is sampled, and a resumed run continues the exact same loss curve;
- icvf/checkpoint.py: output_dir/checkpoints/<step>/ (model, target, optimizer, RNG states, step, the
  config), written to a temporary folder and moved into place with os.replace; `last` is a symlink to the
  newest one. `--resume=true` continues from it to the same final step count;
- icvf/evaluation.py: the in-training diagnostics; icvf/tracking.py: the tracker's names and the loss log.

Outputs: output_dir/final/ (ICVFValue.from_pretrained reads it), metrics.json, log.jsonl (one line per
logged step), train_config.yaml and the tracker's logs (tensorboard or wandb).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import math
import os
import time
from pathlib import Path

import draccus
import numpy as np
import torch
from tqdm import tqdm

from viva_lerobot.errors import VivaError
from viva_lerobot.files import check_output_path, read_json_object
from viva_lerobot.icvf.batches import BatchStream, batch_to_device, make_loader
from viva_lerobot.icvf.checkpoint import (
    CHECKPOINTS_DIR,
    CONFIG_FILE,
    FINAL_DIR,
    checkpoint_health,
    load_latest_good_checkpoint,
    restore_rng_state,
    save_checkpoint,
    save_final,
)
from viva_lerobot.icvf.config import TrainConfig
from viva_lerobot.icvf.data import (
    FrameIndex,
    open_index,
    resolve_obs_key,
    state_stats,
)
from viva_lerobot.icvf.evaluation import episode_value_spearman, maze_spearman
from viva_lerobot.icvf.loss import icvf_loss, polyak_update, qrl_loss
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.icvf.sampler import ICVFSampler
from viva_lerobot.icvf.tracking import flat_config, read_log, tracker_name

log = logging.getLogger(__name__)

LOG_FILE = "log.jsonl"
METRICS_FILE = "metrics.json"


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


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Adam:
    """Adam (as in `icvf_release`); the fused kernel (one pass over all parameters) on CPU and CUDA."""
    fused = next(model.parameters()).device.type in ("cpu", "cuda")
    return torch.optim.Adam(model.parameters(), lr=cfg.optimizer.lr, eps=cfg.optimizer.eps, fused=fused)


def update_step(accelerator, model, target: ICVFValue, optimizer, batch: dict[str, torch.Tensor],
                cfg: TrainConfig) -> tuple[float, dict | None]:
    """One ICVF update: loss, backward, Adam step, Polyak target update.

    Returns (loss value, metrics); metrics is None when the loss is not finite on some process,
    in which case nothing was updated."""
    quasimetric = accelerator.unwrap_model(model).is_quasimetric
    with accelerator.autocast():
        loss, metrics = qrl_loss(model, batch, cfg.qrl.eps) if quasimetric else icvf_loss(model, target, batch, cfg.icvf)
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
    if not quasimetric:  # QRL has no target network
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
    from viva_lerobot.outputs import check_not_inside_inputs

    roots = cfg.dataset.root if isinstance(cfg.dataset.root, list) else [cfg.dataset.root]
    for target in (out, out / FINAL_DIR):  # the run's final/ must not be the value it fine-tunes either
        check_not_inside_inputs(target, "--output_dir", {"value to fine-tune": cfg.value.path,
                                                         **{f"dataset {r}": r for r in roots if r}})
    # The process state first (as Accelerator would make it: ACCELERATE_USE_CPU selects gloo on CPU), to
    # check the launch and choose threads and precision before the Accelerator exists.
    force_cpu = parse_flag_from_env("ACCELERATE_USE_CPU") or cfg.device == "cpu"
    state = PartialState(cpu=force_cpu)
    if cfg.device not in (None, "cpu") and state.device.type != torch.device(cfg.device).type:
        raise VivaError(f"--device={cfg.device}, but accelerate runs this process on {state.device} (leave --device "
                        "out for accelerate's choice, the GPU when there is one; --device=cpu for the CPU)")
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
        cpu=force_cpu,
        log_with=None if cfg.tracker == "none" else cfg.tracker,
        project_dir=str(out),
    )
    main = accelerator.is_main_process
    if main:
        log.info("viva-train %s", chosen.describe())

    if not cfg.resume and (out / CHECKPOINTS_DIR).is_dir() and any((out / CHECKPOINTS_DIR).iterdir()):
        raise VivaError(f"{out} already holds checkpoints: pass --resume=true to continue that run, or choose "
                        "another --output_dir")
    # A finished run without checkpoints (save_freq past --steps, or checkpoints moved away): its final/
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
        kept_log = read_log(out / LOG_FILE, done_step)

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
        if cfg.value.path is not None:
            model = ICVFValue.from_pretrained(cfg.value.path)
            if model.config.obs_key != obs_key or list(model.config.obs_shape) != obs_shape:
                raise VivaError(f"--value.path={cfg.value.path} reads {model.config.obs_key!r} {model.config.obs_shape}, "
                                f"but this dataset's observation is {obs_key!r} {obs_shape}")
            if cfg.reset_heads:
                model.reset_heads()
            log.info("initialised from %s (its architecture and normalisation; --model is ignored)", cfg.value.path)
        else:
            extra = {"discount": cfg.icvf.discount} if cfg.model.type == "quasimetric" else {}  # V's units
            from viva_lerobot import cameras

            if cameras.is_composite(obs_key):  # several cameras: each one's own shape, for its own encoder
                extra["camera_shapes"] = [list(index.get(k, np.array([0])).shape[1:]) for k in cameras.split(obs_key)]
            model = ICVFValue(dataclasses.replace(cfg.model, obs_key=obs_key, obs_shape=obs_shape, **extra))
            if model.is_quasimetric:
                with torch.no_grad():
                    model.heads.log_lambda.fill_(cfg.qrl.init_log_lambda)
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
        restore_rng_state(rng_state)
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
        wandb = {k: v for k, v in (("entity", cfg.wandb.entity), ("mode", cfg.wandb.mode)) if v is not None}
        init_kwargs = {"wandb": {"dir": str(out), **wandb}} if cfg.tracker == "wandb" else {}
        project = cfg.wandb.project if cfg.tracker == "wandb" else "icvf"
        accelerator.init_trackers(project, config=flat_config(draccus.encode(cfg)), init_kwargs=init_kwargs)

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

        if step % cfg.log_freq == 0 or step == cfg.steps:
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
            accelerator.log({tracker_name(k): v for k, v in record.items() if k != "step"}, step=step)
            if main:
                with open(log_path, "a") as f:
                    f.write(json.dumps(record) + "\n")
            pbar.set_postfix(loss=f"{record['loss_avg']:.4f}", sps=f"{record['steps_per_s']:.1f}")

        if step % cfg.save_freq == 0 or step == cfg.steps:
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
        "cpu": P.cpu_info()[0],
        "model_type": unwrapped.config.type,
        "final_dir": str(out / FINAL_DIR),
    }
    if main:
        from viva_lerobot.icvf.card import training_info
        from viva_lerobot.invocation import command_line

        init_card = unwrapped.card_info if cfg.value.path is not None else None  # read by from_pretrained
        unwrapped.card_info = training_info(cfg, index, metrics_out, command_line(), init_card)  # the model card's record
        save_final(out, unwrapped)
        (out / METRICS_FILE).write_text(json.dumps(metrics_out, indent=2))
    accelerator.wait_for_everyone()
    accelerator.end_training()
    return metrics_out
