"""The model card (README.md) of a trained value, and what it is made from (`value_card.json`).

`viva-train` fills `ICVFValue.card_info` before it saves `<output_dir>/final/`; the value's
`save_pretrained` / `push_to_hub` then write `value_card.json` (the machine-readable record),
`README.md` (the card, with huggingface_hub's `ModelCardData` header) and the figures the card
shows (`figures/`). `viva-eval-value` adds its metrics and figures to the card of the value it
evaluated (`update_card`).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

from viva_lerobot import __version__

CARD_INFO_FILE = "value_card.json"
FIGURES_DIR = "figures"


def dataset_licence(root: Path) -> str | None:
    """The `license` of a dataset card (README.md) in `root`, if it states one."""
    from huggingface_hub import DatasetCard

    card = Path(root) / "README.md"
    if not card.is_file():
        return None
    try:
        return DatasetCard.load(card).data.to_dict().get("license")
    except Exception:  # noqa: BLE001  (a README that is not a hub card: no licence stated)
        return None


def training_info(cfg, index, metrics: dict, command: str, init_card: dict | None = None) -> dict:
    """What the card says about a run: data (repo ids, roots, fingerprints, licences), recipe,
    resolved config, steps and the final loss; with `init_card` (the card record of the value it
    was fine-tuned from, `--value.path`) that value's path, data and steps too."""
    from viva_lerobot.provenance import recipe_of, resolved_config

    datasets = []
    parts = getattr(index, "parts", None)
    if parts:
        weights = cfg.dataset.weights or [None] * len(parts)
        for part, meta, w in zip(parts, index.metas, weights):
            datasets.append({"repo_id": part.repo_id, "root": str(part.root), "fingerprint": part.fingerprint,
                             "frames": part.num_frames, "weight": w, "converter": meta.get("converter"),
                             "license": dataset_licence(part.root)})
    else:
        datasets.append({"repo_id": None, "root": ", ".join(map(str, getattr(index, "roots", ["<in-memory>"]))),
                         "fingerprint": None, "frames": int(index.num_frames), "weight": None, "converter": None,
                         "license": None})
    return {
        "viva_lerobot_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "command": command,
        "recipe": recipe_of(command) if command else None,
        "config": resolved_config(cfg),
        "datasets": datasets,
        "steps": metrics.get("steps"),
        "final_loss": metrics.get("final_loss"),
        "obs_key": metrics.get("obs_key"),
        "model_type": metrics.get("model_type"),
        # what the value was trained in, and on which CPU (bf16 and float32 learn different values)
        "precision": metrics.get("precision"),
        "precision_reason": metrics.get("precision_reason"),
        "cpu": metrics.get("cpu"),
        "init_from": None if cfg.value.path is None else {
            "path": str(cfg.value.path), "reset_heads": cfg.reset_heads,
            "datasets": (init_card or {}).get("datasets"), "steps": (init_card or {}).get("steps")},
        "evaluations": {},
    }


def card_licence(info: dict) -> str:
    """The datasets' licence when they all state the same one, else `other` (the card lists each)."""
    licences = {d.get("license") for d in info.get("datasets", [])}
    return licences.pop() if len(licences) == 1 and None not in licences else "other"


def model_card_text(info: dict, model_config: dict, repo_id: str | None = None) -> str:
    """The README.md of a value."""
    from huggingface_hub import ModelCardData

    datasets = info.get("datasets", [])
    header = ModelCardData(
        license=card_licence(info),
        library_name="viva-lerobot",
        tags=["icvf", "viva", "value-function", "robotics", "LeRobot"],
        datasets=[d["repo_id"] for d in datasets if d.get("repo_id")] or None,
        pipeline_tag="robotics",
    ).to_yaml()
    name = repo_id or "an ICVF value"
    lines = ["---", header, "---", f"# {name}", "",
             (f"An intent-conditioned value V(s, s+, z) (ICVF, `{model_config.get('type')}`) trained with "
              f"viva-lerobot {info.get('viva_lerobot_version', __version__)} on "
              f"`{info.get('obs_key') or model_config.get('obs_key')}` {model_config.get('obs_shape')}. "
              f"V(s, g) = mean over its {model_config.get('num_heads')} heads of V(s, g, g)."),
             "", "## How to load it", "", "```python",
             "from viva_lerobot.icvf.model import ICVFValue",
             f"value = ICVFValue.from_pretrained({(repo_id or '<this folder or hub id>')!r})",
             "v = value.value(s, g)   # (B,) for observations s and goals g of the shape above",
             "", "# or as a LeRobot reward model (viva_lerobot.rewards):",
             "import viva_lerobot.rewards",
             "from lerobot.rewards import make_reward_model, make_reward_model_config",
             f"cfg = make_reward_model_config('viva_icvf', value_path={(repo_id or '<this folder>')!r}, goal_state=[...])",
             "reward_model = make_reward_model(cfg)", "```", "", "## Training data", ""]
    if datasets:
        lines += ["| dataset | frames | weight | fingerprint | converter | licence |", "|---|---|---|---|---|---|"]
        for d in datasets:
            lines.append(f"| `{d.get('repo_id') or d.get('root')}` | {d.get('frames')} | "
                         f"{'' if d.get('weight') is None else d['weight']} | `{d.get('fingerprint')}` | "
                         f"{d.get('converter') or 'not viva-convert'} | {d.get('license') or 'not stated'} |")
    else:
        lines.append("Not recorded (the value was saved without its training record).")
    lines += ["", "## Licence", "",
              f"`{card_licence(info)}`: " + ("the licence every training dataset states." if card_licence(info) != "other"
                                            else "the training datasets do not all state one licence (table above); "
                                                 "the value inherits their terms."),
              "", "## Training", ""]
    recipe = info.get("recipe")
    if recipe:
        lines.append(f"- recipe: `{recipe['path']}` (sha256 `{recipe['sha256']}`)")
    if info.get("command"):
        lines.append(f"- command: `{info['command']}`")
    if info.get("steps") is not None:
        lines.append(f"- steps: {info['steps']}")
    if info.get("precision"):
        lines.append(f"- precision: {info['precision']}" + (f" ({info['precision_reason']})" if info.get("precision_reason")
                                                             else "") + (f", on {info['cpu']}" if info.get("cpu") else ""))
    if info.get("final_loss") is not None:
        lines.append(f"- final loss (mean of the last logging window): {info['final_loss']:.4f}")
    if info.get("created"):
        lines.append(f"- trained: {info['created']}")
    init = info.get("init_from")
    if init:
        before = ", ".join(f"`{d.get('repo_id') or d.get('root')}`" for d in init.get("datasets") or []) or "not recorded"
        lines.append(f"- fine-tuned from `{init['path']}` ({init.get('steps') or '?'} steps on {before}"
                     + ("; value heads re-initialised" if init.get("reset_heads") else "") + ")")
    evaluations = info.get("evaluations") or {}
    lines += ["", "## Value metrics", ""]
    if not evaluations:
        lines.append("Not evaluated yet (`viva-eval-value --value.path=<this folder> ...` adds them here).")
    for name, ev in evaluations.items():
        lines += [f"### {name}", ""]
        for k, v in ev.get("metrics", {}).items():
            lines.append(f"- `{k}`: {v:.3f}" if isinstance(v, float) else f"- `{k}`: {v}")
        for k, why in (ev.get("not_computed") or {}).items():
            lines.append(f"- `{k}`: not computed: {why}")
        for fig in ev.get("figures", []):
            lines.append(f"\n![{Path(fig).stem}]({fig})")
        lines.append("")
    if info.get("config"):
        lines += ["", "## Resolved training config", "", "```json", json.dumps(info["config"], indent=2), "```"]
    lines += ["", "## Model config", "", "```json", json.dumps(model_config, indent=2), "```", ""]
    return "\n".join(lines)


def copy_figures(info: dict, src_dir: Path | None, dst_dir: Path) -> None:
    """Copy the figures the card names (paths relative to the value folder) from `src_dir` to `dst_dir`."""
    if src_dir is None:
        return
    for ev in (info.get("evaluations") or {}).values():
        for rel in ev.get("figures", []):
            src, dst = Path(src_dir) / rel, Path(dst_dir) / rel
            if src.is_file() and src.resolve() != dst.resolve():
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, dst)


def write_card_files(folder: Path, info: dict, model_config: dict, repo_id: str | None = None) -> None:
    """value_card.json and README.md of the value in `folder`, each written atomically."""
    folder = Path(folder)
    _atomic_write(folder / CARD_INFO_FILE, json.dumps(info, indent=2, default=str))
    _atomic_write(folder / "README.md", model_card_text(info, model_config, repo_id))


def read_card_info(folder: Path) -> dict | None:
    p = Path(folder) / CARD_INFO_FILE
    return json.loads(p.read_text()) if p.is_file() else None


def update_card(model_dir: Path, name: str, metrics: dict, figures: list[Path], not_computed: dict | None = None,
                evaluated_on: dict | None = None) -> Path:
    """Add one evaluation (scalar metrics, figures copied into `figures/`) to the card of the value in
    `model_dir` and rewrite README.md. Returns the card's path."""
    model_dir = Path(model_dir)
    info = read_card_info(model_dir) or {"datasets": [], "evaluations": {}}
    rel_figs = []
    for f in figures:
        f = Path(f)
        if f.is_file():
            dst = model_dir / FIGURES_DIR / f"{_slug(name)}_{f.name}"
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(f, dst)
            rel_figs.append(str(dst.relative_to(model_dir)))
    scalars = {k: v for k, v in metrics.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
    info.setdefault("evaluations", {})[name] = {"metrics": scalars, "not_computed": not_computed or {},
                                                "figures": rel_figs, "evaluated_on": evaluated_on or {},
                                                "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    model_config = json.loads((model_dir / "config.json").read_text())
    write_card_files(model_dir, info, model_config)
    return model_dir / "README.md"


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)[:60]


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)
