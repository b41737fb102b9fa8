"""The COG value pipeline in miniature: an image ICVF trained on mixed datasets, then its value curves."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from viva_lerobot import features as F
from viva_lerobot.refs import ValueRef
from viva_lerobot.scripts.convert import main as convert_main

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def _generate(root: Path, env: str, policy: str, episodes: int, steps: int, seed: int) -> Path:
    convert_main(["--source.type=roboverse", f"--source.env={env}", f"--source.policy={policy}",
                  f"--source.episodes={episodes}", f"--source.steps={steps}", f"--source.seed={seed}",
                  "--source.num_workers=1", "--progress=false", f"--dataset.repo_id=test/{root.name}", f"--dataset.root={root}"])
    return root


@pytest.mark.slow
def test_value_trained_on_mixed_datasets_draws_its_curves(tmp_path):
    """Training reads only the observation, so COG datasets with different info flags (grasping on
    the tray table, the double drawer) mix; the curves command writes its PNG, JSON and JSON line."""
    import cog_value_curves
    import draccus

    from viva_lerobot.icvf.config import TrainConfig
    from viva_lerobot.icvf.trainer import train

    grasps = _generate(tmp_path / "grasps", "Widow250PickTray-v0", "grasp", 4, 14, 0)
    drawer = _generate(tmp_path / "drawer", "Widow250DoubleDrawerOpenGraspNeutral-v0", "drawer_open", 1, 6, 0)
    placing = _generate(tmp_path / "placing", "Widow250PlaceTray-v0", "place", 3, 12, 0)
    cfg = draccus.parse(config_class=TrainConfig, config_path=str(ROOT / "recipes" / "icvf_cog_video_pretrain.yaml"),
                        args=[f"--output_dir={tmp_path / 'run'}", "--steps=4", "--save_freq=4", "--log_freq=2",
                              "--model.encoder.channels=[4,4,4,4]", "--model.hidden_dims=[16,16]",
                              "--optimizer.batch_size=4", f"--dataset.cache_dir={tmp_path / 'cache'}"])
    cfg.dataset.root = [str(grasps), str(drawer)]
    final = Path(train(cfg)["final_dir"])
    out = tmp_path / "curves"
    result = cog_value_curves.run(cog_value_curves.CurvesConfig(
        value=ValueRef(final), grasps=grasps, placing=placing, output_dir=out, untrained_seeds=1))
    assert (out / "curves.png").stat().st_size > 10_000
    detail = json.loads((out / "curves.json").read_text())
    n_grasp_curves = result["grasp_success"]["n"] + result["grasp_failure"]["n"]
    assert n_grasp_curves == 3 and len(detail["curves"]["grasps"]) == 3  # the goal's episode is left out
    assert len(detail["curves"]["placing"]) == 2
    assert all(len(c["values"]) == 15 for c in detail["curves"]["grasps"])  # 14 steps + the final frame
    assert set(result["targets_met"]) == {"grasp", "failures_below", "placing"}
    assert F.OBS_IMAGE in json.loads((final / "config.json").read_text())["obs_key"]
