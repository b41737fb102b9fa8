"""What every output records about how it was made: the resolved config, the recipe file and
content hashes of the input files (one place for these, used by dataset cards, `meta/viva.json`
and the value's model card).
"""

from __future__ import annotations

import hashlib
import shlex
from collections.abc import Iterable
from pathlib import Path
from typing import Any

HASH_CHUNK = 1 << 20


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file's bytes (hex), read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(HASH_CHUNK), b""):
            h.update(block)
    return h.hexdigest()


def source_hashes(files: Iterable[str], progress: bool = False) -> dict[str, str]:
    """sha256 of every entry of `files` that is a local file; other entries (`generated:...`,
    `minari:...`, folders) are not files and get no hash."""
    from tqdm.auto import tqdm

    paths = [f for f in files if Path(f).is_file()]
    out = {}
    for p in tqdm(paths, desc="hashing source files", unit="file", disable=not progress or len(paths) < 20):
        out[p] = file_sha256(p)
    return out


def resolved_config(cfg: Any) -> dict:
    """A draccus config as the plain dict it resolved to (every default and override filled in)."""
    import draccus

    return _plain(draccus.encode(cfg))


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    return x


def recipe_of(command: str) -> dict | None:
    """The `--config_path` recipe of a recorded command line: its path and sha256 (None without one)."""
    args = shlex.split(command)
    path = None
    for i, a in enumerate(args):
        if a.startswith("--config_path="):
            path = a.split("=", 1)[1]
        elif a == "--config_path" and i + 1 < len(args):
            path = args[i + 1]
    if path is None:
        return None
    p = Path(path)
    return {"path": path, "sha256": file_sha256(p) if p.is_file() else None}
