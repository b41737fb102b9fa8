"""Where a dataset is written, safely: the temporary folder beside the destination, what `--overwrite=true` may
replace (a LeRobot dataset or an empty folder, nothing else), the move into place in one rename (undone when a kill
stopped a replacement between its two renames), and the clean-up of what killed conversions left."""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

from viva_lerobot.errors import VivaError
from viva_lerobot.files import check_output_path

log = logging.getLogger(__name__)


def tmp_folder_of(root: Path) -> Path:
    return root.parent / f".{root.name}.tmp-{os.getpid()}"


def is_lerobot_dataset(folder: Path) -> bool:
    return (Path(folder) / "meta" / "info.json").is_file()


# What a LeRobot dataset folder consists of (lerobot's v3.0 and v2.1 layouts, and this toolkit's
# card and meta/viva.json): top-level entry -> the file suffixes allowed anywhere below it.
# `--overwrite=true` deletes the whole folder, so it may replace only a folder holding nothing else.
_DATASET_LAYOUT = {"meta": (".json", ".jsonl", ".parquet"), "data": (".parquet",), "videos": (".mp4",),
                   "images": (".png", ".jpg", ".jpeg")}
_DATASET_TOP_FILES = ("README.md", ".gitattributes")


def foreign_files(folder: Path, limit: int = 3) -> list[str]:
    """Up to `limit` paths (relative to `folder`) that are not part of a LeRobot dataset: files
    outside the layout above, files of other kinds inside it, links; and meta/info.json itself
    when it is not lerobot's (a JSON object with a codebase_version)."""
    folder = Path(folder)
    found: list[str] = []
    for top in sorted(folder.iterdir()):
        if top.is_symlink() or (top.is_file() and top.name not in _DATASET_TOP_FILES):
            found.append(top.name)
        elif top.is_dir():
            if top.name not in _DATASET_LAYOUT:
                found.append(top.name + "/")
            else:
                for p in sorted(top.rglob("*")):
                    if p.is_symlink() or (not p.is_dir() and p.suffix.lower() not in _DATASET_LAYOUT[top.name]):
                        found.append(str(p.relative_to(folder)))
                        break  # one per folder is enough to name
        elif not top.is_file():  # a socket, a fifo, ...
            found.append(top.name)
        if len(found) >= limit:
            return found
    info = folder / "meta" / "info.json"
    if info.is_file():
        try:
            ok = "codebase_version" in json.loads(info.read_text())
        except (ValueError, TypeError, OSError, UnicodeDecodeError):
            ok = False
        if not ok:
            found.append("meta/info.json (not a LeRobot dataset's)")
    return found[:limit]


def check_output_folder(root: Path, overwrite: bool) -> None:
    """Refuse to write over anything but a LeRobot dataset or an empty folder.

    `--overwrite=true` replaces a dataset; it must never empty a folder of someone's other files. A root
    that could not be written (names too long, below a file, a read-only folder) or read back (glob
    characters) is refused here too, before anything is written. A replacement that a kill interrupted is undone
    first (`restore_interrupted_replacement`)."""
    check_output_path(root, "--dataset.root", beside=True, no_glob=True)
    restore_interrupted_replacement(root)
    if not root.exists() and not root.is_symlink():
        return
    if not root.is_dir():
        raise VivaError(f"{root}: exists and is not a folder; choose another --dataset.root")
    if not overwrite:
        raise VivaError(f"{root}: output folder already exists (pass --overwrite=true to replace it)")
    check_replaceable(root)


def check_replaceable(root: Path) -> None:
    """An empty folder, or a LeRobot dataset and nothing else: what --overwrite=true may delete."""
    if not any(root.iterdir()):
        return
    foreign = foreign_files(root)
    if foreign or not is_lerobot_dataset(root):
        shown = ", ".join(foreign) if foreign else ", ".join(sorted(p.name for p in root.iterdir())[:3])
        raise VivaError(f"{root}: --overwrite=true replaces only a LeRobot dataset (meta/, data/, videos/, images/, "
                        f"README.md) or an empty folder, and this one holds other files ({shown}); nothing was "
                        "changed: choose another --dataset.root or move those files yourself")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, someone else's
        return True
    return True


def restore_interrupted_replacement(root: Path) -> Path | None:
    """Put back the dataset that an `--overwrite=true` replacement had moved aside when a kill stopped it.

    `move_into_place` replaces a dataset in two renames (the old one to `.<name>.old-<pid>`, the new one into
    place); SIGKILL between them leaves `root` missing and the old dataset beside it, which the stale clean-up
    would delete. So, when `root` is missing and a dead process's `.old-` folder is there, it is moved back (the
    interrupted command did not finish: its own output is discarded by the clean-up). Returns what was restored."""
    if root.exists() or root.is_symlink() or not root.parent.is_dir():
        return None
    for p in sorted(root.parent.glob(f".{root.name}.old-*")):
        pid = p.name.rpartition("-")[2]
        if p.is_dir() and not p.is_symlink() and pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            os.replace(p, root)
            log.warning("%s: restored the dataset that conversion process %s (no longer running) had moved aside to "
                        "replace it", root, pid)
            return root
    return None


def clean_stale_temporaries(root: Path) -> list[Path]:
    """Remove what killed conversions into `root` left beside it: `.<name>.tmp-<pid>` and
    `.<name>.old-<pid>` folders whose process is gone (SIGKILL skips every clean-up). Returns them."""
    removed = []
    if not root.parent.is_dir():
        return removed
    for p in root.parent.glob(f".{root.name}.*-*"):
        kind, _, pid = p.name[len(root.name) + 2:].rpartition("-")
        if kind not in ("tmp", "old") or not pid.isdigit() or int(pid) == os.getpid() or _pid_alive(int(pid)):
            continue
        log.warning("removing %s, left by conversion process %s that is no longer running", p, pid)
        shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        removed.append(p)
    return removed



def move_into_place(tmp: Path, root: Path, overwrite: bool) -> None:
    if root.exists():
        try:
            if not overwrite:
                raise VivaError("")
            check_replaceable(root)  # again: the folder may have changed while converting
        except VivaError:
            raise VivaError(f"{root}: a folder appeared there while converting, or files were added to it, and it "
                            "is not a dataset this conversion may replace; the conversion was discarded and that "
                            "folder left as it is") from None
        old = root.parent / f".{root.name}.old-{os.getpid()}"
        os.replace(root, old)
        os.replace(tmp, root)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, root)


