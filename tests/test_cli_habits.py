"""LeRobot's command-line habits (issue 28, item 5): one name per artefact, old names as warned aliases,
scoped --help, --<field>.discover_packages_path, the GPU by default, one set of defaults for the ViVa reward.

Everything here parses configs and prints help; nothing trains.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import io
import json
import sys
import types
import typing
import warnings
from pathlib import Path

import pytest
import yaml
from conftest import ROOT

from viva_lerobot import renames
from viva_lerobot.icvf.config import TrainConfig
from viva_lerobot.renames import RENAMED, RenamedSettingWarning
from viva_lerobot.rl.config import RLConfig
from viva_lerobot.rl.sweep import SweepConfig
from viva_lerobot.scripts import cli
from viva_lerobot.scripts.convert import ConvertConfig
from viva_lerobot.scripts.eval_value import EvalValueConfig
from viva_lerobot.scripts.merge_meta import MergeMetaConfig
from viva_lerobot.scripts.progress import ProgressConfig
from viva_lerobot.scripts.relabel import RelabelConfig
from viva_lerobot.scripts.report_card import ReportCardConfig


def _parse(cls, args):
    return cli.parse("viva-test", cls, list(args))


def _parse_without_renames(cls, args):
    with warnings.catch_warnings():
        warnings.simplefilter("error", RenamedSettingWarning)
        return _parse(cls, args)


# --- one name per artefact; the old names still read, with a warning --------------------------------------

OLD_AND_NEW = [
    (ConvertConfig, ["--repo_id=me/pm", "--root=data/pm"], ["--dataset.repo_id=me/pm", "--dataset.root=data/pm"]),
    (MergeMetaConfig, ["--root=data/m", "--repo_id=me/m"], ["--dataset.root=data/m", "--dataset.repo_id=me/m"]),
    (TrainConfig, ["--init_from=runs/pre/final", "--log_every=5", "--save_every=7", "--output_dir=o"],
     ["--value.path=runs/pre/final", "--log_freq=5", "--save_freq=7", "--output_dir=o"]),
    (EvalValueConfig, ["--model_dir=runs/v/final"], ["--value.path=runs/v/final"]),
    (RLConfig, ["--dataset_root=data/p", "--value_dir", "runs/v/final", "--goal.dataset=data/g",
                "--eval_every=50", "--checkpoint_every=100"],
     ["--dataset.root=data/p", "--value.path", "runs/v/final", "--goal.dataset.root=data/g",
      "--eval_freq=50", "--save_freq=100"]),
    (ProgressConfig, ["--goal.dataset=data/g"], ["--goal.dataset.root=data/g"]),
    (ReportCardConfig, ["--goal.dataset=data/g"], ["--goal.dataset.root=data/g"]),
    (RelabelConfig, ["--viva_reward.value_path=runs/v/final"], ["--value.path=runs/v/final"]),
]


@pytest.mark.parametrize("cls, old, new", OLD_AND_NEW, ids=[c.__name__ for c, _, _ in OLD_AND_NEW])
def test_an_old_flag_warns_and_gives_the_config_of_its_new_flag(cls, old, new, caplog):
    with pytest.warns(RenamedSettingWarning) as record:
        from_old = _parse(cls, old)
    from_new = _parse_without_renames(cls, new)
    assert from_old == from_new
    old_flags = [a.split("=")[0] for a in old if a.startswith("--") and a.split("=")[0] not in
                 {f.split("=")[0] for f in new}]
    assert len(record) == len(old_flags)
    for flag, w in zip(old_flags, record):
        new_flag = "--" + renames.renames(cls)[flag[2:]]
        assert flag in str(w.message) and new_flag in str(w.message)
        assert any(new_flag in r.getMessage() for r in caplog.records)  # and logged, which a command shows


def test_the_renames_name_settings_that_exist_and_old_ones_that_do_not():
    def has(cls, dotted: str) -> bool:
        for part in dotted.split("."):
            if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
                return False
            f = {f.name: f for f in dataclasses.fields(cls)}.get(part)
            if f is None:
                return False
            hint = typing.get_type_hints(cls)[part]
            args = [a for a in typing.get_args(hint) if a is not type(None)]
            cls = args[0] if len(args) == 1 else hint
        return True

    assert set(RENAMED) >= {"viva_lerobot.rl.config.RLConfig", "viva_lerobot.icvf.config.TrainConfig"}
    for key, table in RENAMED.items():
        module, _, name = key.rpartition(".")
        cls = getattr(importlib.import_module(module), name)
        for old, new in table.items():
            assert has(cls, new), (key, new)
            # The reward step's own setting keeps its name (the step's saved config and settings files use it);
            # on viva-relabel's command line it is --value.path.
            if (key, old) != ("viva_lerobot.scripts.relabel.RelabelConfig", "viva_reward.value_path"):
                assert not has(cls, old) or new.startswith(old + "."), (key, old)


def _recipe_class(path: Path):
    return {"data": ConvertConfig, "icvf": TrainConfig, "rl": RLConfig, "sweep": SweepConfig,
            "pilot": SweepConfig}[path.name.split("_")[0]]


def _with_old_names(cls, data: dict) -> dict:
    """A recipe mapping written with the old names (the inverse of viva_lerobot.renames)."""
    data = json.loads(json.dumps(data))
    for old, new in renames.renames(cls).items():
        *path, leaf = new.split(".")
        parents = [data]
        for part in path:
            parents.append(parents[-1].get(part) if isinstance(parents[-1], dict) else None)
        if not isinstance(parents[-1], dict) or leaf not in parents[-1]:
            continue
        value = parents[-1].pop(leaf)
        for parent, part in reversed(list(zip(parents[:-1], path))):  # drop sections left empty
            if parent[part] == {}:
                del parent[part]
        *old_path, old_leaf = old.split(".")
        target = data
        for part in old_path:
            target = target.setdefault(part, {})
        target[old_leaf] = value
    return data


@pytest.mark.parametrize("recipe", sorted((ROOT / "recipes").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_recipe_uses_the_new_names_and_its_old_form_gives_the_same_config(recipe, tmp_path):
    cls = _recipe_class(recipe)
    extra = ["--output_dir=o"] if cls is TrainConfig else []
    new = _parse_without_renames(cls, [f"--config_path={recipe}", *extra])
    data = yaml.safe_load(recipe.read_text())
    old_data = _with_old_names(cls, data)
    old_file = tmp_path / recipe.name
    old_file.write_text(yaml.safe_dump(old_data))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always", RenamedSettingWarning)
        old = _parse(cls, [f"--config_path={old_file}", *extra])
    assert old == new
    assert bool(record) == (old_data != data)
    if cls is SweepConfig:  # its variants are viva-rl arguments: renamed when the sweep runs them
        for args in new.variants.values():
            assert renames.rename_args(RLConfig, args) == args


def test_a_recipe_with_both_names_of_a_setting_is_one_clear_error(tmp_path, capsys):
    both = tmp_path / "both.yaml"
    both.write_text("dataset_root: a\ndataset:\n  root: b\n")
    with pytest.raises(SystemExit) as e:
        _parse(RLConfig, [f"--config_path={both}"])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1 and "dataset.root" in err, err


def test_a_saved_agent_config_with_the_old_names_still_loads():
    from viva_lerobot.rl.export import SACRLPDPolicy, model_card_text

    saved = {"run": {"method": "vptr", "dataset_root": "data/p", "value_dir": "runs/v/final", "eval_every": 50,
                     "checkpoint_every": 100, "goal": {"dataset": "data/g", "episode": 2}}}
    with warnings.catch_warnings():
        warnings.simplefilter("error", RenamedSettingWarning)  # a saved file is upgraded quietly
        cfg = SACRLPDPolicy.run_config(types.SimpleNamespace(config=saved))
        card = model_card_text(saved)
    assert (str(cfg.dataset.root), cfg.value.path, cfg.eval_freq, cfg.save_freq) == ("data/p", "runs/v/final", 50, 100)
    assert str(cfg.goal.dataset.root) == "data/g" and cfg.goal.episode == 2
    assert "runs/v/final" in card and "data/p" in card


def test_sweep_overrides_and_variants_reach_viva_rl_with_the_new_names(monkeypatch, tmp_path):
    from viva_lerobot.rl import sweep as sweep_module

    seen = []
    monkeypatch.setattr(sweep_module, "finished_runs", lambda cfg: seen.append(cfg) or {})
    monkeypatch.setattr(sweep_module, "tabulate", lambda cfg, results: [])
    cfg = SweepConfig(recipe=ROOT / "recipes" / "rl_pointmaze_corrupt.yaml", launch=False,
                      overrides=["--value_dir=v", "--steps=10"], variants={"x": ["--method=viva", "--dataset_root=d"]})
    with pytest.warns(RenamedSettingWarning):
        sweep_module.sweep(cfg)
    assert seen[0].overrides == ["--value.path=v", "--steps=10"]
    assert seen[0].variants == {"x": ["--method=viva", "--dataset.root=d"]}
    assert "--value.path=v" in sweep_module.run_command(seen[0], "x", 0)


def test_viva_hilserl_takes_value_path_and_reads_its_old_name():
    from viva_lerobot.scripts import hilserl

    new = hilserl.split_args(["--value.path=v", "--viva_reward.beta=0.3", "--policy.device=cpu"])
    assert new == (["--value_path=v", "--beta=0.3"], ["--policy.device=cpu"])
    with pytest.warns(RenamedSettingWarning, match="--value.path"):
        old = hilserl.split_args(["--viva_reward.value_path=v", "--viva_reward.beta=0.3", "--policy.device=cpu"])
    assert old == new


# --- scoped --help -------------------------------------------------------------------------------------------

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
    assert "--dataset_root -> --dataset.root" in text and "--value_dir -> --value.path" in text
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


def test_an_old_flag_is_read_when_the_command_runs_as_a_module(tmp_path):
    """`python -m viva_lerobot.scripts.X` runs the config's module as __main__: the renames still apply."""
    import subprocess

    r = subprocess.run([sys.executable, "-m", "viva_lerobot.scripts.eval_value", f"--model_dir={tmp_path / 'v'}"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300, check=False)
    assert r.returncode == 2 and "--value.path" in r.stderr and "not a saved value" in r.stderr, r.stderr[-2000:]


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
