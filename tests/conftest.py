import os
from pathlib import Path

import pytest
import torch

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # the hub is unreachable here: fail fast, never hang
os.environ.setdefault("MUJOCO_GL", "egl")

# The tests' networks are tiny: one intra-op thread is as fast and never oversubscribes the cores.
torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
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
          "--source.seed=3", "--repo_id=test/pm_small", f"--root={root}", "--progress=false"])
    return root


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VIVA_CACHE", str(tmp_path / "viva-cache"))
