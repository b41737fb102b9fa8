import os
import sys
from pathlib import Path

import pytest
import torch

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # the hub is unreachable here: fail fast, never hang
os.environ.setdefault("MUJOCO_GL", "egl")

# The tests' networks are tiny: one intra-op thread is as fast and never oversubscribes the cores.
torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
# The benchmarks' helpers that tests use too (the roofline counts, the original RoboVerse as an oracle) live beside
# the benchmarks, not in the package.
sys.path.insert(0, str(ROOT / "benchmarks"))
SHARED_DATA = ROOT.parent / "shared" / "data"


def shared_videos() -> Path:
    d = SHARED_DATA / "videos"
    if not d.exists():
        pytest.skip(f"real test videos not found at {d} (they ship beside the project checkout, not in it)")
    return d


@pytest.fixture(scope="session")
def pointmaze_small(tmp_path_factory):
    """A small corrupted PointMaze-Medium dataset made by the real command."""
    from viva_lerobot.scripts.convert import main

    root = tmp_path_factory.mktemp("data") / "pm_small"
    main(["--source.type=pointmaze", "--source.episodes=24", "--source.episode_length=60", "--source.corrupt=true",
          "--source.seed=3", "--dataset.repo_id=test/pm_small", f"--dataset.root={root}", "--progress=false"])
    return root


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VIVA_CACHE", str(tmp_path / "viva-cache"))


# --- a LeRobot dataset that this toolkit did not write ------------------------------------------

FOREIGN_SIZE = (48, 64)  # (H, W) of both cameras: not square, as robot cameras are


def write_foreign_dataset(root: Path, repo_id: str, *, episodes: int = 3, length: int = 16, actions: bool = True,
                          seed: int = 0) -> Path:
    """A two-camera robot dataset written with lerobot's own LeRobotDataset.create / add_frame /
    save_episode / finalize (not with viva_lerobot's writer): `observation.state` (4), camera
    `front` stored as video, camera `wrist` stored as PNG images, `action` (2) unless
    `actions=False`, a string task. A bright square slides across both cameras as t grows."""
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    h, w = FOREIGN_SIZE
    cam = {"shape": (h, w, 3), "names": ["height", "width", "channels"]}
    features = {
        "observation.state": {"dtype": "float32", "shape": (4,), "names": ["x", "y", "gripper", "t"]},
        "observation.images.front": {"dtype": "video", **cam},
        "observation.images.wrist": {"dtype": "image", **cam},
    }
    if actions:
        features["action"] = {"dtype": "float32", "shape": (2,), "names": ["dx", "dy"]}
    ds = LeRobotDataset.create(repo_id=repo_id, fps=10, features=features, root=root, robot_type="so100_follower",
                               use_videos=True)
    rng = np.random.default_rng(seed)
    for e in range(episodes):
        y0 = int(rng.integers(4, h - 16))
        for t in range(length):
            x = 2 + round((w - 14) * t / (length - 1))
            front = np.full((h, w, 3), 40, np.uint8)
            front[y0:y0 + 10, x:x + 10] = (230, 200, 60)
            wrist = np.full((h, w, 3), 90, np.uint8)
            wrist[h // 2 - 6:h // 2 + 6, :x + 6] = (30, 160, 220)
            frame = {"observation.state": np.array([x / w, y0 / h, t % 2, t / length], np.float32),
                     "observation.images.front": front, "observation.images.wrist": wrist,
                     "task": "slide the cube to the right"}
            if actions:
                frame["action"] = rng.normal(size=2).astype(np.float32)
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return root


@pytest.fixture(scope="session")
def foreign_dataset(tmp_path_factory) -> Path:
    return write_foreign_dataset(tmp_path_factory.mktemp("foreign") / "so100_slide", "someone/so100_slide")


TINY_STATE_VALUE = ["--model.hidden_dims=[32,32]", "--mixed_precision='no'", "--optimizer.batch_size=32", "--steps=6", "--log_freq=3",
                    "--save_freq=6", "--eval.every=0", "--tracker=none", "--num_workers=0", "--torch_threads=1"]


@pytest.fixture(scope="session")
def pointmaze_value(pointmaze_small, tmp_path_factory) -> Path:
    """A tiny state value trained for a few steps by the real `viva-train` on `pointmaze_small`."""
    from viva_lerobot.scripts.train import main

    out = tmp_path_factory.mktemp("pm_value") / "run"
    main([f"--config_path={ROOT / 'recipes' / 'icvf_pointmaze_corrupt.yaml'}", f"--dataset.root={pointmaze_small}",
          f"--dataset.cache_dir={out.parent / 'cache'}", f"--output_dir={out}", *TINY_STATE_VALUE])
    return out / "final"


FOREIGN_CAMERA = "observation.images.front"
# A tiny image value: viva-train's CPU video recipe for 4 steps, small encoder and heads.
TINY_IMAGE_VALUE = [f"--config_path={ROOT / 'recipes' / 'icvf_video_cpu.yaml'}", "--steps=4", "--log_freq=2",
                    "--save_freq=4", "--eval.every=0", "--tracker=none", "--num_workers=0", "--torch_threads=1",
                    "--mixed_precision='no'", "--model.encoder.channels=[8,16]", "--model.encoder.latent_dim=16",
                    "--model.hidden_dims=[32,32]", "--optimizer.batch_size=8"]


@pytest.fixture(scope="session")
def foreign_image_value(foreign_dataset, tmp_path_factory) -> Path:
    """An image value trained by the real `viva-train` (TINY_IMAGE_VALUE) on the `front` camera of
    `foreign_dataset`. Shared: a test that writes into a value folder (viva-report-card adds to its
    model card) copies it first."""
    from viva_lerobot.scripts.train import main

    out = tmp_path_factory.mktemp("foreign_value") / "run"
    main([*TINY_IMAGE_VALUE, f"--dataset.root={foreign_dataset}", f"--dataset.obs_key={FOREIGN_CAMERA}",
          f"--dataset.cache_dir={out.parent / 'cache'}", f"--output_dir={out}"])
    return out / "final"


def gym_hil_skip_reason() -> str | None:
    """Why the gym-hil tests cannot run here, or None."""
    import importlib.util

    if importlib.util.find_spec("gym_hil") is None:
        return ("gym-hil is not installed (the `hil` extra: pip install -e '.[hil]'; `make test` runs the gym-hil "
                "files again with the project's gym-hil overlay on PYTHONPATH)")
    import mujoco

    major, minor = (int(x) for x in mujoco.__version__.split(".")[:2])
    if (major, minor) >= (3, 9):
        return (f"gym-hil 0.1.14 needs mujoco < 3.9 (it reads MjData.qM, removed in 3.9); mujoco "
                f"{mujoco.__version__} is installed (the `hil` extra pins it)")
    return None
