"""Settings renamed to LeRobot's names, and the one place their old names are still read.

Every command names the same thing the same way, as LeRobot's commands do: a dataset is
`--dataset.root` / `--dataset.repo_id`, a value saved by viva-train is `--value.path` (as
`lerobot-train --policy.path` loads a pretrained policy), a goal frame's dataset is
`--goal.dataset.root`, and the training loops' periods are `log_freq`, `save_freq` and `eval_freq`.
The old names (`RENAMED`) are read for one more release: on the command line, in a recipe file
(`--config_path`), in viva-sweep's `overrides` / `variants`, and in a saved run config (an agent's
`config.json`), each rewritten to the new name with a `RenamedSettingWarning` (a
DeprecationWarning) and a logged warning that names the new flag. Nothing else changes: an old
name and its new name give the same config.

Imports nothing of the package, so the configs' modules and the commands can all use it.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
import types
import typing
import warnings

log = logging.getLogger(__name__)

# "<module>.<class>" of a config -> {old dotted name: new dotted name}, relative to that config; a nested
# config's renames apply wherever it is nested (GoalConfig's `dataset` is `--goal.dataset` of viva-rl,
# viva-progress and viva-report-card).
RENAMED: dict[str, dict[str, str]] = {
    "viva_lerobot.scripts.convert.ConvertConfig": {"repo_id": "dataset.repo_id", "root": "dataset.root"},
    "viva_lerobot.scripts.merge_meta.MergeMetaConfig": {"root": "dataset.root", "repo_id": "dataset.repo_id"},
    "viva_lerobot.icvf.config.TrainConfig": {"init_from": "value.path", "log_every": "log_freq",
                                             "save_every": "save_freq"},
    "viva_lerobot.scripts.eval_value.EvalValueConfig": {"model_dir": "value.path"},
    "viva_lerobot.rl.config.RLConfig": {"dataset_root": "dataset.root", "value_dir": "value.path",
                                        "checkpoint_every": "save_freq", "eval_every": "eval_freq"},
    "viva_lerobot.rl.prior.GoalConfig": {"dataset": "dataset.root"},
    "viva_lerobot.scripts.relabel.RelabelConfig": {"viva_reward.value_path": "value.path"},
}
REMOVAL = "a later release"  # when the old names stop being read


class RenamedSettingWarning(DeprecationWarning):
    """An old setting name was read; the message names the new one."""


def _key(cls: type) -> str:
    module = cls.__module__
    if module == "__main__":  # `python -m viva_lerobot.scripts.convert`: the module's own name
        spec = getattr(sys.modules.get("__main__"), "__spec__", None)
        module = getattr(spec, "name", None) or module
    return f"{module}.{cls.__qualname__}"


def _nested_dataclass(hint) -> type | None:
    """The dataclass a field holds (through Optional), else None."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        hint = args[0] if len(args) == 1 else None
    return hint if isinstance(hint, type) and dataclasses.is_dataclass(hint) else None


def renames(config_class: type) -> dict[str, str]:
    """{old dotted name: new dotted name} of every setting of `config_class` renamed here, nested ones included."""
    out = dict(RENAMED.get(_key(config_class), {}))
    try:
        hints = typing.get_type_hints(config_class)
    except Exception:  # noqa: BLE001  (an annotation that does not resolve: no nested renames)
        return out
    for f in dataclasses.fields(config_class):
        nested = _nested_dataclass(hints.get(f.name))
        if nested is not None and nested is not config_class:
            out.update({f"{f.name}.{old}": f"{f.name}.{new}" for old, new in renames(nested).items()})
    return out


def warn_renamed(old: str, new: str, where: str) -> None:
    """The warning for an old name read (a DeprecationWarning, and logged so that a command shows it):
    `old` as it was written (`--dataset_root` on the command line, `dataset_root` in a file), `new` dotted."""
    shown = f"--{new}" if old.startswith("--") else f"{new} (the flag --{new})"
    msg = f"{where}: {old} is renamed {shown}, as LeRobot names it; {old} is read until {REMOVAL}"
    warnings.warn(msg, RenamedSettingWarning, stacklevel=3)
    log.warning(msg)


def rename_args(config_class: type, args: list[str], where: str = "the command line") -> list[str]:
    """`args` with every old flag of `config_class` (`--old=V` or `--old V`) written as its new flag."""
    table = renames(config_class)
    if not table:
        return list(args)
    out = []
    for arg in args:
        if arg.startswith("--"):
            flag, eq, value = arg[2:].partition("=")
            if flag in table:
                warn_renamed(f"--{flag}", table[flag], where)
                arg = f"--{table[flag]}{eq}{value}"
        out.append(arg)
    return out


def rename_mapping(config_class: type, data: dict, where: str, warn: bool = True) -> dict:
    """A copy of a config's nested mapping (a recipe file, a saved config) with the old keys moved to the new
    ones; a mapping that gives both the old and the new name of one setting is refused (ValueError).
    `warn=False` for a file written before the renames (a saved run config), which nobody is asked to edit."""
    data = _copy(data)
    # Longest first: `goal.dataset` (a path) becomes `goal.dataset.root` after any `goal...` rename above it.
    for old, new in sorted(renames(config_class).items(), key=lambda kv: -kv[0].count(".")):
        parent, leaf = _parent(data, old.split(".")[:-1]), old.split(".")[-1]
        if not isinstance(parent, dict) or leaf not in parent:
            continue
        if old in _prefixes(new) and isinstance(parent[leaf], dict):  # already the new, nested form
            continue
        value = parent.pop(leaf)
        target = data
        *path, last = new.split(".")
        for part in path:
            if not isinstance(target.get(part), dict):
                target[part] = {} if target.get(part) is None else target[part]
            if not isinstance(target[part], dict):
                raise TypeError(f"{where}: `{old}` is now `{new}`, but `{part}` there is not a section")
            target = target[part]
        if last in target:
            raise ValueError(f"{where}: gives both `{old}` and its new name `{new}`; keep `{new}`")
        target[last] = value
        if warn:
            warn_renamed(old, new, where)
    return data


def _copy(data):
    return {k: _copy(v) for k, v in data.items()} if isinstance(data, dict) else data


def _parent(data: dict, path: list[str]):
    for part in path:
        if not isinstance(data, dict):
            return None
        data = data.get(part)
    return data


def _prefixes(dotted: str) -> set[str]:
    parts = dotted.split(".")
    return {".".join(parts[:i]) for i in range(1, len(parts))}
