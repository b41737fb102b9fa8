"""`--source.type=video_folder`: any folder tree of videos as a LeRobot video dataset.

Every `.mp4`, `.webm`, `.avi` and `.mov` file under `--source.root` (hidden files and folders
left out), in sorted order; each file's task is the name of the folder it sits in (the root's
own name for files directly in it). Or a CSV manifest (`--source.manifest`) with columns
`file` (relative to the root, which defaults to the manifest's folder) and `task`, which then
decides the files, their order and their tasks. Sampling, preprocessing, episodes and
shards: see `viva_lerobot.converters.video_common`.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

from viva_lerobot.converters.base import Conversion, SourceConfig, require_folder
from viva_lerobot.converters.video_common import (
    VIDEO_EXTENSIONS,
    Clip,
    VideoSourceFields,
    probe_duration,
    video_conversion,
)
from viva_lerobot.errors import SourceError, VivaError


@SourceConfig.register_subclass("video_folder")
@dataclass
class VideoFolderSource(SourceConfig, VideoSourceFields):
    root: Path | None = None  # the folder tree of videos
    manifest: Path | None = None  # CSV with columns file, task (instead of the folder names)
    extensions: list[str] = field(default_factory=lambda: list(VIDEO_EXTENSIONS))

    def read(self) -> Conversion:
        if self.root is None and self.manifest is None:
            raise VivaError("--source.root (a folder of videos) or --source.manifest (a CSV of file, task) is required")
        manifest = Path(self.manifest).expanduser().resolve() if self.manifest is not None else None
        root = Path(self.root).expanduser().resolve() if self.root is not None else manifest.parent
        require_folder(root, "the video folder")
        files = read_manifest(manifest, root) if manifest is not None else find_videos(root, self.extensions)
        clips = [Clip(path=str(p), task=task, duration=probe_duration(p)) for p, task in files]
        tasks: dict[str, int] = {}
        for c in clips:
            tasks[c.task] = tasks.get(c.task, 0) + 1
        extra = {"video_folder": {"root": str(root), "manifest": str(self.manifest) if self.manifest else None,
                                  "files": len(clips), "tasks": tasks}}
        return video_conversion("video_folder", clips, self, extra)


def find_videos(root: Path, extensions: list[str]) -> list[tuple[Path, str]]:
    """(file, task) for every video under `root`, sorted; the task is the file's folder name."""
    require_folder(root, "the video folder")
    exts = {e.lower() if e.startswith(".") else f".{e.lower()}" for e in extensions}
    files = sorted(p for p in root.rglob("*")
                   if p.suffix.lower() in exts and p.is_file()
                   and not any(part.startswith(".") for part in p.relative_to(root).parts))
    if not files:
        raise SourceError(root, f"no video files ({', '.join(sorted(exts))}) under it")
    return [(p, p.parent.name) for p in files]


def read_manifest(path: Path, root: Path) -> list[tuple[Path, str]]:
    """(file, task) rows of a CSV manifest with columns `file` and `task`; every file must exist."""
    if not path.exists():
        raise SourceError(path, "manifest not found")
    try:
        return _manifest_rows(path, root)
    except (UnicodeDecodeError, csv.Error) as e:
        raise SourceError(path, f"not a readable CSV manifest ({type(e).__name__}: {e})") from None


def _manifest_rows(path: Path, root: Path) -> list[tuple[Path, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        columns = [c.strip() for c in reader.fieldnames or []]
        if "file" not in columns or "task" not in columns:
            raise SourceError(path, f"manifest needs columns 'file' and 'task', it has {columns}")
        rows = []
        for line, row in enumerate(reader, start=2):
            # Missing fields are None; extra fields (beyond the header) come as a list under None: ignored.
            row = {k.strip(): (v or "").strip() for k, v in row.items() if k is not None and not isinstance(v, list)}
            if not row["file"]:
                continue
            if not row["task"]:
                raise SourceError(path, f"line {line}: empty task for {row['file']}")
            p = Path(row["file"]).expanduser()
            p = p if p.is_absolute() else root / p
            if not p.is_file():
                raise SourceError(p, f"listed in {path} (line {line}) but not found")
            rows.append((p, row["task"]))
    if not rows:
        raise SourceError(path, "manifest lists no files")
    return rows
