"""`--source.type=ego4d`: Ego4D videos as downloaded by the `ego4d` CLI, as a LeRobot video dataset.

Layout: `<root>/v2/ego4d.json` and `<root>/v2/<dataset>/<uid>.mp4`. With `--source.dataset=clips`
(the default) the files are clips named by `clip_uid` (`ego4d.json` `clips[]`: `clip_uid`,
`video_uid`, `video_start_sec`, `video_end_sec`); with `full_scale` (or `video_540ss`) they are
whole videos named by `video_uid` (`videos[]`: `video_uid`, `duration_sec`, `scenarios[]`).

Selection, in this order: `uids` (clip or video uids; each must be listed and downloaded),
`scenarios` (a clip is kept when its video has one of them), then `max_hours` (clips in the
metadata's order until the next one would pass the cap). Without `uids`, clips listed but not
downloaded are left out and counted. Each episode's task is its video's scenarios, joined by
"; ". Sampling, preprocessing, episodes and shards: see `viva_lerobot.converters.video_common`.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from viva_lerobot.converters.base import Conversion, SourceConfig, require_folder
from viva_lerobot.converters.video_common import Clip, VideoSourceFields, video_conversion
from viva_lerobot.errors import SourceError, VivaError

NO_SCENARIO_TASK = "ego4d video"
MAX_LISTED = 100  # uids of left-out clips kept in meta/viva.json (the count is always there)
log = logging.getLogger(__name__)


@SourceConfig.register_subclass("ego4d")
@dataclass
class Ego4DSource(SourceConfig, VideoSourceFields):
    root: Path | None = None  # the folder the ego4d CLI downloaded into (it holds v2/)
    dataset: str = "clips"  # clips (files named by clip_uid) or full_scale / video_540ss (by video_uid)
    version: str = "v2"
    metadata: Path | None = None  # default: <root>/<version>/ego4d.json
    scenarios: list[str] | None = None  # e.g. [Cooking, "Cleaning / laundry"]
    uids: list[str] | None = None  # clip or video uids
    max_hours: float | None = None  # cap on the selected video duration

    def read(self) -> Conversion:
        if self.root is None:
            raise VivaError("--source.root is required: the folder the ego4d CLI downloaded into (it holds v2/)")
        root = require_folder(Path(self.root).expanduser().resolve(), "the Ego4D root folder")
        meta_path = Path(self.metadata).expanduser().resolve() if self.metadata else root / self.version / "ego4d.json"
        meta = read_metadata(meta_path)
        folder = root / self.version / self.dataset
        entries = metadata_entries(meta, meta_path, clips=self.dataset == "clips")
        listed = len(entries)
        if self.uids:
            entries = select_uids(entries, self.uids, meta_path)
        if self.scenarios:
            entries = select_scenarios(entries, self.scenarios, meta_path)
        if self.uids:
            for e in entries:
                if not (folder / f"{e['uid']}.mp4").exists():
                    raise SourceError(folder / f"{e['uid']}.mp4", f"uid {e['uid']} is in {meta_path.name} but its video "
                                      "was not downloaded")
            missing = 0
        else:
            present = [e for e in entries if (folder / f"{e['uid']}.mp4").exists()]
            absent = [e["uid"] for e in entries if (folder / f"{e['uid']}.mp4").exists() is False]
            missing = len(absent)
            if not present:
                raise SourceError(folder, f"none of the {len(entries)} selected {self.dataset} of {meta_path.name} "
                                  "is downloaded here" + ("" if folder.is_dir() else " (the folder does not exist)"))
            if missing:
                log.warning("%d of the %d selected %s listed in %s are not downloaded in %s and are left out "
                            "(the first: %s)", missing, len(entries), self.dataset, meta_path.name, folder,
                            ", ".join(absent[:5]))
            entries = present
        if self.max_hours is not None:
            entries = cap_hours(entries, self.max_hours)
            if not entries:
                raise VivaError(f"--source.max_hours={self.max_hours}: the first selected video is already longer")
        clips = [Clip(path=str(folder / f"{e['uid']}.mp4"), task=e["task"], duration=e["duration"], uid=e["uid"])
                 for e in entries]
        scenario_counts: dict[str, int] = {}
        for e in entries:
            for sc in e["scenarios"]:
                scenario_counts[sc] = scenario_counts.get(sc, 0) + 1
        extra = {"ego4d": {
            "metadata": str(meta_path), "dataset": self.dataset, "listed": listed, "selected": len(clips),
            "not_downloaded": missing, "not_downloaded_uids": absent[:MAX_LISTED] if not self.uids else [],
            "scenarios": scenario_counts,
            "selection": {"uids": len(self.uids) if self.uids else None, "scenarios": self.scenarios,
                          "max_hours": self.max_hours},
        }}
        dropped = {f"listed {self.dataset} not downloaded": missing} if missing else {}
        return video_conversion("ego4d", clips, self, extra, dropped=dropped)


def read_metadata(path: Path) -> dict:
    if not path.exists():
        raise SourceError(path, "Ego4D metadata not found (the ego4d CLI writes it beside the video folders; "
                          "or pass --source.metadata)")
    try:
        meta = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SourceError(path, f"not valid JSON: {e}") from e
    if not isinstance(meta, dict) or not isinstance(meta.get("videos"), list):
        raise SourceError(path, "expected an object with a 'videos' list (Ego4D's ego4d.json)")
    return meta


def metadata_entries(meta: dict, path: Path, clips: bool) -> list[dict]:
    """One dict per clip (or per video): uid, video_uid, duration, scenarios, task."""
    videos = {}
    for i, v in enumerate(meta["videos"]):
        if not isinstance(v, dict) or "video_uid" not in v:
            raise SourceError(path, f"videos[{i}] has no video_uid")
        videos[v["video_uid"]] = v
    out = []
    if clips:
        if not isinstance(meta.get("clips"), list):
            raise SourceError(path, "no 'clips' list (needed for --source.dataset=clips)")
        for i, c in enumerate(meta["clips"]):
            if not isinstance(c, dict) or "clip_uid" not in c:
                raise SourceError(path, f"clips[{i}] has no clip_uid")
            video = videos.get(c.get("video_uid"), {})
            start = _seconds(c.get("video_start_sec"), path, f"clips[{i}].video_start_sec")
            end = _seconds(c.get("video_end_sec"), path, f"clips[{i}].video_end_sec")
            duration = end - start if start is not None and end is not None else None
            out.append(_entry(str(c["clip_uid"]), c.get("video_uid"), duration, video))
    else:
        for i, v in enumerate(meta["videos"]):
            d = _seconds(v.get("duration_sec"), path, f"videos[{i}].duration_sec")
            out.append(_entry(str(v["video_uid"]), v["video_uid"], d, v))
    return out


def _seconds(value, path: Path, field: str) -> float | None:
    """A time in seconds from the metadata (None when absent); anything else is a SourceError."""
    if value is None:
        return None
    try:
        t = float(value)
    except (TypeError, ValueError):
        raise SourceError(path, f"{field} is not a number: {value!r}") from None
    if t != t or t in (float("inf"), float("-inf")) or t < 0:
        raise SourceError(path, f"{field} must be a finite, non-negative number of seconds, got {value!r}")
    return t


def _entry(uid: str, video_uid: str | None, duration: float | None, video: dict) -> dict:
    raw = video.get("scenarios") or []
    scenarios = [str(s) for s in (raw if isinstance(raw, list) else [raw])]
    return {"uid": uid, "video_uid": video_uid, "duration": duration, "scenarios": scenarios,
            "task": "; ".join(scenarios) or NO_SCENARIO_TASK}


def select_uids(entries: list[dict], uids: list[str], path: Path) -> list[dict]:
    """Entries whose uid (or video uid) is in `uids`, in the metadata's order; an unknown uid is an error."""
    wanted = set(uids)
    known = {e["uid"] for e in entries} | {e["video_uid"] for e in entries}
    unknown = [u for u in uids if u not in known]
    if unknown:
        raise SourceError(path, f"uid(s) not found: {unknown[:10]}" + (f" and {len(unknown) - 10} more" if len(unknown) > 10 else ""))
    return [e for e in entries if e["uid"] in wanted or e["video_uid"] in wanted]


def select_scenarios(entries: list[dict], scenarios: list[str], path: Path) -> list[dict]:
    """Entries whose video has one of `scenarios` (case-insensitive); a scenario no video has is an error."""
    wanted = {s.strip().lower() for s in scenarios}
    present = {s.lower() for e in entries for s in e["scenarios"]}
    unknown = [s for s in scenarios if s.strip().lower() not in present]
    if unknown:
        names = sorted({s for e in entries for s in e["scenarios"]})
        raise SourceError(path, f"scenario(s) {unknown} not in any selected video; there: {names[:40]}")
    return [e for e in entries if wanted & {s.lower() for s in e["scenarios"]}]


def cap_hours(entries: list[dict], max_hours: float) -> list[dict]:
    """The first entries whose durations add up to at most `max_hours` (unknown durations count as 0)."""
    out, total = [], 0.0
    for e in entries:
        d = e["duration"] or 0.0
        if total + d > max_hours * 3600:
            break
        out.append(e)
        total += d
    return out
