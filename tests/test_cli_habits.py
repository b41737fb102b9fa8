"""LeRobot's command-line habits (issue 28, item 5): one name per artefact, old names as warned aliases,
scoped --help, --<field>.discover_packages_path, the GPU by default, one set of defaults for the ViVa reward.

Everything here parses configs and prints help; nothing trains.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import io
import sys

import pytest

from viva_lerobot.icvf.config import TrainConfig
from viva_lerobot.rl.config import RLConfig
from viva_lerobot.scripts import cli
from viva_lerobot.scripts.eval_value import EvalValueConfig
from viva_lerobot.scripts.progress import ProgressConfig
from viva_lerobot.scripts.report_card import ReportCardConfig


def _parse(cls, args):
    return cli.parse("viva-test", cls, list(args))


def _help(module: str, *args: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as e:
        importlib.import_module(f"viva_lerobot.scripts.{module}").main([*args, "--help"])
    assert e.value.code == 0
    return out.getvalue()


COMMANDS = ["convert", "train", "eval_value", "rl", "sweep", "eval_policy", "progress", "report_card", "relabel",
            "demo", "merge_meta"]


@pytest.mark.parametrize("module", COMMANDS)
def test_every_help_is_short_and_starts_with_its_usage(module):
    text = _help(module)
    assert text.startswith("usage: viva-"), text[:200]
    assert len(text.splitlines()) < 200, (module, len(text.splitlines()))  # each was up to 418 lines before


def test_help_shows_the_chosen_choice_only_and_lists_the_others():
    text = _help("rl")
    assert "--env.type: maze, gym, roboverse, franka_kitchen" in text
    for other in ("--env.robot", "--env.task", "--jsrl.stages", "--dreamer.size"):  # a choice's or method's own
        assert other not in text, other
    assert "--jsrl.*: only with --method=jsrl" in text
    scoped = _help("rl", "--env.type=maze", "--method=jsrl")
    assert "--env.robot" in scoped and "--jsrl.stages" in scoped
    assert "--env.task" not in scoped and "--dreamer.size" not in scoped
    # The recipe's choices count as given: rl_cog_pickplace is a roboverse task.
    recipe = _help("rl", "--config_path=rl_cog_pickplace")
    assert "--env.prior_reward" in recipe and "--env.robot" not in recipe


def test_help_of_other_commands_is_scoped_the_same_way():
    convert = _help("convert")
    assert "--source.type: " in convert and "--datatrove.tasks" not in convert
    assert "--datatrove.tasks" in _help("convert", "--engine=datatrove")
    assert "--source.maze" in _help("convert", "--source.type=pointmaze")
    card = _help("report_card")
    assert "--reward_model.type: viva_icvf" in card and "--reward_model.value_path" not in card
    assert "--reward_model.value_path" in _help("report_card", "--reward_model.type=viva_icvf")
    train = _help("train")
    assert "--model.type: monolithic, multilinear" in train and "--model.encoder.channels" not in train
    assert "--model.encoder.channels" in _help("train", "--model.type=monolithic", "--model.encoder.type=impala")


# --- --<field>.discover_packages_path -------------------------------------------------------------------------

@pytest.fixture
def env_plugin(tmp_path, monkeypatch):
    """A third-party package that registers an env choice when imported."""
    from viva_lerobot.rl.envs import EnvConfig

    pkg = tmp_path / "viva_env_plugin"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "envs.py").write_text(
        "from dataclasses import dataclass\n"
        "from viva_lerobot.rl.envs import EnvConfig, MazeEnvConfig\n\n"
        "@EnvConfig.register_subclass('plugin_maze')\n@dataclass\n"
        "class PluginMaze(MazeEnvConfig):\n    plugin_setting: int = 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "viva_env_plugin"
    EnvConfig._choice_registry.pop("plugin_maze", None)
    for name in [m for m in sys.modules if m.startswith("viva_env_plugin")]:
        del sys.modules[name]


def test_discover_packages_path_imports_a_plugin_before_parsing(env_plugin):
    with pytest.raises(SystemExit), contextlib.redirect_stderr(io.StringIO()):
        _parse(RLConfig, ["--env.type=plugin_maze"])  # not registered yet
    cfg = _parse(RLConfig, [f"--env.discover_packages_path={env_plugin}", "--env.type=plugin_maze",
                            "--env.plugin_setting=5"])
    assert cfg.env.type == "plugin_maze" and cfg.env.plugin_setting == 5
    assert "plugin_maze" in _help("rl", f"--env.discover_packages_path={env_plugin}")


def test_discover_packages_path_errors_are_one_line(env_plugin, capsys):
    for args, needle in ((["--agent.discover_packages_path=x"], "not a field with choices"),
                         (["--env.discover_packages_path=no_such_package_here"], "no_such_package_here")):
        with pytest.raises(SystemExit) as e:
            _parse(RLConfig, args)
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and len(err.splitlines()) == 1 and needle in err, err


# --- --device: the GPU when there is one ---------------------------------------------------------------------

@pytest.mark.parametrize("cuda, mps, expected", [(True, True, "cuda"), (False, True, "mps"), (False, False, "cpu")])
def test_the_device_is_the_gpu_when_there_is_one(monkeypatch, cuda, mps, expected):
    import torch

    from viva_lerobot.device import default_device
    from viva_lerobot.rewards.reward_step import VivaRewardStepConfig
    from viva_lerobot.scripts.eval_policy import EvalPolicyConfig

    monkeypatch.setattr(torch.cuda, "is_available", lambda: cuda)
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: mps)
    assert default_device() == expected
    for cls in (RLConfig, EvalValueConfig, ProgressConfig, ReportCardConfig, EvalPolicyConfig):
        assert _parse(cls, []).device == expected, cls
        assert _parse(cls, ["--device=cpu"]).device == "cpu", cls  # a device given is kept
    step = VivaRewardStepConfig(value_path="v", goal_state=[0.0])
    assert step.reward_model_config().device == expected  # the value of the reward step, outside a pipeline
    assert step.reward_model_config(device="cpu").device == "cpu"  # the pipeline's device when it has one
    train = _parse(TrainConfig, ["--output_dir=o"])
    assert train.device is None  # accelerate's choice, which is the GPU when there is one
    assert _parse(TrainConfig, ["--output_dir=o", "--device=cpu"]).device == "cpu"


def test_viva_train_refuses_a_device_accelerate_does_not_give(tmp_path, capsys):
    import torch

    from viva_lerobot.scripts.train import main

    if torch.cuda.is_available():
        pytest.skip("this machine has the GPU asked for")
    with pytest.raises(SystemExit) as e:
        main([f"--output_dir={tmp_path / 'run'}", f"--dataset.root={tmp_path / 'none'}", "--device=cuda",
              "--tracker=none"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--device=cuda" in err and "on cpu" in err, err


# --- one formula, one set of defaults -------------------------------------------------------------------------

def test_viva_rl_the_reward_model_and_the_reward_step_share_the_formulas_defaults():
    from viva_lerobot.rewards import VivaICVFConfig
    from viva_lerobot.rewards.reward_step import VivaRewardStepConfig
    from viva_lerobot.rl import reward as R
    from viva_lerobot.rl.agent import SACRLPDConfig

    defaults = {"beta": R.DEFAULT_BETA, "reward_form": R.DEFAULT_REWARD_FORM, "reward_shift": R.DEFAULT_REWARD_SHIFT,
                "reward_scale": R.DEFAULT_REWARD_SCALE, "value_of": R.DEFAULT_VALUE_OF,
                "terminal_potential": R.DEFAULT_TERMINAL_POTENTIAL, "gamma": R.DEFAULT_GAMMA}
    # viva-rl's defaults are the ones every result here used; the potential form's gamma is the agent's discount.
    assert (R.DEFAULT_BETA, R.DEFAULT_REWARD_SHIFT, R.DEFAULT_REWARD_SCALE, R.DEFAULT_VALUE_OF) == (0.01, -1.0, 1.0, "state")
    rl, agent = RLConfig(), SACRLPDConfig()
    step = VivaRewardStepConfig()
    model = VivaICVFConfig(value_path="v", goal_state=[0.0], device="cpu")
    for name, value in defaults.items():
        got_rl = agent.gamma if name == "gamma" else getattr(rl, name)
        assert got_rl == value and getattr(step, name) == value, name
        if hasattr(model, name):  # the reward model has no scale, value_of or terminal flag: 1, V(s), its batch's
            assert getattr(model, name) == value, name
    # The step builds the reward model with its own settings, so a reward model from the step's defaults is
    # the reward model's defaults.
    built = dataclasses.replace(step, value_path="v", goal_state=[0.0]).reward_model_config("cpu")
    assert all(getattr(built, k) == getattr(model, k) for k in ("beta", "reward_form", "gamma", "reward_shift"))


def test_short_path_forms_run_folders_and_no_duplicate_help_lines(tmp_path, capsys):
    """`--value=PATH` / `--policy=PATH` are read as `--value.path` / `--policy.path` (a .yaml or .json is still a
    config file for the group, as draccus reads it); a run folder given where its final/ (agent_final/) is meant is
    that child; --help lists each group's config-file option once."""
    from viva_lerobot.refs import ValueRef
    from viva_lerobot.scripts.cli import _path_short_forms, help_text
    from viva_lerobot.scripts.eval_policy import EvalPolicyConfig, PolicyPathConfig
    from viva_lerobot.scripts.progress import ProgressConfig

    assert _path_short_forms(ProgressConfig, ["--value=runs/v/final", "--value=group.yaml", "--dataset.root=d"]) == [
        "--value.path=runs/v/final", "--value=group.yaml", "--dataset.root=d"]
    assert _path_short_forms(EvalPolicyConfig, ["--policy=runs/a"]) == ["--policy.path=runs/a"]
    run = tmp_path / "run"
    (run / "final").mkdir(parents=True)
    (run / "final" / "config.json").write_text("{}")
    assert ValueRef(str(run)).path == str(run / "final")
    assert ValueRef(str(run / "final")).path == str(run / "final")  # the value folder itself is left as it is
    assert ValueRef(str(tmp_path / "nothing")).path == str(tmp_path / "nothing")  # its reader names a bad path
    (run / "agent_final").mkdir()
    (run / "agent_final" / "config.json").write_text("{}")
    assert PolicyPathConfig(str(run)).path == str(run / "agent_final")
    text = help_text("viva-progress", ProgressConfig, ["--help"])
    config_lines = [line for line in text.splitlines() if "Config file for" in line]
    assert len(config_lines) == len(set(config_lines)) and any("--dataset str" in line for line in config_lines)
