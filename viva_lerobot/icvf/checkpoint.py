"""The value trainer's checkpoints and final value.

output_dir/checkpoints/<step>/ (model, target, optimizer, RNG states, step, the config, a sha256 of
each file; every tensor in safetensors, nothing pickled), written to a temporary folder and moved into
place with os.replace; `last` is a symlink to the newest one. `load_latest_good_checkpoint` skips damaged ones; `checkpoint_health` says whether one
is healthy (finite, bounded weights and loss).
output_dir/final/ is the value (ICVFValue.from_pretrained reads it).
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import shutil
from pathlib import Path

import draccus
import numpy as np
import torch
from safetensors.torch import load_file, save_file

from viva_lerobot.errors import VivaError
from viva_lerobot.icvf.config import TrainConfig, model_config_from_dict, model_config_to_dict
from viva_lerobot.icvf.model import ICVFValue
from viva_lerobot.tensor_tree import load_tree, save_tree, tree_files

log = logging.getLogger(__name__)

CHECKPOINTS_DIR = "checkpoints"
LAST_LINK = "last"
FINAL_DIR = "final"
CONFIG_FILE = "train_config.yaml"
CHECKSUMS_FILE = "checksums.json"
OPTIMIZER_STEM, RNG_STEM = "optimizer", "rng"  # tensor trees (tensor_tree.py): <stem>.safetensors + <stem>.json
# A checkpoint is "healthy" when its weights are finite and below this bound and its loss is finite and
# within LOSS_BLOWUP of the lowest loss of the run so far. A value net's weights are O(1); a diverging
# update sends them far past the bound long before the loss itself turns inf.
WEIGHT_BOUND = 1e6
LOSS_BLOWUP = 1e3


def capture_rng_state() -> dict:
    np_state = np.random.get_state(legacy=False)
    return {
        "python": random.getstate(),
        "numpy": {**np_state, "state": {"key": np_state["state"]["key"].tolist(), "pos": np_state["state"]["pos"]}},
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def restore_rng_state(state: dict) -> None:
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
    save_tree(optimizer.state_dict(), tmp / OPTIMIZER_STEM)
    save_tree(capture_rng_state(), tmp / RNG_STEM)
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
        if (ckpt / "optimizer.pt").exists() and not tree_files(ckpt / OPTIMIZER_STEM)[1].exists():
            raise VivaError(f"{ckpt}: written by an earlier viva-lerobot (optimizer.pt and rng.pt, torch pickles, "
                            "which this version does not load); resume it with that version or from a newer checkpoint")
        optim_state = load_tree(ckpt / OPTIMIZER_STEM)  # a damaged file is a VivaError naming it
        rng_state = load_tree(ckpt / RNG_STEM)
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
