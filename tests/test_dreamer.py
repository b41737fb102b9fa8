"""`viva-rl --method=dreamerv2`: sheeprl's DreamerV2 on the toolkit's tasks (rl/dreamer.py, rl/dreamer_eval.py).

The run test needs sheeprl, installed by scripts/env.sh (`pip install --no-deps sheeprl==0.8.4` after the
`dreamer` extra, part of `dev`); in an environment without it, it is skipped and says so."""

from __future__ import annotations

import json
from pathlib import Path

import draccus
import numpy as np
import pytest

from viva_lerobot.errors import VivaError
from viva_lerobot.rl.config import RLConfig
from viva_lerobot.rl.dreamer import SIZES, make_sheeprl_env, sheeprl_overrides
from viva_lerobot.rl.envs import FrankaKitchenEnvConfig, RoboverseEnvConfig

NO_SHEEPRL = "sheeprl is not installed here (scripts/env.sh installs it: pip install --no-deps sheeprl==0.8.4)"


def _cfg(tmp_path: Path, env, **kw) -> RLConfig:
    return RLConfig(method="dreamerv2", env=env, output_dir=tmp_path / "run", **kw)


def test_overrides_carry_the_run_and_refuse_what_it_owns(tmp_path):
    cfg = _cfg(tmp_path, RoboverseEnvConfig(policy_obs="image"), steps=300, start_training=100, eval_freq=150, seed=3)
    cfg.dreamer.size = "tiny"
    cfg.dreamer.overrides = ["algo.replay_ratio=0.5"]
    o = sheeprl_overrides(cfg, tmp_path / "config.yaml", tmp_path / "sheeprl", "32-true")
    for want in ("algo.total_steps=300", "algo.learning_starts=100", "checkpoint.every=150", "seed=3",
                 "env.max_episode_steps=40", "algo.cnn_keys.encoder=[image]", "algo.mlp_keys.encoder=[]"):
        assert want in o
    assert o[-1] == "algo.replay_ratio=0.5" and o[-1 - len(SIZES["tiny"]):-1] == SIZES["tiny"]  # size, then the user's
    state = _cfg(tmp_path, RoboverseEnvConfig(policy_obs="state"))
    assert "algo.mlp_keys.encoder=[state,object_position]" in sheeprl_overrides(state, tmp_path, tmp_path, "32-true")
    for owned in ("env.num_envs=4", "algo.total_steps=5", "seed=1", "fabric.devices=2", "+checkpoint.every=3",
                  "algo.cnn_keys.encoder=[rgb]"):
        cfg.dreamer.overrides = [owned]
        with pytest.raises(VivaError, match="run's own settings"):
            sheeprl_overrides(cfg, tmp_path, tmp_path, "32-true")
    cfg.dreamer.overrides, cfg.dreamer.size = [], "huge"
    with pytest.raises(VivaError, match="--dreamer.size"):
        sheeprl_overrides(cfg, tmp_path, tmp_path, "32-true")


def test_sheeprl_env_is_the_runs_task(tmp_path):
    """The env sheeprl builds is the run's own task (its config.yaml), cut to what the agent reads."""
    cfg = _cfg(tmp_path, FrankaKitchenEnvConfig(task="slide", policy_obs="image", episode_length=7))
    path = tmp_path / "config.yaml"
    path.write_text(draccus.dump(cfg))
    env = make_sheeprl_env(str(path))
    assert list(env.observation_space.spaces) == ["image"] and env.observation_space["image"].shape == (64, 64, 3)
    obs, _ = env.reset(seed=0)
    assert obs["image"].dtype == np.uint8 and obs["image"].shape == (64, 64, 3)
    for _ in range(7):
        obs, _, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        assert "success" in info and not term
    assert trunc  # the task's own horizon
    env.close()
    cfg.env.policy_obs = "state"
    path.write_text(draccus.dump(cfg))
    env = make_sheeprl_env(str(path))
    obs, _ = env.reset(seed=0)
    assert list(obs) == ["state"] and obs["state"].dtype == np.float32
    assert env.unwrapped.render_images is False  # nobody reads images
    env.close()


def test_dreamerv2_runs_on_a_toolkit_task_and_writes_viva_rl_metrics(tmp_path):
    """A few hundred env steps of sheeprl's DreamerV2 (tiny world model) on COG pick-place (RoboVerse port,
    48x48 images, 40-step episodes): metrics.json / log.jsonl as viva-rl writes them, the sweep tables them,
    and the recorded evaluation is what the saved checkpoint plays."""
    pytest.importorskip("sheeprl", reason=NO_SHEEPRL)
    from viva_lerobot.rl.sweep_tables import summarize, write_table
    from viva_lerobot.scripts.rl import main

    out = tmp_path / "run"
    args = ["--method=dreamerv2", "--env.type=roboverse", "--env.policy_obs=image", "--steps=200", "--start_training=100",
            "--eval_freq=100", "--eval_episodes=2", "--seed=0", "--torch_threads=1", "--dreamer.size=tiny",
            f"--output_dir={out}", "--progress=false"]
    main(args)
    m = json.loads((out / "metrics.json").read_text())
    assert (m["method"], m["env"], m["metric"], m["steps"], m["seed"]) == ("dreamerv2", "roboverse", "return", 200, 0)
    hist = m["history"]
    assert [h["step"] for h in hist] == [100, 200]
    assert m["final_return"] == hist[-1]["return"] and m["halfway_return"] == hist[0]["return"]
    assert m["final_success"] == hist[-1]["success"] and m["halfway_success"] == hist[0]["success"]
    for h in hist:
        assert h["length"] == 40 and 0 <= h["return"] <= 40 and 0 <= h["success"] <= 1
    # sheeprl's schedule: pretraining (tiny: 2 steps) once training starts, then replay ratio 0.2 per env step
    assert hist[0]["gradient_steps"] == 2 and hist[1]["gradient_steps"] == 2 + 20
    records = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert records[0]["event"] == "start" and records[1:] == hist
    ckpt = Path(m["checkpoint"])
    assert ckpt.name == "ckpt_200_0.ckpt" and ckpt.exists()
    assert not list(out.glob("sheeprl/**/memmap_buffer"))  # the replay buffer's files are removed at the end

    # the recorded evaluation is the checkpoint's: replay it outside the training
    from lightning import Fabric

    from viva_lerobot.rl.dreamer_eval import EVAL_SEED, evaluate_checkpoint

    fabric = Fabric(accelerator="cpu", devices=1)
    state = fabric.load(str(ckpt))
    again = evaluate_checkpoint(fabric, str(ckpt), state, episodes=2, seed=EVAL_SEED + 200)
    assert again == {k: hist[-1][k] for k in ("success", "return", "length")}

    rows = summarize({"dreamerv2": [m]})
    assert rows[0]["final_mean"] == m["final_return"] and rows[0]["seeds"] == 1
    write_table(rows, tmp_path / "table", "t", "cmd")
    assert "| dreamerv2 |" in (tmp_path / "table" / "table.md").read_text()

    main(args + ["--resume=true"])  # a finished run is reused, not run again
    assert json.loads((out / "metrics.json").read_text()) == m
    with pytest.raises(SystemExit):  # without --resume, a finished run is refused
        main(args)


def test_a_bad_sheeprl_override_is_one_clear_error(tmp_path):
    pytest.importorskip("sheeprl", reason=NO_SHEEPRL)
    from viva_lerobot.rl.dreamer import compose_sheeprl

    cfg = _cfg(tmp_path, FrankaKitchenEnvConfig(policy_obs="image"))
    cfg.dreamer.size = "tiny"
    good = compose_sheeprl(sheeprl_overrides(cfg, tmp_path / "config.yaml", tmp_path / "sheeprl", "32-true"))
    assert good.algo.name == "dreamer_v2" and good.algo.dense_units == 32 and good.env.max_episode_steps == 50
    assert good.env.wrapper["_target_"] == "viva_lerobot.rl.dreamer.make_sheeprl_env"
    cfg.dreamer.overrides = ["algo.no_such_setting=1"]
    with pytest.raises(VivaError, match="no_such_setting"):
        compose_sheeprl(sheeprl_overrides(cfg, tmp_path / "config.yaml", tmp_path / "sheeprl", "32-true"))
    from viva_lerobot.rl.dreamer import run_dreamer

    with pytest.raises(VivaError, match="no_such_setting"):
        run_dreamer(cfg)
    assert not cfg.output_dir.exists()  # refused before anything is written


def test_without_sheeprl_the_method_says_how_to_install(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "sheeprl", None)  # makes `import sheeprl` fail
    from viva_lerobot.rl.dreamer import require_sheeprl

    with pytest.raises(VivaError, match="pip install --no-deps sheeprl==0.8.4"):
        require_sheeprl()


def test_sheeprl_without_its_requirements_names_them(monkeypatch):
    """sheeprl is installed with --no-deps: its requirements (the `dreamer` extra) are checked at run time."""
    import sys

    monkeypatch.setitem(sys.modules, "hydra", None)
    monkeypatch.setitem(sys.modules, "lightning", None)
    from viva_lerobot.rl.dreamer import require_sheeprl

    with pytest.raises(VivaError, match=r"requirements lightning, hydra-core are not installed: "
                                        r"pip install 'viva-lerobot\[dreamer\]'"):
        require_sheeprl()
