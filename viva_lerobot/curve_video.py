"""An mp4 of frames with the value curve drawn beside them (`viva-eval-value --video`).

`write_value_video` draws it; the curve itself is value_curve.py's (`video_value_curve`).

Each output frame shows the frame the value read at step t (left) and the curve V(s_t, g) over
the whole clip with a marker at t (right). Drawn with matplotlib (the figure is drawn once, then
only the image, the marker and the label are redrawn: blitting), encoded with PyAV (H.264 when the PyAV build
has it, else MPEG-4 Part 2), written to a temporary file and moved into place.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from viva_lerobot.errors import VivaError

FIG_SIZE = (8.0, 3.6)  # inches
DPI = 100  # -> 800 x 360 pixels, even sides as yuv420p needs
CODECS = ("libx264", "h264", "libopenh264", "mpeg4")


def pick_codec() -> str:
    import av

    available = av.codecs_available
    for name in CODECS:
        if name in available:
            try:
                av.codec.Codec(name, "w")
                return name
            except Exception:  # noqa: BLE001, S112  (listed, but this build has no encoder for it)
                continue
    raise VivaError(f"PyAV has none of the encoders {CODECS}")


def render_frames(frames: np.ndarray, values: np.ndarray, title: str = "", goal_index: int | None = None):
    """Yields (H, W, 3) uint8 images: frame t beside the curve with a marker at t."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.asarray(values, np.float64)
    fig, (ax_im, ax_v) = plt.subplots(1, 2, figsize=FIG_SIZE, dpi=DPI, gridspec_kw={"width_ratios": [1, 1.6]})
    try:
        image = ax_im.imshow(frames[0], interpolation="nearest")
        ax_im.set_axis_off()
        ax_v.plot(np.arange(len(values)), values, color="tab:blue", lw=1.5)
        if goal_index is not None:
            ax_v.axvline(goal_index, color="tab:green", lw=1, ls="--", label=f"goal (t={goal_index})")
            ax_v.legend(loc="lower right", fontsize=8)
        (marker,) = ax_v.plot([0], [values[0]], "o", color="tab:red", ms=7, animated=True)
        cursor = ax_v.axvline(0, color="tab:red", lw=0.8, animated=True)
        image.set_animated(True)
        ax_v.set_xlabel("t (sampled frame)")
        ax_v.set_ylabel("V(s_t, g)")
        ax_v.set_xlim(-0.5, len(values) - 0.5)
        label = ax_im.set_title(" ", fontsize=9)
        label.set_animated(True)
        if title:
            fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        # Blitting: the static figure is drawn once; each frame redraws only the moving artists.
        canvas = fig.canvas
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        for t in range(len(frames)):
            canvas.restore_region(background)
            image.set_data(frames[t])
            marker.set_data([t], [values[t]])
            cursor.set_xdata([t, t])
            label.set_text(f"t = {t}   V = {values[t]:.2f}")
            for artist, ax in ((image, ax_im), (label, ax_im), (cursor, ax_v), (marker, ax_v)):
                ax.draw_artist(artist)
            yield np.asarray(canvas.buffer_rgba())[..., :3].copy()
    finally:
        plt.close(fig)


def write_value_video(path: str | Path, frames: np.ndarray, values: np.ndarray, fps: float, title: str = "",
                      goal_index: int | None = None) -> dict:
    """Write the mp4; returns {"path", "frames", "width", "height", "fps", "codec"}."""
    from fractions import Fraction

    import av

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise VivaError(f"value video: frames must be uint8 (T, H, W, 3), got {frames.dtype} {frames.shape}")
    if len(frames) != len(values) or len(frames) == 0:
        raise VivaError(f"value video: {len(frames)} frames for {len(values)} values")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    codec = pick_codec()
    rate = Fraction(fps).limit_denominator(1000)
    size = None
    try:
        with av.open(str(tmp), "w") as container:
            stream = container.add_stream(codec, rate=rate)
            stream.pix_fmt = "yuv420p"
            if codec == "libx264":  # plots compress well; the default preset spends 3x the time for nothing visible
                stream.options = {"preset": "veryfast", "crf": "20"}
            for rgb in render_frames(frames, values, title, goal_index):
                if size is None:
                    size = (rgb.shape[1] - rgb.shape[1] % 2, rgb.shape[0] - rgb.shape[0] % 2)
                    stream.width, stream.height = size
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb[:size[1], :size[0]]), format="rgb24")
                for packet in stream.encode(frame):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return {"path": str(path), "frames": len(frames), "width": size[0], "height": size[1], "fps": float(fps),
            "codec": codec}
