"""What the value trainer records as it goes: metric names for the tracker (tensorboard or wandb), the config
flattened for it, and the loss log (log.jsonl) read back to a checkpoint's step when a run resumes."""

from __future__ import annotations

import json
from pathlib import Path

from viva_lerobot.files import read_jsonl


def flat_config(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flat_config(v, f"{prefix}{k}/"))
        else:
            out[f"{prefix}{k}"] = v if isinstance(v, (int, float, str, bool)) else str(v)
    return out


def tracker_name(key: str) -> str:
    """CleanRL-style metric names: charts/SPS, losses/icvf_loss, values/v_mean, eval/..."""
    if key == "steps_per_s":
        return "charts/SPS"
    if key.startswith("loss"):
        return f"losses/icvf_{key}"
    if key.startswith("eval_"):
        return f"eval/{key[len('eval_'):]}"
    return f"values/{key}"


def read_log(path: Path, up_to_step: int) -> list[str]:
    """The log's records up to a checkpoint's step, as lines (a damaged log is a VivaError naming it)."""
    records = read_jsonl(path, "move it away (or delete its bad lines) to resume")
    return [json.dumps(r) for r in records if isinstance(r.get("step"), int) and r["step"] <= up_to_step]
