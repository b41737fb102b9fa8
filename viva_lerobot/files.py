"""Reading JSON files and checking output paths, each a one-line VivaError naming the file or flag.

- `read_json_object`: a file that must hold a JSON object (config.json, info.json, viva.json):
  unreadable, not JSON, or JSON of another kind (a list, a number) is one line naming the file.
- `read_jsonl`: a log of one JSON object per line (log.jsonl). A last line without its newline
  that does not parse is a write cut short by a kill, and is dropped; any other bad line is an error.
- `check_output_path`: before anything is written, a path whose names are too long, that lies below
  a file, in a folder nothing can be created in, or (for a dataset root) holds glob characters.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

from viva_lerobot.errors import VivaError

NAME_MAX = 255  # bytes of one file name (Linux, macOS and Windows file systems alike)
PATH_MAX = 4096  # bytes of a whole path (Linux)
GLOB_CHARS = "[]*?"


def jsonable(x):
    """`x` (a draccus-encoded config, say) as plain JSON types: tuples become lists, anything else unknown a string."""
    return json.loads(json.dumps(x, default=lambda o: list(o) if isinstance(o, tuple) else str(o)))


def sha256_of(path: str | Path) -> str:
    """The sha256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_json_object(path: str | Path, what: str = "") -> dict:
    """The JSON object in `path`; `what` says what the file is for ("the value cannot be loaded")."""
    path = Path(path)
    why = f"; {what}" if what else ""
    try:
        data = json.loads(path.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise VivaError(f"{path}: not valid JSON ({e}){why}") from e
    except OSError as e:
        raise VivaError(f"{path}: cannot be read ({e.strerror or e}){why}") from e
    if not isinstance(data, dict):
        raise VivaError(f"{path}: a JSON {type(data).__name__}, where an object (a {{...}} of settings) was "
                        f"expected{why}")
    return data


def read_jsonl(path: str | Path, what: str = "") -> list[dict]:
    """The records of a JSON-lines log ([] when there is no file)."""
    path = Path(path)
    if not path.exists():
        return []
    why = f"; {what}" if what else ""
    try:
        text = path.read_bytes().decode()
    except UnicodeDecodeError as e:
        raise VivaError(f"{path}: not a JSON-lines log (not UTF-8 text: {e}){why}") from e
    lines = text.split("\n")
    records = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as e:
            if i == len(lines) and records:  # the last line, without its newline: a write cut short
                break
            raise VivaError(f"{path}: line {i} is not JSON ({e}){why}") from e
        if not isinstance(rec, dict):
            raise VivaError(f"{path}: line {i} is a JSON {type(rec).__name__}, not a record{why}")
        records.append(rec)
    return records


def check_output_path(path: str | Path, flag: str, *, beside: bool = False, no_glob: bool = False) -> Path:
    """Refuse, before anything is written, an output path that cannot be created or written.

    `beside`: the command writes next to `path` first (a temporary folder) and moves it into place,
    so the folder that must be writable is the parent's. `no_glob`: the path is read back through
    glob patterns (lerobot's dataset loader), so it may not hold glob characters."""
    text = str(path)
    shown = f"{flag}={text if len(text) <= 120 else text[:60] + '...' + text[-40:]}"
    p = Path(path).expanduser().absolute()
    for part in p.parts:
        n = len(os.fsencode(part))
        if n > NAME_MAX:
            raise VivaError(f"{shown}: the name {part[:24]}... is {n} bytes long, more than a file name may be "
                            f"({NAME_MAX} bytes); choose a shorter one")
    if len(os.fsencode(str(p))) >= PATH_MAX:
        raise VivaError(f"{shown}: the path is {len(os.fsencode(str(p)))} bytes long, more than a path may be "
                        f"({PATH_MAX - 1}); choose a shorter one")
    if no_glob and any(c in GLOB_CHARS for c in str(p)):
        raise VivaError(f"{shown}: the path holds one of {' '.join(GLOB_CHARS)}, which lerobot reads as a glob "
                        "pattern, so the dataset could not be read back; choose a name without them")
    start = p.parent if beside else p
    folder = start
    while not os.path.lexists(folder):
        folder = folder.parent
    if not folder.is_dir():
        raise VivaError(f"{shown}: {folder} is a file, so no folder can be made below it")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".viva-write-check-", dir=folder))
    except OSError as e:
        raise VivaError(f"{shown}: nothing can be written in {folder} ({e.strerror or e})") from e
    return p
