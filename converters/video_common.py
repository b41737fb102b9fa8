"""What every video source shares: frame sampling, the method's preprocessing, episodes, shards.

A source (Ego4D, a folder of videos) only lists its clips, each with a file, a task and a
duration if it knows one. From there every source works the same way:

- Sampling: the frames on screen at t = 0, 1/fps, 2/fps, ... (t from the clip's first frame)
  until the clip ends, so a clip of D seconds gives ceil(D * fps) frames. The dataset's fps
  is that rate.
- Preprocessing, as the method does by default: short side resized to `resize_short` (256),
  center crop of `crop` x `crop` (224), resized to `size` x `size` (128). Each step can be
  turned off with 0. Shrinking uses area interpolation, enlarging bilinear.
- Episodes: a clip becomes consecutive episodes of at most `max_episode_frames` frames; when
  a clip is longer than that, every episode is full length except the last two, which share
  the rest evenly (so no episode is a stub). Each episode's last frame has `next.done`.
- Unreadable clips are skipped and listed with their reason (in the log, the card and
  `meta/viva.json`); with `strict` the first one stops the conversion with its name. A clip
  that fails part-way keeps the episodes already written and is listed as cut short.
- Scale: clips are grouped in order into shards of about `shard_frames` sampled frames; the
  one dataset writer writes shards in worker processes and aggregates them (see
  `viva_lerobot.data.episodes.ShardedEpisodes`), so an interrupted conversion resumes.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from viva_lerobot import __version__
from viva_lerobot import features as F
from viva_lerobot.converters.base import Conversion
from viva_lerobot.data.episodes import Episode, Provenance, Shard, ShardedEpisodes, shard_name
from viva_lerobot.distributed import available_cores, thread_share
from viva_lerobot.errors import SourceError, VivaError

log = logging.getLogger(__name__)

VIDEO_EXTENSIONS = (".mp4", ".webm", ".avi", ".mov")
# 5 frames per second: 0.2 s between steps. At 30 fps consecutive frames barely differ; at
# 5 fps a 3,000-hour corpus is 54 M frames (about 2.6 TB of 128x128 RGB decoded, far less as AV1).
DEFAULT_FPS = 5
# Two sample times closer than this (seconds) count as the same instant.
_TIME_EPS = 1e-6
# A clip that decodes more than this many frames fewer than its container announces is truncated
# (a cut download still opens and decodes its first part); containers round their counts by a frame or so.
TRUNCATION_TOLERANCE = 2


@dataclass
class VideoSourceFields:
    """The options every video source shares (`--source.fps=5 --source.size=128` and friends)."""

    fps: int = DEFAULT_FPS  # frames sampled per second of video; the dataset's fps
    resize_short: int | None = 256  # resize so the short side is this (0: keep the size)
    crop: int | None = 224  # then center crop a square of this side (0: no crop)
    size: int | None = 128  # then resize to size x size (0: keep); the stored frame size
    max_episode_frames: int = 500  # longer clips are split into episodes of at most this many frames
    min_clip_frames: int = 2  # clips with fewer sampled frames are skipped (a value needs a next frame)
    strict: bool = False  # stop at the first clip that would be skipped (undecodable or too short)
    num_workers: int | None = None  # worker processes; default: the cores this process may use
    shard_frames: int = 5000  # about this many sampled frames per shard (the unit a rerun reuses)
    max_shards_per_run: int | None = None  # write at most this many new shards, then stop (rerun to go on)

    def video_settings(self) -> VideoSettings:
        for name in ("resize_short", "crop", "size"):
            v = getattr(self, name)
            if v is not None and v < 0:
                raise VivaError(f"--source.{name} must be positive (or 0 to skip that step), got {v}")
        if self.fps <= 0:
            raise VivaError(f"--source.fps must be positive, got {self.fps}")
        if self.max_episode_frames < 1 or self.min_clip_frames < 1:
            raise VivaError(f"--source.max_episode_frames ({self.max_episode_frames}) and "
                            f"--source.min_clip_frames ({self.min_clip_frames}) must be at least 1")
        if self.shard_frames < 1:
            raise VivaError(f"--source.shard_frames must be at least 1, got {self.shard_frames}")
        if not (self.crop or self.size):
            raise VivaError("set --source.crop or --source.size: the stored frames need one shape for every clip")
        workers = self.workers()
        return VideoSettings(
            fps=self.fps, resize_short=self.resize_short or 0, crop=self.crop or 0, size=self.size or 0,
            max_episode_frames=self.max_episode_frames, min_clip_frames=self.min_clip_frames, strict=self.strict,
            decode_threads=0 if workers == 1 else thread_share(workers),
        )

    def workers(self) -> int:
        if self.num_workers is not None and self.num_workers < 0:
            raise VivaError(f"--source.num_workers must be 1 or more (0: all cores), got {self.num_workers}")
        return self.num_workers or available_cores()


@dataclass(frozen=True)
class VideoSettings:
    """What a worker needs to turn clips into episodes (picklable)."""

    fps: int
    resize_short: int  # 0: step off
    crop: int
    size: int
    max_episode_frames: int
    min_clip_frames: int
    strict: bool = False
    decode_threads: int = 0  # 0: the decoder chooses

    @property
    def frame_shape(self) -> tuple[int, int]:
        side = self.size or self.crop
        return side, side

    def identity(self) -> dict:
        """What decides the frames (so not `strict` nor the thread count)."""
        d = asdict(self)
        d.pop("strict")
        d.pop("decode_threads")
        return d


@dataclass(frozen=True)
class Clip:
    """One video file to convert."""

    path: str
    task: str
    duration: float | None = None  # seconds, from the source's metadata or the container (for planning)
    uid: str = ""


class FrameError(ValueError):
    """A decoded frame that the preprocessing cannot use."""


def preprocess(rgb: np.ndarray, resize_short: int = 256, crop: int = 224, size: int = 128) -> np.ndarray:
    """The method's preprocessing of one (H, W, 3) uint8 frame; 0 turns a step off."""
    import cv2

    x = rgb
    if resize_short:
        h, w = x.shape[:2]
        scale = resize_short / min(h, w)
        x = _resize(cv2, x, max(resize_short, round(w * scale)), max(resize_short, round(h * scale)))
    if crop:
        h, w = x.shape[:2]
        if h < crop or w < crop:
            raise FrameError(f"frame {w}x{h} is smaller than the {crop}x{crop} crop (set --source.resize_short)")
        top, left = (h - crop) // 2, (w - crop) // 2
        x = x[top:top + crop, left:left + crop]
    if size:
        x = _resize(cv2, x, size, size)
    return np.ascontiguousarray(x)


def _resize(cv2, x: np.ndarray, w: int, h: int) -> np.ndarray:
    if (x.shape[1], x.shape[0]) == (w, h):
        return x
    shrink = w * h < x.shape[0] * x.shape[1]
    return cv2.resize(x, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def expected_frames(duration: float, fps: float) -> int:
    """Frames that sampling a clip of `duration` seconds at `fps` gives: t = k / fps for t < duration."""
    return max(0, math.ceil(duration * fps - _TIME_EPS * fps))


def episode_lengths(n: int, max_len: int) -> list[int]:
    """How a clip of `n` sampled frames is split: full episodes, then the rest shared by the last two."""
    lengths = []
    while n > 2 * max_len:
        lengths.append(max_len)
        n -= max_len
    if n > max_len:
        lengths += [(n + 1) // 2, n // 2]
    elif n > 0:
        lengths.append(n)
    return lengths


def sampled_frames(path: str | Path, fps: float, counts: dict | None = None,
                   threads: int = 0) -> Iterator[tuple[float, np.ndarray]]:
    """(t, RGB uint8 frame) for the frame on screen at t = 0, 1/fps, ... until the video ends.

    Decodes every frame (the codec needs them) but converts to RGB only the sampled ones.
    Raises av's errors (FFmpegError, OSError) or SourceError for a file it cannot decode;
    `counts["source_frames_decoded"]` grows by each decoded frame.
    """
    import av

    counts = {} if counts is None else counts
    counts.setdefault("source_frames_decoded", 0)
    try:
        size = os.path.getsize(path)
    except FileNotFoundError:
        raise SourceError(path, "file not found") from None
    if size == 0:
        raise SourceError(path, "empty file (0 bytes)")
    with av.open(str(path)) as container:
        if not container.streams.video:
            raise SourceError(path, "no video stream")
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        stream.codec_context.thread_count = threads
        rate = float(stream.average_rate or stream.guessed_rate or 0)
        k = 0
        prev = prev_rgb = None
        prev_t = t_first = 0.0
        for n, frame in enumerate(container.decode(stream)):
            t = frame.time if frame.time is not None else (n / rate if rate else None)
            if t is None:
                raise SourceError(path, "frames carry no timestamps and the stream states no frame rate")
            counts["source_frames_decoded"] += 1
            if prev is None:
                t_first = t
            t -= t_first
            # Sample times before this frame's start belong to the previous frame.
            while prev is not None and k / fps < t - _TIME_EPS:
                if prev_rgb is None:
                    prev_rgb = prev.to_ndarray(format="rgb24")
                yield k / fps, prev_rgb
                k += 1
            prev, prev_rgb, prev_t = frame, None, t
        if prev is None:
            raise SourceError(path, "no frames could be decoded")
        announced = announced_frames(stream)
        if announced and n + 1 < announced - TRUNCATION_TOLERANCE:
            raise SourceError(path, f"truncated: decoded {n + 1} of the {announced} frames its container "
                                    "announces (a cut or damaged file)")
        if prev.duration:
            last = float(prev.duration * prev.time_base)
        else:
            last = 1.0 / rate if rate else 0.0
        end = prev_t + last
        while k / fps < end - _TIME_EPS:
            if prev_rgb is None:
                prev_rgb = prev.to_ndarray(format="rgb24")
            yield k / fps, prev_rgb
            k += 1


def announced_frames(stream) -> int:
    """The frame count a video stream's container states (its own count, else duration x rate; 0: unknown)."""
    if stream.frames:
        return int(stream.frames)
    rate = float(stream.average_rate or stream.guessed_rate or 0)
    if stream.duration and stream.time_base and rate:
        return int(round(float(stream.duration * stream.time_base) * rate))
    return 0


def _decode_errors() -> tuple[type[BaseException], ...]:
    import av

    return (av.FFmpegError, OSError, EOFError, SourceError, FrameError)


def clip_episodes(clip: Clip, s: VideoSettings, prov: Provenance) -> Iterator[Episode]:
    """The episodes of one clip; an unreadable clip is recorded in `prov` (or raises, if strict)."""
    counts = prov.extra.setdefault("counts", {})
    max_len = s.max_episode_frames
    buf: list[np.ndarray] = []
    kept = 0  # frames already handed over in earlier episodes of this clip
    try:
        for _, rgb in sampled_frames(clip.path, s.fps, counts, s.decode_threads):
            buf.append(preprocess(rgb, s.resize_short, s.crop, s.size))
            if len(buf) > 2 * max_len:  # the rest of the clip is longer than two episodes
                yield _episode(clip, buf[:max_len], kept, s.fps)
                kept += max_len
                del buf[:max_len]
    except _decode_errors() as e:
        reason = e.problem if isinstance(e, SourceError) else f"cannot decode: {type(e).__name__}: {_first_line(e)}"
        if s.strict:
            raise SourceError(clip.path, reason) from e
        if kept:
            reason += f" (after {kept} sampled frames, which are kept)"
            counts["sampled_frames"] = counts.get("sampled_frames", 0) + kept
        _skip(prov, clip, reason, "clips cut short by a decoding error" if kept else "clips that could not be decoded")
        return
    if kept + len(buf) < s.min_clip_frames:
        reason = f"too short: {len(buf)} frame(s) at {s.fps} fps, fewer than min_clip_frames={s.min_clip_frames}"
        if s.strict:
            raise SourceError(clip.path, reason)
        _skip(prov, clip, reason, "clips shorter than min_clip_frames")
        return
    start = 0
    for n in episode_lengths(len(buf), max_len):
        yield _episode(clip, buf[start:start + n], kept + start, s.fps)
        start += n
    counts["clips_converted"] = counts.get("clips_converted", 0) + 1
    counts["sampled_frames"] = counts.get("sampled_frames", 0) + kept + len(buf)


def _episode(clip: Clip, frames: list[np.ndarray], first: int, fps: int) -> Episode:
    images = np.stack(frames)
    done = np.zeros((len(images), 1), dtype=bool)
    done[-1] = True
    where = f"{clip.path} [{first / fps:.2f}-{(first + len(images) - 1) / fps:.2f} s]"
    return Episode(frames={F.OBS_IMAGE: images, F.DONE: done}, task=clip.task, source=where)


def _skip(prov: Provenance, clip: Clip, reason: str, why: str) -> None:
    log.warning("skipped %s: %s", clip.path, reason)
    prov.skipped.append({"file": clip.path, "reason": reason})
    prov.dropped[why] = prov.dropped.get(why, 0) + 1


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0][:300] if text else "(no message)"


@dataclass
class ClipShard:
    """`Shard.read` for video: the episodes of a few clips, decoded in a worker process."""

    clips: list[Clip]
    settings: VideoSettings

    def __call__(self, prov: Provenance) -> Iterator[Episode]:
        for clip in self.clips:
            yield from clip_episodes(clip, self.settings, prov)


def plan_shards(clips: list[Clip], s: VideoSettings, shard_frames: int) -> list[Shard]:
    """Consecutive groups of clips with about `shard_frames` sampled frames each (a longer clip is a shard alone).

    A shard's name hashes its clips (path, size, modification time, task), the settings and
    the package version, so a rerun reuses exactly the shards whose inputs did not change.
    """
    groups: list[list[Clip]] = []
    frames = 0
    for clip in clips:
        est = expected_frames(clip.duration, s.fps) if clip.duration else 0
        if not groups or (frames + est > shard_frames and frames > 0):
            groups.append([])
            frames = 0
        groups[-1].append(clip)
        frames += est
    shards = []
    for i, group in enumerate(groups):
        identity = {"version": __version__, "settings": s.identity(),
                    "clips": [[c.path, *_file_stamp(c.path), c.task] for c in group]}
        shards.append(Shard(name=shard_name(i, identity), read=ClipShard(group, s)))
    return shards


def _file_stamp(path: str) -> tuple[int, int]:
    try:
        st = os.stat(path)
        return st.st_size, st.st_mtime_ns
    except OSError:
        return -1, -1


def probe_duration(path: str | Path) -> float | None:
    """The video's duration in seconds from its container, without decoding (None if unknown or unreadable)."""
    import av

    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                return None
            s = c.streams.video[0]
            if s.duration and s.time_base:
                return float(s.duration * s.time_base)
            return c.duration / 1e6 if c.duration else None
    except (av.FFmpegError, OSError):
        return None


def video_features(s: VideoSettings) -> dict[str, dict]:
    """The schema of every video dataset: frames stored as video, done flags, no action."""
    h, w = s.frame_shape
    return {F.OBS_IMAGE: F.image_feature(h, w, video=True), F.DONE: F.scalar_feature("bool")}


def video_conversion(converter: str, clips: list[Clip], fields: VideoSourceFields, extra: dict,
                     dropped: dict[str, int] | None = None) -> Conversion:
    """The `Conversion` of a list of clips: sharded, written by worker processes, then aggregated.
    `dropped`: what the source left out before conversion (reason -> count), for the card and the log."""
    s = fields.video_settings()
    if not clips:
        raise VivaError(f"{converter}: no clips to convert")
    known = [c.duration for c in clips if c.duration]
    prov = Provenance(converter=converter, source_files=[c.path for c in clips], dropped=dict(dropped or {}))
    prov.extra.update(extra)
    prov.extra["video"] = {
        "sampling_fps": s.fps, "resize_short": s.resize_short, "center_crop": s.crop, "size": s.size,
        "max_episode_frames": s.max_episode_frames, "min_clip_frames": s.min_clip_frames,
        "clips": len(clips), "hours_listed": round(sum(known) / 3600, 4),
    }
    shards = plan_shards(clips, s, fields.shard_frames)
    log.info("%s: %d clips (%.2f h) in %d shard(s), %d worker(s)", converter, len(clips), sum(known) / 3600,
             len(shards), fields.workers())
    return Conversion(
        episodes=ShardedEpisodes(shards, num_workers=fields.workers(), max_shards_per_run=fields.max_shards_per_run),
        features=video_features(s),
        fps=s.fps,
        provenance=prov,
    )
