"""`meta/viva.json` of datasets that lerobot's own tools made out of converted ones.

lerobot's `lerobot-edit-dataset --operation.type=merge` (`dataset_tools.merge_datasets`, i.e.
`aggregate_datasets`) writes `meta/info.json`, tasks, stats, episodes, data and videos; it does
not carry `meta/viva.json` or the dataset card. `rebuild_merged_meta` rebuilds both from the parts:
it checks that the merged dataset is the parts in that order (episode lengths), then records
every part (its provenance, fingerprint and the episode and frame ranges it became) and, as the
merged `extra`, every source-metadata entry that all parts agree on. Entries the parts disagree
on (two mazes, two corruption goals) are listed under `extra_conflicts`, so a reader can say
why it cannot compute what needs them (`meta_problem`, `viva-eval-value`).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from viva_lerobot import __version__
from viva_lerobot.data.card import VIVA_META_FILE, dataset_card, json_default, read_viva_meta
from viva_lerobot.errors import VivaError
from viva_lerobot.invocation import command_line

REBUILD_HINT = "viva-merge-meta --dataset.root=<merged> --parts='[<part>, ...]' rebuilds it from the merged parts"


def _episodes(root: Path) -> tuple[np.ndarray, np.ndarray | None, dict]:
    """(episode lengths, the first frame of each episode of a numeric feature or None, info) of a dataset."""
    from viva_lerobot.data.index import _numeric_column
    from viva_lerobot.data.local import open_local_dataset
    from viva_lerobot.features import LEROBOT_INDEX_KEYS

    ds = open_local_dataset(root, f"local/{root.name}")
    eps = ds.meta.episodes
    order = np.argsort(np.asarray(eps["episode_index"]))
    starts = np.asarray(eps["dataset_from_index"], dtype=np.int64)[order]
    lengths = np.asarray(eps["dataset_to_index"], dtype=np.int64)[order] - starts
    numeric = [k for k, f in ds.meta.features.items()
               if k not in LEROBOT_INDEX_KEYS and f["dtype"].startswith("float")]
    firsts = _numeric_column(ds.hf_dataset, numeric[0])[starts] if numeric else None
    return lengths, firsts, {"fps": ds.meta.fps, "repo_id": ds.meta.repo_id}


def merged_viva_meta(root: str | Path, parts: list[str | Path], repo_id: str | None = None) -> dict:
    """The `meta/viva.json` of `root`, the merge of `parts` (in the order they were merged)."""
    from viva_lerobot.data.index import dataset_fingerprint

    root = Path(root).expanduser().resolve()
    parts = [Path(p).expanduser().resolve() for p in parts]
    if not parts:
        raise VivaError("give the merged parts: --parts='[<dataset>, ...]' in the order they were merged")
    merged_lengths, merged_firsts, info = _episodes(root)
    part_eps = [_episodes(p) for p in parts]
    part_lengths = [e[0] for e in part_eps]
    joined = np.concatenate(part_lengths)
    same = len(joined) == len(merged_lengths) and np.all(joined == merged_lengths)
    if same and merged_firsts is not None and all(e[1] is not None for e in part_eps):
        # The episodes' first frames too, so that parts of equal lengths in another order are caught.
        firsts = np.concatenate([e[1] for e in part_eps])
        same = firsts.shape == merged_firsts.shape and np.array_equal(firsts, merged_firsts)
    if not same:
        raise VivaError(f"{root} is not the merge of {[str(p) for p in parts]} in this order: it has "
                        f"{len(merged_lengths)} episodes ({int(merged_lengths.sum())} frames), the parts "
                        f"{len(joined)} ({int(joined.sum())} frames), or their episodes differ")
    metas = [read_viva_meta(p) for p in parts]
    merged_from, ep0, fr0 = [], 0, 0
    for p, lengths, m in zip(parts, part_lengths, metas):
        n_ep, n_fr = len(lengths), int(lengths.sum())
        merged_from.append({"root": str(p), "repo_id": m.get("repo_id") or f"local/{p.name}",
                            "fingerprint": dataset_fingerprint(p), "episodes": [ep0, ep0 + n_ep],
                            "frames": [fr0, fr0 + n_fr], "viva_meta": m or None})
        ep0, fr0 = ep0 + n_ep, fr0 + n_fr
    extra, conflicts = _common_extra(metas, parts)
    tasks: dict[str, int] = {}
    dropped: dict[str, int] = {}
    for m in metas:
        for t, n in m.get("tasks", {}).items():
            tasks[t] = tasks.get(t, 0) + n
        for why, n in m.get("dropped", {}).items():
            dropped[why] = dropped.get(why, 0) + n
    converters = sorted({m.get("converter", "?") for m in metas if m})
    return {
        "viva_lerobot_version": __version__,
        "repo_id": repo_id or info["repo_id"],
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "episodes": len(merged_lengths),
        "frames": int(merged_lengths.sum()),
        "fps": info["fps"],
        "tasks": tasks,
        "converter": "merge(" + ", ".join(converters) + ")",
        "source_files": [f for m in metas for f in m.get("source_files", [])],
        "source_sha256": {k: v for m in metas for k, v in (m.get("source_sha256") or {}).items()},
        "command": command_line(),
        "config": {"root": str(root), "parts": [str(p) for p in parts]},
        "recipe": None,
        "dropped": dropped,
        "skipped": [s for m in metas for s in m.get("skipped", [])],
        "extra": extra,
        "extra_conflicts": conflicts,
        "merged_from": merged_from,
    }


# Entries of `extra` that are counts over the episodes: summed over the parts (the rest of such an
# entry must agree). "counts": every number in it (the video converters' frame and clip counts).
SUMMED_EXTRA = {"counts": None, "corruption": ("dropped_episodes", "kept_episodes")}


def _merge_entry(key: str, values: list):
    """The merged value of one `extra` entry, or raise ValueError when the parts disagree."""
    summed = SUMMED_EXTRA.get(key, ())
    if key in SUMMED_EXTRA and all(isinstance(v, dict) for v in values):
        fields = set().union(*values) if summed is None else set(summed)
        rest = [json.dumps({k: x for k, x in v.items() if k not in fields}, sort_keys=True, default=json_default)
                for v in values]
        if len(set(rest)) == 1:
            merged = dict(values[0])
            for f in fields:
                if all(isinstance(v.get(f), (int, float)) for v in values):
                    merged[f] = sum(v[f] for v in values)
            return merged
    encoded = [json.dumps(v, sort_keys=True, default=json_default) for v in values]
    if len(set(encoded)) == 1:
        return values[0]
    raise ValueError("; ".join(encoded))


def _common_extra(metas: list[dict], parts: list[Path]) -> tuple[dict, dict[str, str]]:
    """Source metadata every part agrees on (counts summed), and why each other entry was left out."""
    keys = sorted({k for m in metas for k in m.get("extra", {})})
    common, conflicts = {}, {}
    for k in keys:
        missing = [p for p, m in zip(parts, metas) if k not in m.get("extra", {})]
        if missing:
            conflicts[k] = "missing in " + ", ".join(
                f"{p}" + ("" if read_viva_meta(p) else " (no meta/viva.json)") for p in missing)
            continue
        try:
            common[k] = _merge_entry(k, [m["extra"][k] for m in metas])
        except ValueError:
            conflicts[k] = "the parts differ: " + "; ".join(
                f"{p.name}: {json.dumps(m['extra'][k], sort_keys=True, default=json_default)[:120]}"
                for p, m in zip(parts, metas))
    return common, conflicts


# How the two files merge-meta writes are recognised as written by this toolkit or by lerobot, and so replaceable:
# a card made by `dataset_card` carries the viva-lerobot tag; one made by lerobot (its card_template.md) says so.
CARD_MARKERS = ("- viva-lerobot", "This dataset was created using [LeRobot]")


def _check_replaceable_meta(root: Path) -> None:
    """merge-meta replaces README.md and meta/viva.json only where they are absent or were written by viva-lerobot
    or lerobot; a card or a file of the user's is never replaced (viva_lerobot/outputs.py's rule)."""
    card = root / "README.md"
    if card.is_symlink() or (card.exists() and not card.is_file()):
        raise VivaError(f"{card}: not a plain file; viva-merge-meta would replace it with the dataset card")
    if card.is_file():
        try:
            text = card.read_text(errors="replace")
        except OSError as e:
            raise VivaError(f"{card}: cannot be read ({e.strerror or e})") from e
        if not any(m in text for m in CARD_MARKERS):
            raise VivaError(f"{card}: a card that neither viva-lerobot nor lerobot wrote; viva-merge-meta writes the "
                            "merged dataset's card there and never replaces a file of yours: move it away first")
    meta = root / VIVA_META_FILE
    if meta.exists() or meta.is_symlink():
        try:
            ok = meta.is_file() and not meta.is_symlink() and "viva_lerobot_version" in json.loads(meta.read_text())
        except (ValueError, TypeError, OSError, UnicodeDecodeError):
            ok = False
        if not ok:
            raise VivaError(f"{meta}: not a meta/viva.json that viva-lerobot wrote; viva-merge-meta never replaces "
                            "a file it did not write: move it away first")


def rebuild_merged_meta(root: str | Path, parts: list[str | Path], repo_id: str | None = None) -> dict:
    """Write `meta/viva.json` and the dataset card of a merged dataset (each file atomically)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    from viva_lerobot.outputs import resolve

    root = resolve(root, "--dataset.root")
    resolved_parts = [resolve(p, "--parts") for p in parts]
    if root in resolved_parts:
        raise VivaError(f"--parts names the merged dataset itself ({root}); give the datasets it was merged from")
    _check_replaceable_meta(root)
    summary = merged_viva_meta(root, parts, repo_id)
    features = {k: v for k, v in LeRobotDatasetMetadata(summary["repo_id"], root=root).features.items()
                if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")}
    card = dataset_card(summary, features)
    card += "\n## Merged from\n" + "".join(
        f"- `{p['repo_id']}` ({p['root']}, fingerprint `{p['fingerprint']}`): episodes {p['episodes'][0]}-"
        f"{p['episodes'][1] - 1}, frames {p['frames'][0]}-{p['frames'][1] - 1}\n" for p in summary["merged_from"])
    if summary["extra_conflicts"]:
        card += "\nSource metadata the parts disagree on (not in `extra`):\n" + "".join(
            f"- `{k}`: {why}\n" for k, why in summary["extra_conflicts"].items())
    for rel, text in ((VIVA_META_FILE, json.dumps(summary, indent=2, default=json_default)), ("README.md", card)):
        path = root / rel
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)
    return summary


def meta_problem(root: str | Path, meta: dict | None = None) -> str | None:
    """Why `meta/viva.json` of `root` cannot be used (None when it can): missing, or left from
    before an edit (its counts differ from meta/info.json's)."""
    root = Path(root)
    meta = read_viva_meta(root) if meta is None else meta
    if not meta:
        return (f"{root} has no {VIVA_META_FILE} (not written by viva-convert, or made by lerobot-edit-dataset, "
                f"which does not carry it; {REBUILD_HINT})")
    info_path = root / "meta" / "info.json"
    if info_path.exists():
        info = json.loads(info_path.read_text())
        if (info.get("total_episodes"), info.get("total_frames")) != (meta.get("episodes"), meta.get("frames")):
            return (f"{root}/{VIVA_META_FILE} records {meta.get('episodes')} episodes and {meta.get('frames')} frames "
                    f"but meta/info.json has {info.get('total_episodes')} and {info.get('total_frames')}: it is left from "
                    f"before the dataset was edited ({REBUILD_HINT})")
    return None
