"""The value curve of a video file: V(s_t, g) along the video, g its last frame by default.

The frames are sampled and preprocessed exactly as the video converters store them
(`viva_lerobot.converters.video_common`: the frames on screen at t = 0, 1/fps, ...; short side resized to
`resize_short`, center crop `crop`, resize to `size`), so a value trained on a converted
dataset sees the same images here. The frame size comes from the model (its `obs_shape`); the
rate, the short side and the crop default to the converters' defaults (5 fps, 256, 224) and
can be set to what the training dataset used (its `meta/viva.json`, `extra.video`).

    from viva_lerobot.value_curve import video_value_curve
    curve = video_value_curve(model, "demo.mp4")         # goal: the last frame
    curve["spearman_time"]                               # rank correlation of V(s_t, g) with t

The curve dict is `viva_lerobot.diagnostics.episode_curves`'s (goals at the start, middle and
end of the video, their rank correlations, `spearman_time` for the end goal) plus what was
decoded: the file, fps, preprocessing, frame count and the goal's frame index.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from viva_lerobot.errors import SourceError, VivaError

DEFAULT_RESIZE_SHORT = 256  # the converters' defaults (viva_lerobot.converters.video_common.VideoSourceFields)
DEFAULT_CROP = 224


@dataclass(frozen=True)
class VideoPreprocessing:
    """How frames are sampled and preprocessed; 0 turns a step off (as `--source.*` of the converters)."""

    fps: float
    resize_short: int
    crop: int
    size: int

    @classmethod
    def from_dataset_meta(cls, viva_meta: dict) -> VideoPreprocessing:
        """The preprocessing a converted video dataset recorded (its `meta/viva.json`)."""
        v = (viva_meta.get("extra") or {}).get("video")
        if not v:
            raise VivaError("dataset metadata has no extra.video section (not written by a video converter)")
        return cls(fps=v["sampling_fps"], resize_short=v["resize_short"], crop=v["center_crop"], size=v["size"])


def model_frame_size(model) -> int:
    """The square frame side an image value reads, from its config's obs_shape ((H, W, 3) or (3, H, W))."""
    cfg = model.config
    shape = list(cfg.obs_shape or [])
    if not getattr(model, "is_image", False) or len(shape) != 3:
        raise VivaError(f"value curves of videos need an image value; this model reads {cfg.obs_key!r} {shape}")
    h, w = (shape[1], shape[2]) if shape[0] == 3 and shape[-1] != 3 else (shape[0], shape[1])
    if h != w:
        raise VivaError(f"the model reads {h}x{w} frames; the video preprocessing gives square frames")
    return int(h)


def resolve_preprocessing(model=None, fps: float | None = None, resize_short: int | None = None,
                          crop: int | None = None, size: int | None = None) -> VideoPreprocessing:
    """Fill unset options: size from the model, the rest from the converters' defaults."""
    from viva_lerobot.converters.video_common import DEFAULT_FPS

    model_size = model_frame_size(model) if model is not None else None
    if size is None:
        if model_size is None:
            raise VivaError("set size (the frame side) or pass the model whose obs_shape decides it")
        size = model_size
    p = VideoPreprocessing(
        fps=DEFAULT_FPS if fps is None else fps,
        resize_short=DEFAULT_RESIZE_SHORT if resize_short is None else resize_short,
        crop=DEFAULT_CROP if crop is None else crop,
        size=size,
    )
    out_side = p.size or p.crop
    if model_size is not None and out_side != model_size:
        raise VivaError(f"the preprocessing gives {out_side}x{out_side} frames but the model reads "
                        f"{model_size}x{model_size}")
    if p.fps <= 0 or min(p.resize_short, p.crop, p.size) < 0 or not (p.crop or p.size):
        raise VivaError(f"invalid video preprocessing {asdict(p)} (fps > 0; sizes >= 0; crop or size set)")
    return p


def video_frames(path: str | Path, prep: VideoPreprocessing) -> np.ndarray:
    """(T, H, W, 3) uint8: the frames the converters would store for this file (one episode, no split)."""
    import av

    from viva_lerobot.converters.video_common import FrameError, preprocess, sampled_frames

    path = Path(path)
    if not path.is_file():
        raise SourceError(path, "video file not found")
    try:
        frames = [preprocess(rgb, prep.resize_short, prep.crop, prep.size)
                  for _, rgb in sampled_frames(path, prep.fps)]
    except (av.FFmpegError, OSError, EOFError, FrameError) as e:
        raise SourceError(path, f"cannot decode: {type(e).__name__}: {str(e).strip().splitlines()[0][:300]}") from e
    if len(frames) < 2:
        raise SourceError(path, f"only {len(frames)} frame(s) at {prep.fps} fps: a value curve needs at least 2")
    return np.stack(frames)


def video_value_curve(model, path: str | Path, *, fps: float | None = None, resize_short: int | None = None,
                      crop: int | None = None, size: int | None = None, goal_index: int | None = None,
                      batch_size: int = 256, return_frames: bool = False) -> dict:
    """V(s_t, g) along a video for goals at its start, middle and end (`episode_curves`).

    `goal_index` (a sampled-frame index, negative from the end) cuts the video there, so the
    "end" curve and `spearman_time` are toward that frame; default: the last frame.
    `return_frames`: also return the (T, H, W, 3) uint8 frames the value read, as "frames".
    """
    from viva_lerobot.diagnostics import episode_curves

    prep = resolve_preprocessing(model, fps, resize_short, crop, size)
    obs = video_frames(path, prep)
    n = len(obs)
    if goal_index is not None:
        k = goal_index + n if goal_index < 0 else goal_index
        if not 1 <= k < n:
            raise VivaError(f"goal_index {goal_index} is outside the {n} sampled frames of {path} (or is frame 0)")
        obs = obs[:k + 1]

    def value_fn(s, g):
        return model.value(s, g, batch_size=batch_size).float().cpu().numpy()

    curve = episode_curves(value_fn, obs)
    curve.update({"video": str(path), "preprocessing": asdict(prep), "num_sampled_frames": n,
                  "goal_frame": len(obs) - 1})
    if return_frames:
        curve["frames"] = obs
    return curve
