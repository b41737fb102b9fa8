"""The one rule for what a command writes, checked before any work starts.

Every output of every command:
1. never lies inside, or is, one of the command's inputs (a dataset, a value, an agent, a goal file): the
   inputs are never changed. The one exception is written down where it is used: viva-progress's file may be a
   file at the top of the dataset it weights, LeRobot's own place for RA-BC progress (its SARM writer puts
   `sarm_progress.parquet` there), never a file of the dataset itself.
2. never replaces a file that this toolkit did not write. In an output folder, the files a command wrote are
   listed in the folder's manifest, `.viva-outputs.json`; a file of that name that the manifest does not list
   is refused, so a user's `report_card.json` or `notes.txt` stays. A single output file (viva-progress) is
   replaced only when it carries its writer's own record (`owned`).
3. is written under a temporary name and moved into place (`write_atomic`), so no reader sees half a file and a
   kill leaves the old one.

A refused path is one line (VivaError, exit 2) naming the flag, the path and what is in the way. The dataset
writer's own rule (`--overwrite=true` replaces only a LeRobot dataset, data/writer.py) and the run folders of
viva-train and viva-rl (a finished run is never replaced without `--overwrite` / `--resume`) are kept by their
commands; they call `check_not_inside_inputs` too.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

from viva_lerobot.errors import VivaError
from viva_lerobot.files import check_output_path

MANIFEST = ".viva-outputs.json"
# The files a LeRobot dataset folder holds at its top (data/writer.py's layout): never an output's name.
DATASET_TOP = ("README.md", ".gitattributes", "meta", "data", "videos", "images")


def resolve(path: str | Path, flag: str) -> Path:
    """`path` made absolute with its links followed; a link loop is one line."""
    try:
        return Path(path).expanduser().resolve()
    except (RuntimeError, OSError) as e:  # Python 3.12: RuntimeError for a symlink loop
        raise VivaError(f"{flag}={path}: cannot be resolved ({e}); a symlink loop?") from e


def _shown(flag: str, path) -> str:
    text = str(path)
    return f"{flag}={text if len(text) <= 120 else text[:60] + '...' + text[-40:]}"


def check_not_inside_inputs(path: str | Path, flag: str, inputs: Mapping[str, str | Path | None], *,
                            top_file_of: Iterable[str] = ()) -> Path:
    """Refuse an output that is one of `inputs` (name -> path) or lies inside one. `top_file_of`: names of inputs
    (datasets) inside which a file directly at the top is allowed, if it is not one of the dataset's own."""
    out = resolve(path, flag)
    allowed = set(top_file_of)
    for name, given in inputs.items():
        if given is None or str(given) == "":
            continue
        try:
            inp = Path(given).expanduser().resolve()
        except (RuntimeError, OSError):
            continue  # the input's own reader names a bad input path
        if out == inp:
            raise VivaError(f"{_shown(flag, path)}: that is the {name} ({given}) this command reads; an output never "
                            "replaces an input: choose another path")
        if inp in out.parents:
            if name in allowed and out.parent == inp and out.name not in DATASET_TOP:
                continue
            raise VivaError(f"{_shown(flag, path)}: lies inside the {name} {given}, which this command reads and never "
                            "changes: choose a path outside it")
    return out


def read_manifest(folder: Path) -> dict[str, str]:
    """file name -> the command that wrote it, of an output folder ({} when there is none or it is unreadable)."""
    try:
        data = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return {}
    files = data.get("files") if isinstance(data, dict) else None
    return {str(k): str(v) for k, v in files.items()} if isinstance(files, dict) else {}


def check_output_dir(folder: str | Path, flag: str, files: Iterable[str], command: str,
                     inputs: Mapping[str, str | Path | None] | None = None) -> Path:
    """An output folder that `command` will write `files` (names relative to it) into: not an input nor inside
    one, a folder (or nothing yet) where things can be written, and none of `files` there unless a viva command
    wrote it (the manifest). Returns the folder, absolute."""
    out = check_not_inside_inputs(folder, flag, inputs or {})
    if out.exists() and not out.is_dir():
        raise VivaError(f"{_shown(flag, folder)}: is a file, not a folder; choose another {flag}")
    check_output_path(out, flag)
    mine = read_manifest(out) if out.is_dir() else {}
    for name in files:
        p = out / name
        if not (p.exists() or p.is_symlink()):
            continue
        if p.is_symlink() or not p.is_file():
            raise VivaError(f"{_shown(flag, folder)}: holds {name}, which is not a plain file, where {command} "
                            "would write its own; choose another folder or move it")
        if name not in mine:
            raise VivaError(f"{_shown(flag, folder)}: holds {name}, which {command} did not write (it is not in the "
                            f"folder's {MANIFEST}), and would replace it; choose another folder or move that file")
    return out


def check_output_file(path: str | Path, flag: str, command: str, owned: Callable[[Path], bool],
                      inputs: Mapping[str, str | Path | None] | None = None, top_file_of: Iterable[str] = ()) -> Path:
    """A single output file: not an input nor inside one (but see `top_file_of`), not a folder, and an existing
    file only where `owned(path)` says this command wrote it. Returns the path, absolute."""
    out = check_not_inside_inputs(path, flag, inputs or {}, top_file_of=top_file_of)
    if out.is_dir():
        raise VivaError(f"{_shown(flag, path)}: is a folder; give a file name (e.g. {out / 'name'})")
    check_output_path(out, flag, beside=True)
    if out.exists() or os.path.lexists(out):
        if Path(path).is_symlink() or not out.is_file():
            raise VivaError(f"{_shown(flag, path)}: exists and is not a plain file; choose another path")
        try:
            ours = owned(out)
        except Exception:  # noqa: BLE001  (a file that cannot even be read as ours is not ours)
            ours = False
        if not ours:
            raise VivaError(f"{_shown(flag, path)}: a file that {command} did not write is there, and would be "
                            "replaced; choose another path or move that file")
    return out


def write_atomic(path: Path, data: str | bytes) -> Path:
    """`data` to `path` through a temporary name in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@contextmanager
def atomic_target(path: Path) -> Iterator[Path]:
    """A temporary name beside `path` for a writer that takes a path (savefig, an encoder), moved to `path` when the
    block ends without an error, removed when it fails. The temporary name keeps the suffix (writers read it)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def record_outputs(folder: Path, command: str, files: Iterable[str]) -> None:
    """Add `files` (written by `command` into `folder`) to the folder's manifest."""
    folder = Path(folder)
    mine = read_manifest(folder)
    mine.update({str(f): command for f in files})
    write_atomic(folder / MANIFEST, json.dumps({"about": "files written here by viva-lerobot commands; a command "
                                                         "replaces only files listed here", "files": mine}, indent=1))
