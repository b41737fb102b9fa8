"""Fast random access over one or more local LeRobot datasets, for training.

`EpisodeIndex` concatenates the datasets' frames into one index space. Episode starts and
ends come from each dataset's metadata (`dataset_from_index` / `dataset_to_index`). Numeric
columns are loaded once into numpy arrays. Video (and image) frames are decoded once, with
lerobot's own decoder, into a uint8 memory-mapped frame cache under
`<cache_dir>/frames/<fingerprint>/`; the fingerprint covers the dataset's metadata and video
files, so later runs reuse the cache and a changed dataset gets a new one.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from viva_lerobot import features as F
from viva_lerobot.data.card import read_viva_meta
from viva_lerobot.errors import VivaError

log = logging.getLogger(__name__)


def default_cache_dir() -> Path:
    return Path(os.environ.get("VIVA_CACHE", Path.home() / ".cache" / "viva-lerobot"))


def dataset_fingerprint(root: Path) -> str:
    """A hash of what decides a dataset's frames: its metadata files and its video files' sizes and times."""
    h = hashlib.sha256()
    meta = root / "meta"
    for p in sorted([meta / "info.json", *sorted((meta / "episodes").rglob("*.parquet"))]):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    for p in sorted((root / "videos").rglob("*.mp4")) if (root / "videos").exists() else []:
        st = p.stat()
        h.update(f"{p.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:20]


@dataclass
class _Part:
    root: Path
    repo_id: str
    offset: int  # global index of this dataset's first frame (in this index's space)
    num_frames: int  # frames of this dataset in the index (its share's, with `share`)
    fingerprint: str
    episodes: np.ndarray | None = None  # with a share: the dataset's episodes in it (None: all)
    share: tuple[int, int] | None = None  # (rank, world)

    @property
    def cache_suffix(self) -> str:
        return "" if self.share is None else f".share{self.share[0]}of{self.share[1]}"


def _numeric_column(hf, key: str) -> np.ndarray:
    """A whole numeric column as one numpy array, read from the arrow table in one go.

    `np.asarray(hf.with_format("numpy")[key])` builds the array row by row (about 20 s for 50k
    frames of a 4-vector here); the arrow path takes milliseconds. Fixed-size lists become
    (N, length); anything else falls back to the datasets library's numpy formatting."""
    import pyarrow as pa

    col = hf.with_format("arrow")[key]
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    if pa.types.is_fixed_size_list(col.type) and col.null_count == 0:
        width = col.type.list_size
        flat = col.flatten()
        if not pa.types.is_nested(flat.type) and flat.null_count == 0:
            return flat.to_numpy(zero_copy_only=False).reshape(len(col), width)
    elif not pa.types.is_nested(col.type) and col.null_count == 0:
        return col.to_numpy(zero_copy_only=False)
    return np.asarray(hf.with_format("numpy")[key])


_INDEXABLE = ("video", "image", "bool")  # besides numeric dtypes (float*, int*, uint*)


def _indexable(spec: dict) -> bool:
    """Features the index can hold: numbers (arrays), booleans and images; not strings."""
    if spec["dtype"] in _INDEXABLE:
        return True
    try:
        return np.dtype(spec["dtype"]).kind in "fiub"
    except TypeError:  # "string" and other non-numpy dtypes
        return False


def _shared_features(opened: list, keys: list[str] | None) -> dict[str, dict]:
    """The features to index: `keys` (each must be in every dataset, with one shape), or by default
    every numeric or image feature that all the datasets have with the same shape; the others are
    left out (a dataset without actions mixed with one that has them, a camera only one has)."""
    first_root, first = opened[0][0], opened[0][4]
    if keys is not None:
        for root, _, _, _, feats in opened:
            missing = [k for k in keys if k not in feats]
            if missing:
                raise VivaError(f"{root}: dataset has no feature(s) {missing} (it has {sorted(feats)})")
            for k in keys:
                if tuple(feats[k]["shape"]) != tuple(first[k]["shape"]):
                    raise VivaError(f"{root}: feature {k!r} has shape {tuple(feats[k]['shape'])}, "
                                    f"but {tuple(first[k]['shape'])} in {first_root}")
            bad = [k for k in keys if not _indexable(feats[k])]
            if bad:
                raise VivaError(f"{root}: feature(s) {bad} are not numbers or images (dtype "
                                f"{[feats[k]['dtype'] for k in bad]})")
        return {k: first[k] for k in keys}
    shared = {}
    for k, spec in first.items():
        if not _indexable(spec):
            continue
        others = [feats.get(k) for _, _, _, _, feats in opened[1:]]
        if all(o is not None and tuple(o["shape"]) == tuple(spec["shape"]) and
               (o["dtype"] in ("video", "image")) == (spec["dtype"] in ("video", "image")) for o in others):
            shared[k] = spec
    left_out = sorted({k for *_, feats in opened for k in feats} - set(shared))
    if left_out:
        log.info("indexing %s; left out (not in every dataset with one shape, or not numbers/images): %s",
                 sorted(shared), left_out)
    return shared


class EpisodeIndex:
    """Frames of several datasets in one index space `[0, num_frames)`.

    Attributes: `dones` (N,) bool, True at every episode's last frame; `episode_index` (N,)
    global episode id; `ep_start` / `ep_end` (E,) global start and end (exclusive);
    `dataset_of_frame` (N,); `keys`, `image_keys`; `metas` (meta/viva.json of each dataset).

    `share=(rank, world)` keeps only every world-th episode (episodes numbered across the datasets in
    order, those with number % world == rank): one training process of `world` then holds, caches and
    samples only its part of the data, and the frame cache decodes only those episodes.
    """

    def __init__(self, roots, repo_ids: list[str] | None = None, cache_dir: str | Path | None = None,
                 keys: list[str] | None = None, progress: bool = True, share: tuple[int, int] | None = None):
        from viva_lerobot.data.local import open_local_dataset

        roots = [Path(r).expanduser().resolve() for r in ([roots] if isinstance(roots, (str, Path)) else roots)]
        if not roots:
            raise VivaError("EpisodeIndex needs at least one dataset root")
        self.cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.progress = progress
        self.parts: list[_Part] = []
        self.metas: list[dict] = []
        self._numeric: dict[str, list[np.ndarray]] = {}
        self._image_sources: dict[str, list] = {}
        self.features: dict[str, dict] = {}
        starts, ends, ds_of_ep = [], [], []
        offset = 0
        opened = []
        for d, root in enumerate(roots):
            viva = read_viva_meta(root) if (root / "meta").is_dir() else {}
            repo_id = (repo_ids[d] if repo_ids else None) or viva.get("repo_id") or f"local/{root.name}"
            ds = open_local_dataset(root, repo_id)  # never falls back to the hub
            try:  # cameras as (H, W, 3) whichever order the dataset stores the shape in
                feats = {k: F.as_frames_feature(v) for k, v in ds.meta.features.items() if k not in F.LEROBOT_INDEX_KEYS}
            except ValueError as e:
                raise VivaError(f"{root}: {e}") from None
            opened.append((root, viva, repo_id, ds, feats))
        from viva_lerobot import cameras

        # several cameras as one key (viva_lerobot/cameras.py): load each camera; the joined key reads them side by side
        composite = [k for k in (keys or []) if cameras.is_composite(k)]
        loaded = None if keys is None else list(dict.fromkeys(c for k in keys for c in cameras.split(k)))
        self.features = _shared_features(opened, loaded)
        self._composite = {}
        for k in composite:
            shapes = [list(self.features[c]["shape"]) for c in cameras.split(k)]
            self._composite[k] = shapes
        if share is not None:
            rank, world = int(share[0]), int(share[1])
            if not 0 <= rank < world:
                raise VivaError(f"episode share {share}: the rank must be in [0, world)")
            share = (rank, world)
        self.share = share
        first_episode = 0  # episodes are numbered across the datasets, in order, for the share
        for d, (root, viva, repo_id, ds, feats) in enumerate(opened):
            eps = ds.meta.episodes
            s = np.asarray(eps["dataset_from_index"], dtype=np.int64)
            e = np.asarray(eps["dataset_to_index"], dtype=np.int64)
            n = int(ds.meta.total_frames)
            order = np.argsort(s)
            s, e = s[order], e[order]
            if len(s) == 0 or s[0] != 0 or e[-1] != n or np.any(s[1:] != e[:-1]) or np.any(e <= s):
                raise VivaError(f"{root}: episode boundaries in meta/episodes do not tile the {n} frames")
            kept_eps, rows = None, None
            if share is not None:
                kept_eps = np.flatnonzero((np.arange(len(s)) + first_episode) % share[1] == share[0])
                first_episode += len(s)
                s_local, e_local = s[kept_eps], e[kept_eps]
                rows = np.concatenate([np.arange(a, b) for a, b in zip(s_local, e_local)]) if len(kept_eps) \
                    else np.zeros(0, np.int64)
                lengths = e_local - s_local
                s = np.cumsum(lengths) - lengths
                e = s + lengths
                n = int(lengths.sum())
            starts.append(s + offset)
            ends.append(e + offset)
            ds_of_ep.append(np.full(len(s), d))
            part = _Part(root, repo_id, offset, n, dataset_fingerprint(root), kept_eps, share)
            self.parts.append(part)
            self.metas.append(viva)
            for k in self.features:
                if self.features[k]["dtype"] in ("video", "image"):
                    self._image_sources.setdefault(k, []).append((ds, part))
                else:
                    col = _numeric_column(ds.hf_dataset, k)
                    if col.ndim == 1:
                        col = col[:, None]
                    self._numeric.setdefault(k, []).append(col if rows is None else col[rows])
            offset += n
        self.num_frames = offset
        if share is not None and offset == 0:
            raise VivaError(f"episode share {share}: no episode of {', '.join(str(r) for r in roots)} falls in it "
                            f"(fewer episodes than processes)")
        self.ep_start = np.concatenate(starts)
        self.ep_end = np.concatenate(ends)
        self.ep_dataset = np.concatenate(ds_of_ep)
        lengths = self.ep_end - self.ep_start
        self.episode_index = np.repeat(np.arange(len(lengths)), lengths)
        self.dataset_of_frame = self.ep_dataset[self.episode_index]
        self.dones = np.zeros(self.num_frames, dtype=bool)
        self.dones[self.ep_end - 1] = True
        self.arrays: dict[str, np.ndarray] = {}
        for k, cols in self._numeric.items():
            arr = np.concatenate(cols)
            self.arrays[k] = arr.astype(np.float32) if arr.dtype != np.bool_ else arr
        self._frames: dict[str, np.ndarray] = {}

    # --- public surface ---
    @property
    def keys(self) -> list[str]:
        return list(self.features) + list(self._composite)

    @property
    def image_keys(self) -> list[str]:
        return [k for k, f in self.features.items() if f["dtype"] in ("video", "image")]

    def shape_of(self, key: str) -> tuple[int, ...]:
        """A key's per-frame shape (several cameras: their side-by-side frame's)."""
        if key in self._composite:
            from viva_lerobot import cameras

            return tuple(cameras.layout(self._composite[key])[0])
        return tuple(self.features[key]["shape"])

    @property
    def num_episodes(self) -> int:
        return len(self.ep_start)

    def get(self, key: str, idx) -> np.ndarray:
        """Rows `idx` of `key`: float32 (or bool) for numeric keys, uint8 (B, H, W, 3) for images."""
        if key in self.arrays:
            return self.arrays[key][idx]
        if key in self._image_sources:
            return self.frames(key)[idx]
        if key in self._composite:
            from viva_lerobot import cameras

            return cameras.side_by_side([self.get(k, idx) for k in cameras.split(key)])
        raise VivaError(f"no feature {key!r} in the index (it has {self.keys})")

    def frames(self, key: str) -> np.ndarray:
        """The whole (N, H, W, 3) uint8 frame cache of an image key, memory-mapped (built on first use)."""
        if key not in self._frames:
            parts = [self._part_cache(key, ds, part) for ds, part in self._image_sources[key]]
            self._frames[key] = parts[0] if len(parts) == 1 else _ConcatFrames(parts)
        return self._frames[key]

    # --- frame cache ---
    def _part_cache(self, key: str, ds, part: _Part) -> np.ndarray:
        h, w, c = self.features[key]["shape"]
        folder = self.cache_dir / "frames" / part.fingerprint
        path = folder / f"{key}{part.cache_suffix}.u8"
        done = folder / f"{key}{part.cache_suffix}.json"
        shape = (part.num_frames, h, w, c)
        if done.exists() and path.exists():
            return np.memmap(path, dtype=np.uint8, mode="r", shape=shape)
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f"{key}.u8.tmp-{os.getpid()}"
        try:
            out = np.memmap(tmp, dtype=np.uint8, mode="w+", shape=shape)
            self._decode_into(out, key, ds, part)
            out.flush()
            del out
            os.replace(tmp, path)
            done.write_text(json.dumps({"root": str(part.root), "shape": shape, "share": part.share}))
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return np.memmap(path, dtype=np.uint8, mode="r", shape=shape)

    def _decode_into(self, out: np.ndarray, key: str, ds, part: _Part) -> None:
        from tqdm.auto import tqdm

        meta = ds.meta
        dtype = meta.features[key]["dtype"]  # per dataset: a camera may be video in one, images in another
        episodes = range(meta.total_episodes) if part.episodes is None else part.episodes.tolist()
        bar = tqdm(episodes, desc=f"caching frames of {part.root.name}", unit="ep", disable=not self.progress)
        pos = 0  # where the next episode's frames go in `out` (the share's frames are contiguous)
        if dtype == "image":
            # Without lerobot's transform (which gives float CHW tensors): the stored PNGs as PIL images.
            hf = ds.hf_dataset.with_format(None).select_columns([key])
            for e in bar:
                ep = meta.episodes[e]
                s, t = ep["dataset_from_index"], ep["dataset_to_index"]
                for i, img in enumerate(hf[s:t][key]):
                    out[pos + i] = np.asarray(img.convert("RGB"))
                pos += t - s
            return
        from lerobot.datasets import video_utils as vu

        backend = vu.get_safe_default_video_backend()
        # A decoder cache of our own: lerobot's process-wide one is keyed by path and would hand
        # back a stale decoder for a video file rewritten in place (a re-converted dataset).
        decoders = vu.VideoDecoderCache(max_size=1) if backend == "torchcodec" else None
        ts = _numeric_column(ds.hf_dataset, "timestamp").astype(np.float64).reshape(-1)
        for e in bar:
            ep = meta.episodes[e]
            s, t = ep["dataset_from_index"], ep["dataset_to_index"]
            video = part.root / meta.get_video_file_path(e, key)
            query = (ep[f"videos/{key}/from_timestamp"] + ts[s:t]).tolist()
            if decoders is not None:
                frames = vu.decode_video_frames_torchcodec(video, query, ds.tolerance_s, decoder_cache=decoders,
                                                           return_uint8=True)
            else:
                frames = vu.decode_video_frames_pyav(video, query, ds.tolerance_s, return_uint8=True)
            out[pos:pos + t - s] = frames.permute(0, 2, 3, 1).numpy()
            pos += t - s
        if decoders is not None:
            decoders.clear()

    def clear_cache(self) -> None:
        for part in self.parts:
            shutil.rmtree(self.cache_dir / "frames" / part.fingerprint, ignore_errors=True)
        self._frames.clear()


class _ConcatFrames:
    """Row access over several memory-mapped frame caches as if they were one array."""

    def __init__(self, parts: list[np.ndarray]):
        self.parts = parts
        self.offsets = np.cumsum([0] + [len(p) for p in parts])
        self.shape = (int(self.offsets[-1]),) + parts[0].shape[1:]

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, idx):
        idx = np.asarray(idx)
        scalar = idx.ndim == 0
        idx = np.atleast_1d(idx)
        out = np.empty((len(idx),) + self.shape[1:], dtype=np.uint8)
        which = np.searchsorted(self.offsets, idx, side="right") - 1
        for p in np.unique(which):
            m = which == p
            out[m] = self.parts[p][idx[m] - self.offsets[p]]
        return out[0] if scalar else out


def dataset_columns(root: Path, repo_id: str, index) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The dataset's own `index`, `episode_index`, `frame_index` (what LeRobotDataset batches carry),
    row-aligned with `index` (an EpisodeIndex of that one dataset); checked against its episodes."""
    from viva_lerobot.data.local import open_local_dataset

    hf = open_local_dataset(root, repo_id).hf_dataset
    cols = [np.asarray(_numeric_column(hf, k), np.int64).reshape(-1) for k in ("index", "episode_index", "frame_index")]
    if any(len(c) != index.num_frames for c in cols):
        raise VivaError(f"{root}: the data files hold {len(cols[0])} frames, meta/episodes {index.num_frames}")
    glob, ep, frame = cols
    for s, t in zip(index.ep_start, index.ep_end):
        if np.any(ep[s:t] != ep[s]) or np.any(frame[s:t] != np.arange(t - s)):
            raise VivaError(f"{root}: frames {s}..{t - 1} are not one episode in order (episode_index / frame_index "
                            "disagree with meta/episodes)")
    return glob, ep, frame
