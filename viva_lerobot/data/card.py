"""A dataset's own record: `meta/viva.json` and the dataset card (README.md) that every converter writes, reading
the record back (`read_viva_meta`), and pushing a checked local dataset to the hub with its card."""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from viva_lerobot.errors import VivaError

log = logging.getLogger(__name__)

VIVA_META_FILE = "meta/viva.json"


def json_default(x):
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
        lines += ["", "## Source metadata", "```json", json.dumps(extra, indent=2, default=json_default), "```"]
    if "per_episode" in summary["extra"]:
        lines += ["", "Per-episode records (" + ", ".join(f"`{k}`" for k in summary["extra"]["per_episode"])
                  + ") are in `meta/viva.json` under `extra.per_episode`."]
    if summary.get("config"):
        lines += ["", "## Resolved config", "The command's config with every default filled in:", "```json",
                  json.dumps(summary["config"], indent=2, default=json_default), "```"]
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

